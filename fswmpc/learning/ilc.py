"""Iterative learning control between welds: the update of the feedforward and the stopping rule.

The law (norm-optimal, on the whole command). A weld k left errors e_k and sent the commands
u_k (feedforward included), both per control period, at known positions along the seam. Had the
whole command been u_k + du instead, the shared model with its delays (:mod:`.lifted`) predicts
the error e_k - G du. The next table f is the one whose command (the table read at the weld's
positions, P f, from the start value) minimises

    sum_welds |W (e_k + G (u_k - u_k(0)) - G P f)|^2          (predicted error, bands as scales)
      + lam_smooth |D f|^2                                    (smoothness along the seam: the Q-filter)
      + lam_relax |f - f_k|^2                                 (a partial step: the learning gain)

subject to  f(start) = 0 (the controllers start bumplessly from what the cell applies),
            u(start) + f inside the limits less a headroom for the feedback,
            |f - f_k| <= max_step x range (each update is bounded),
            the table's slope along the seam within ``rate_margin`` of the rate limits,

a QP in the table's values, solved with OSQP. Inputs are scaled by what moves their output by one
band (250 rpm, 0.5 mm), so the weights are dimensionless. Why this law and not a lead plus a
Q-filter on the error: the update uses the whole command, so it does not depend on which
controller welded (integral, Smith, MPC: the feedback's share of the command becomes
feedforward), the two loops' coupling and their different delays come from the shared model as
they are, and the headroom, step and rate bounds are constraints of the QP rather than clipping
after the fact. With the model exact the update is the table that cancels the repeated
disturbance; with a plant off its model by a relative error delta, the table's error contracts
by |delta S| per weld (S the loop's sensitivity), which the smoothing keeps below 1 where delta
grows (delays): docs/learning.md.

The stopping rule. Each update records the error of the welds it learned from
(:func:`~fswmpc.learning.record.weld_error`); the table with the lowest error is kept as the
best. Learning stops -- and says why -- when ``patience`` welds in a row did not beat the best by
``min_drop``, or at once when a weld is worse than the best by ``max_rise``; the table then goes
back to the best one, so a changed part or a drifted cell never makes it worse than the best so far.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from fswmpc.learning.lifted import lifted_blocks
from fswmpc.learning.record import BANDS, LearningError, WeldRecord, weld_error
from fswmpc.recipe import FeedforwardParams, Recipe

__all__ = ["LearnStep", "LearningError", "LearningParams", "learn", "update_table"]


@dataclass(frozen=True)
class LearningParams:
    """Tuning of the update and of the stopping rule."""

    gain: float = 1.0  # fraction of the way to the optimum per weld, (0, 1]
    smooth_mm: float = 0.35  # smoothing length along the seam [mm]: shorter features are learned slowly
    grid_mm: float = 1.0  # spacing of a new table [mm]
    max_step: float = 0.5  # largest change of an offset per update, as a fraction of its actuator range
    headroom: float = 0.03  # fraction of the actuator range kept free for the feedback at each end
    rate_margin: float = 0.8  # the table's slopes use at most this fraction of the rate limits
    min_drop: float = 0.05  # a weld makes progress if its error is below (1 - min_drop) x the best
    patience: int = 2  # welds in a row without progress before learning stops
    max_rise: float = 2.0  # a weld worse than (1 + max_rise) x the best stops learning at once

    def __post_init__(self) -> None:
        checks = (
            ("gain", 0 < self.gain <= 1, "0 < gain <= 1"),
            ("smooth_mm", 0 <= self.smooth_mm <= 1000, "0 <= smooth_mm <= 1000"),
            ("grid_mm", 0.1 <= self.grid_mm <= 100, "0.1 <= grid_mm <= 100"),
            ("max_step", 0 < self.max_step <= 1, "0 < max_step <= 1"),
            ("headroom", 0 <= self.headroom < 0.5, "0 <= headroom < 0.5"),
            ("rate_margin", 0 < self.rate_margin <= 1, "0 < rate_margin <= 1"),
            ("min_drop", 0 <= self.min_drop < 1, "0 <= min_drop < 1"),
            ("patience", self.patience >= 1, "patience >= 1"),
            ("max_rise", self.max_rise > 0, "max_rise > 0"),
        )
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"learning {name} = {getattr(self, name)!r}; allowed: {allowed}")


@dataclass(frozen=True)
class LearnStep:
    """The outcome of one learning step: the table to weld with next and what happened."""

    feedforward: FeedforwardParams
    error: float  # of the welds learned from
    learned: bool  # the table was updated
    stopped: bool  # learning has stopped (now or earlier)
    message: str

    def largest_change(self, before: FeedforwardParams | None) -> tuple[float, float]:
        """Largest |change| of the rpm and z* offsets against the table ``before`` (None: zeros)."""
        ff = self.feedforward
        if before is None or len(before.rpm) != len(ff.rpm):
            return float(np.max(np.abs(ff.rpm))), float(np.max(np.abs(ff.z_mm)))
        d = np.abs(np.vstack([ff.rpm, ff.z_mm]) - np.vstack([before.rpm, before.z_mm]))
        return float(d[0].max()), float(d[1].max())


def empty_table(records: list[WeldRecord], grid_mm: float) -> FeedforwardParams:
    """A zero table covering the welds' positions on a ``grid_mm`` grid."""
    lo = min(float(np.min(r.position_mm)) for r in records)
    hi = max(float(np.max(r.position_mm)) for r in records)
    lo, hi = math.floor(lo / grid_mm) * grid_mm, math.ceil(hi / grid_mm) * grid_mm
    n = max(2, int(round((hi - lo) / grid_mm)) + 1)
    grid = [lo + i * grid_mm for i in range(n)]
    return FeedforwardParams(position_mm=grid, rpm=[0.0] * n, z_mm=[0.0] * n)


