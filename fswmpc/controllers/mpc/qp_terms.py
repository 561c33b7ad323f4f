"""The MPC's QP written with CasADi, scenario by scenario: the moves with their rate and bound rows
and their cost, the prediction with its output cost and ceiling rows, the multi-stage soft rows and
the slack penalties (the design: :func:`fswmpc.controllers.mpc.qp.build_qp`, which extracts the
matrices from these terms)."""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp

from fswmpc.controllers.mpc.moves import ParamLayout, command_trajectories, reference_moves
from fswmpc.controllers.observer import AugmentedModel
from fswmpc.recipe import MPCParams

Row = tuple[ca.SX, ca.SX | None, ca.SX | None, str]  # (g, lo, hi, kind); None: that side is open


@dataclass(frozen=True)
class QPShape:
    """What every term of one QP is written from: the tuning, the scenario models and the sizes."""

    params: MPCParams
    Ts: float
    augs: list[AugmentedModel]
    reaches: list[np.ndarray]  # per scenario: reach[ch, out, j] (moves.reach_table)
    Ny: int
    Nu: int
    blocks: tuple[int, ...]
    n_sh: int  # move blocks every scenario shares
    lay: ParamLayout
    scale: np.ndarray  # (rpm, mm) per unit move
    closed: tuple[bool, bool]

    @property
    def S(self) -> int:
        return len(self.augs)

    @property
    def nb(self) -> int:
        return len(self.blocks)

    @property
    def sparse(self) -> bool:
        return self.params.formulation == "sparse"

    @property
    def w_out(self) -> tuple[float, float]:
        """The output weights; an open loop's output is not tracked."""
        prm = self.params
        return (prm.weight_T if self.closed[0] else 0.0, prm.weight_F if self.closed[1] else 0.0)


@dataclass(frozen=True)
class QPSymbols:
    """The parameters ``p``, the scenario weights ``omega`` and the decision variables written up front."""

    p: ca.SX
    # the scenarios' weights as a symbol: the cost is linear in them, so the Hessian and the q map
    # split into a common part and one part per scenario (adaptive weights recombine them online)
    omega: ca.SX
    # the nominal: one slack per output for all its ceiling rows; multi-stage: QPTerms.soft_slack
    slacks: list[ca.SX]
    shared: list[ca.SX | None]  # per channel: the shared move blocks (None: open loop)
    own: list[list[ca.SX | None]]  # per scenario and channel: its own later blocks

    @property
    def free(self) -> list[ca.SX]:
        """The free moves in the order of w: the shared blocks, then each scenario's own."""
        return [v for v in self.shared if v is not None] + [v for vs in self.own for v in vs if v is not None]


@dataclass
class QPTerms:
    """The QP as written so far: the cost ``J`` (quadratic in w), the constraint rows and the slacks
    that come with the rows (multi-stage) or with the sparse form (its inputs and states)."""

    J: ca.SX | float = 0
    rows: list[Row] = field(default_factory=list)
    soft_slack: dict[tuple[int, ...], ca.SX] = field(default_factory=dict)  # (scenario, output, side[, sample])
    row_slacks: list[ca.SX] = field(default_factory=list)
    soft_of: list[tuple[int, int]] = field(default_factory=list)  # (output, side) of each of row_slacks
    extra: list[ca.SX] = field(default_factory=list)


def _dm(a: np.ndarray) -> ca.DM:
    return ca.DM(sp.csc_matrix(a))


def qp_symbols(shape: QPShape) -> QPSymbols:
    """The symbols of ``shape``'s QP (a closed loop's blocks: shared ones, then each scenario's own)."""
    S, nb, n_sh, closed = shape.S, shape.nb, shape.n_sh, shape.closed
    p = ca.SX.sym("p", shape.lay.size)
    slacks = [ca.SX.sym(f"s{i}", 2) for i in range(S)] if not shape.lay.bands else []
    shared = [ca.SX.sym(f"v{ch}", n_sh) if closed[ch] else None for ch in (0, 1)]
    own = [
        [ca.SX.sym(f"v{ch}_{i}", nb - n_sh) if closed[ch] and nb > n_sh else None for ch in (0, 1)] for i in range(S)
    ]
    omega = ca.SX.sym("omega", S)
    return QPSymbols(p, omega, slacks, shared, own)


def write_terms(shape: QPShape, sym: QPSymbols) -> QPTerms:
    """Every scenario's moves and prediction, then the penalties of the multi-stage slacks."""
    terms = QPTerms()
    p, lay, Ny = sym.p, shape.lay, shape.Ny
    fwd = [p[lay.fwd(ch)] for ch in (0, 1)]  # feedforward at the last command, then now .. Ny-1
    du_fwd = [ca.vertcat(fwd[0][j + 1] - fwd[0][j], fwd[1][j + 1] - fwd[1][j]) for j in range(Ny)]
    w_slack = shape.params.slack_weights
    for i in range(shape.S):
        traj, lag = _scenario_moves(terms, shape, sym, i, fwd, du_fwd)
        _scenario_outputs(terms, shape, sym, i, traj, fwd, lag)
        if not lay.bands:
            s = sym.slacks[i]
            terms.J += w_slack[0] * s[0] ** 2 + w_slack[1] * s[1] ** 2
            terms.rows.append((s, ca.SX.zeros(2), None, "slack"))
    if terms.row_slacks:
        terms.J += ca.dot(ca.DM([w_slack[o] for o, _ in terms.soft_of]), ca.vertcat(*terms.row_slacks) ** 2)
    return terms


def _scenario_moves(
    terms: QPTerms, shape: QPShape, sym: QPSymbols, i: int, fwd: list[ca.SX], du_fwd: list[ca.SX]
) -> tuple[list[list[ca.SX]], list[int]]:
    """Scenario ``i``'s commands over the horizon, its rate and bound rows and its move cost;
    returns the commands and the outputs' delays (lag)."""
    p, lay, closed, Ny, Nu, n_sh = sym.p, shape.lay, shape.closed, shape.Ny, shape.Nu, shape.n_sh
    prm = shape.params
    aug, seen = shape.augs[i], shape.reaches[i].any(axis=0)  # (out, j) reached by some command
    h = int(round(prm.ref_smoothing_s / (2 * shape.Ts)))
    du_ref, ff, lag = reference_moves(aug, seen, p, lay, p[lay.xa_of(i)], closed, h, shape.Ts)
    du_ref = [d + du_fwd[j] for j, d in enumerate(du_ref)]  # the feedforward's own moves are free too
    move = [
        [sym.shared[ch][b] if b < n_sh else sym.own[i][ch][b - n_sh] for b in range(shape.nb)] if closed[ch] else None
        for ch in (0, 1)
    ]
    fwd_tail = [[fwd[ch][Nu + k + 1] - fwd[ch][Nu] for k in range(Ny - Nu)] for ch in (0, 1)]
    traj, moves = command_trajectories(p, lay, closed, shape.blocks, move, shape.scale, du_ref, ff, fwd_tail)
    wgt, w_move = sym.omega[i], (prm.weight_move_rpm, prm.weight_move_z)
    u_lo, u_hi = p[lay.u_lo], p[lay.u_hi]
    for mv in moves:
        if mv.index >= n_sh or i == 0:  # a shared block's rows once
            terms.rows.append((mv.v, ca.SX(-1.0), ca.SX(1.0), f"rate{mv.ch}"))
            terms.rows.append((mv.end, u_lo[mv.ch], u_hi[mv.ch], f"bound{mv.ch}"))  # at block ends: linear in between
        for e in mv.errors:
            terms.J += wgt * w_move[mv.ch] * e**2
    return traj, lag