def interpolation_matrix(grid: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """P (len(positions), len(grid)): P f is the table read at ``positions`` (linear, ends held)."""
    x = np.clip(positions, grid[0], grid[-1])
    i = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, len(grid) - 2)
    w = (x - grid[i]) / (grid[i + 1] - grid[i])
    P = np.zeros((len(x), len(grid)))
    rows = np.arange(len(x))
    P[rows, i] = 1.0 - w
    P[rows, i + 1] += w
    return P


def _scales(recipe: Recipe) -> np.ndarray:
    """(rpm, mm) that move their own output by one band: the inputs' units in the QP."""
    m = recipe.model
    return BANDS / np.array([m.Kp_T, m.K_F])


def _cost(
    grid: np.ndarray, chans: list[int], records: list[WeldRecord], recipe: Recipe, sc: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """The predicted error's H and q, every weld weighted alike, and the control periods per grid cell."""
    nv = len(grid) * len(chans)
    H = np.zeros((nv, nv))
    q = np.zeros(nv)
    per_cell = []
    share = 1.0 / len(records)
    for r in records:
        G = lifted_blocks(recipe.model, recipe.control_period_s, r.n)
        du = r.command - r.command[:, :1]
        w = r.weights()
        P = interpolation_matrix(grid, r.position_mm)
        P -= P[:1]  # the controllers start bumplessly: what counts is the table less its start value
        for o in (0, 1):
            if w[o] == 0.0:
                continue
            b = (r.error[o] + G[o, 0] @ du[0] + G[o, 1] @ du[1]) * w[o]
            A = np.hstack([(G[o, c] @ P) * (sc[c] * w[o]) for c in chans])
            H += share * (A.T @ A)
            q -= share * (A.T @ b)
        step = np.median(np.diff(r.position_mm)) if r.n > 1 else 0.0
        if step > 0:
            per_cell.append(float(np.mean(np.diff(grid))) / step)
    n_cell = float(np.mean(per_cell)) if per_cell else 1.0  # control periods per grid cell
    return H, q, n_cell


def _bounds(
    grid: np.ndarray, chans: list[int], last: WeldRecord, recipe: Recipe, params: LearningParams, sc: np.ndarray
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], list[float]]:
    """Scaled value and slope bounds per learned input, so the table leaves the feedback its headroom and rates."""
    ng = len(grid)
    spacing = np.diff(grid)
    L = recipe.limits
    u_start = last.command[:, 0]
    v = float(np.median(np.diff(last.position_mm)) / recipe.control_period_s) if last.n > 1 else 0.0  # mm/s
    lo, hi, rate_rows, spans = [], [], [], []
    for c in chans:
        lo_lim, hi_lim, rate = (L.rpm_min, L.rpm_max, L.rpm_rate) if c == 0 else (L.z_min_mm, L.z_max_mm, L.z_rate)
        span = hi_lim - lo_lim
        room = params.headroom * span
        # the commands the table asks for stay out of the headroom (a start inside it is left alone)
        f_lo, f_hi = min(lo_lim + room - u_start[c], 0.0), max(hi_lim - room - u_start[c], 0.0)
        lo.append(np.full(ng, f_lo / sc[c]))
        hi.append(np.full(ng, f_hi / sc[c]))
        spans.append(span)
        slope = params.rate_margin * rate * spacing / v / sc[c] if v > 0 else np.full(ng - 1, np.inf)
        rate_rows.append(slope)
    return lo, hi, rate_rows, spans


def _solve_qp(
    Pq: sp.csc_matrix, q: np.ndarray, Acon: sp.csc_matrix, l_con: np.ndarray, u_con: np.ndarray
) -> np.ndarray:
    """The QP's optimum with OSQP; a failed solve leaves the table unchanged and says so."""
    solver = osqp.OSQP()
    solver.setup(
        sp.triu(Pq, format="csc"),
        q,
        Acon,
        l_con,
        u_con,
        verbose=False,
        eps_abs=1e-7,
        eps_rel=1e-7,
        max_iter=20000,
        polishing=True,
    )
    res = solver.solve(raise_error=False)
    if str(res.info.status) not in ("solved", "solved inaccurate") or not np.all(np.isfinite(res.x)):
        raise LearningError(f"the learning QP was not solved ({res.info.status}); the table is unchanged")
    return res.x


def update_table(
    ff: FeedforwardParams, records: list[WeldRecord], recipe: Recipe, params: LearningParams
) -> tuple[list[float], list[float]]:
    """The next (rpm, z_mm) offsets from the welds made with ``ff`` (the QP of the module docstring)."""
    grid = np.asarray(ff.position_mm, float)
    chans = [c for c in (0, 1) if any(r.closed[c] for r in records)]
    if not chans:
        raise LearningError("no loop was closed in these welds: there is nothing to learn")
    sc = _scales(recipe)
    ng = len(grid)
    nv = ng * len(chans)
    current = np.vstack([ff.rpm, ff.z_mm])
    x_k = np.concatenate([current[c] / sc[c] for c in chans])
    H, q, n_cell = _cost(grid, chans, records, recipe, sc)
    spacing = np.diff(grid)
    D1 = sp.diags([-np.ones(ng - 1), np.ones(ng - 1)], [0, 1], shape=(ng - 1, ng))
    D = sp.block_diag([D1] * len(chans), format="csc")
    lam_smooth = n_cell * (params.smooth_mm / float(np.mean(spacing))) ** 2
    lam_relax = 1e-4 * n_cell  # only keeps the QP strictly convex where no weld has data
    Pq = sp.csc_matrix(H) + lam_smooth * (D.T @ D) + lam_relax * sp.eye(nv, format="csc")
    q = q - lam_relax * x_k
    # constraints, in the scaled variables
    last = records[-1]
    lo, hi, rate_rows, spans = _bounds(grid, chans, last, recipe, params, sc)
    pin = interpolation_matrix(grid, last.position_mm[:1])[0]  # f(start) = 0
    pins = sp.csr_matrix(np.vstack([np.concatenate([pin if c == cc else np.zeros(ng) for cc in chans]) for c in chans]))
    Acon = sp.vstack([sp.eye(nv), D, pins], format="csc")
    r_all = np.concatenate(rate_rows)
    l_con = np.concatenate([*lo, -r_all, np.zeros(len(chans))])
    u_con = np.concatenate([*hi, r_all, np.zeros(len(chans))])
    x = _solve_qp(Pq, q, Acon, l_con, u_con)
    # The step: ``gain`` of the way to the optimum, shrunk as a whole (never clipped point by point,
    # which would leave the rest of a disturbance to hit the feedback as a steep step) until no
    # offset moves by more than max_step x its range. The optimum and the old table both meet the
    # headroom and rate bounds, so every point between them does too.
    opt = current.copy()
    for i, c in enumerate(chans):
        opt[c] = x[i * ng : (i + 1) * ng] * sc[c]
    alpha = params.gain
    for i, c in enumerate(chans):
        move = float(np.max(np.abs(opt[c] - current[c])))
        if move > 0:
            alpha = min(alpha, params.max_step * spans[i] / move)
    new = current + alpha * (opt - current)
    for i, c in enumerate(chans):  # a hand-written old table may lie outside the headroom
        new[c] = np.clip(new[c], lo[i] * sc[c], hi[i] * sc[c])
    return [float(v) for v in new[0]], [float(v) for v in new[1]]