def _scenario_outputs(
    terms: QPTerms,
    shape: QPShape,
    sym: QPSymbols,
    i: int,
    traj: list[list[ca.SX]],
    fwd: list[ca.SX],
    lag: list[int],
) -> None:
    """Scenario ``i``'s prediction from its own estimate (the sparse form: its inputs and states as
    variables with their equality rows), its output cost and its ceiling or band rows."""
    p, lay, closed, Ny = sym.p, shape.lay, shape.closed, shape.Ny
    aug, reach, prm = shape.augs[i], shape.reaches[i], shape.params
    A, B, C = _dm(aug.A), _dm(aug.B), _dm(aug.C)
    wgt, w_out = sym.omega[i], shape.w_out
    y_sc = (prm.T_scale_degC, prm.F_scale_N)
    refs, y_hi = (p[lay.r_T], p[lay.r_F]), p[lay.y_hi]
    s = sym.slacks[i] if not lay.bands else None
    if shape.sparse:
        U = ca.SX.sym("U", 2, Ny)
        X = ca.SX.sym("X", aug.nx, Ny)
        terms.extra = [ca.vec(U), ca.vec(X)]
    x = p[lay.xa_of(i)]
    for j in range(Ny):
        u = ca.vertcat(traj[0][j] - fwd[0][j + 1], traj[1][j] - fwd[1][j + 1])  # the model's input
        if shape.sparse:
            terms.rows.append((U[:, j] - u, ca.SX.zeros(2), ca.SX.zeros(2), "eq"))
            zeros = ca.SX.zeros(aug.nx)
            terms.rows.append((X[:, j] - ca.mtimes(A, x) - ca.mtimes(B, U[:, j]), zeros, zeros, "eq"))
            x = X[:, j]
        else:
            x = ca.mtimes(A, x) + ca.mtimes(B, u)
        y = ca.mtimes(C, x)
        for o in (0, 1):
            terms.J += wgt * w_out[o] * ((y[o] - refs[o][j]) / y_sc[o]) ** 2
            # A ceiling row no free command can change (inside the delay) is left out: it would
            # only inflate the slack with violations nobody can prevent. A ceiling acts only
            # through its own loop: a temperature ceiling enforced with z* alone (force-only
            # weld) fights the force loop and, on a plant off the model, drives it into
            # oscillation (benchmarks/mismatch_sweep.py).
            if not closed[o] or not any(closed[ch] and reach[ch, o, j] for ch in (0, 1)):
                continue
            if not lay.bands:
                terms.rows.append((y[o] - y_sc[o] * s[o] - y_hi[o], None, ca.SX(0.0), f"ceil{o}:{j}:{i}"))
            elif (j - lag[o]) % prm.robust_band_stride == 0 or j == Ny - 1:
                _band_rows(terms, shape, sym.p, i, o, j, y[o])


def _band_rows(terms: QPTerms, shape: QPShape, p: ca.SX, i: int, o: int, j: int, y_o: ca.SX) -> None:
    """Multi-stage: scenario ``i``'s soft rows of output ``o`` at sample ``j``, the band's upper edge
    (already capped at the ceiling, in the ceiling's row) and its lower edge; their slacks per
    ``robust_slack`` (one per output and edge over the horizon, or one per row)."""
    prm, lay = shape.params, shape.lay
    y_sc = (prm.T_scale_degC, prm.F_scale_N)
    for side, kind in ((1, "ceil"), (0, "undr")):
        key = (i, o, side) if prm.robust_slack == "horizon" else (i, o, side, j)
        if key not in terms.soft_slack:
            terms.soft_slack[key] = ca.SX.sym(f"s{kind}{o}_{j}_{i}")
            terms.row_slacks.append(terms.soft_slack[key])
            terms.soft_of.append((o, side))
        sj = terms.soft_slack[key]
        edge = y_o + (-1 if side else 1) * y_sc[o] * sj - p[lay.band(o, side)][j]
        lim = (None, ca.SX(0.0)) if side else (ca.SX(0.0), None)
        terms.rows.append((edge, *lim, f"{kind}{o}:{j}:{i}"))