def _progress(errors: list[float], min_drop: float) -> list[bool]:
    """For each weld: did it beat every earlier one by ``min_drop``? (the first one does)."""
    out = []
    for i, e in enumerate(errors):
        out.append(i == 0 or e < (1.0 - min_drop) * min(errors[:i]))
    return out


def learn(
    ff: FeedforwardParams | None,
    records: list[WeldRecord],
    recipe: Recipe,
    params: LearningParams | None = None,
    restart: bool = False,
) -> LearnStep:
    """One learning step from the last welds, oldest first (None: no table yet).

    The update learns from all of them (each record holds its own whole command, so welds made
    with earlier tables count as well); the stopping rule judges the newest, made with ``ff``.
    """
    params = params or LearningParams()
    if not records:
        raise LearningError("no welds to learn from")
    E = weld_error(records[-1])
    if ff is None:
        ff = empty_table(records, params.grid_mm)
    if restart:
        ff = dataclasses.replace(ff, errors=[], best_error=-1.0, best_rpm=[], best_z_mm=[], stopped="")
    if ff.stopped:
        msg = f"learning stopped earlier ({ff.stopped}); the table is unchanged (--restart learns again)"
        return LearnStep(ff, E, False, True, msg)
    errors = [*ff.errors, E]
    best_before = ff.best_error if ff.best_error >= 0 else math.inf
    if E < best_before:
        best = dict(best_error=E, best_rpm=list(ff.rpm), best_z_mm=list(ff.z_mm))
    else:
        best = dict(best_error=ff.best_error, best_rpm=list(ff.best_rpm), best_z_mm=list(ff.best_z_mm))
    stalled = 0
    for p in reversed(_progress(errors, params.min_drop)):
        if p:
            break
        stalled += 1
    why = ""
    if E > (1.0 + params.max_rise) * best_before:
        why = (
            f"error {E:.4f} of weld {len(errors)} is {E / best_before - 1:.0%} above the best so far "
            f"({best_before:.4f}): the part or the cell changed?"
        )
    elif stalled >= params.patience:
        why = (
            f"errors stopped falling: {stalled} weld(s) in a row not {params.min_drop:.0%} below the best "
            f"({min(errors):.4f})"
        )
    if why:
        table = dataclasses.replace(
            ff, rpm=best["best_rpm"], z_mm=best["best_z_mm"], errors=errors, stopped=why, **best
        )
        return LearnStep(table, E, False, True, f"learning stopped: {why}; back to the best table")
    rpm, z = update_table(ff, records, recipe, params)
    table = dataclasses.replace(ff, rpm=rpm, z_mm=z, errors=errors, **best)
    return LearnStep(table, E, True, False, f"learned from {len(records)} weld(s) with error {E:.4f}")
