"""The nonlinear MPC's problem: written once with CasADi, linearised per step by matrix products.

The prediction model is the recipe's linear model (delay lines as states, drifting input
disturbances: :mod:`fswmpc.controllers.observer`) followed by the material's softening, a static
map of the model's temperature and unsoftened force onto the force the cell measures:

    F = s(T_probe) (F_lin0 + y_Flin) - F0,     s = fswmpc.models.simulated_cell.softening_factor

(deviations from the values at start; ``F_lin0`` is the unsoftened force at start). That is the
simulated cell's own description: the heat input follows the unsoftened force of eq. (8), the
softening scales what the dynamometer feels. So the states stay linear in the moves, and the
only nonlinearity is a map sample by sample over the horizon. Written once:

* the affine maps of the linear part, extracted with CasADi: the model outputs over the horizon
  ``Y = G w + M p + c``, the residuals of every linear cost term (temperature error, moves
  against the reference moves, slacks) ``R = Rw w + Rp p + rc``, and the linear constraint rows
  (rate limits, bounds at block ends, temperature ceilings, slacks >= 0);
* one CasADi function of the softening over the horizon, with its derivatives.

A Gauss-Newton SQP step at the moves ``w_bar`` then costs a few small matrix products: the force
and its Jacobian ``J_F = diag(dF/dT) G_T + diag(dF/dFlin) G_Flin`` at ``Y(w_bar)``, the Hessian
``Rw'Rw + c_F^2 J_F'J_F`` and the force ceiling rows ``J_F w <= ...``. Below the soften onset
s = 1 and its slope is 0: the problem is exactly the linear MPC's, with the same cost
(:func:`fswmpc.controllers.mpc.build_qp`, whose unconstrained law the linear analysis uses).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fswmpc.controllers.mpc.moves import (
    BlockMove,
    ParamLayout,
    checked_reach,
    command_trajectories,
    free_move_count,
    move_block_lengths,
    reference_moves,
)
from fswmpc.controllers.mpc.scenarios import scenario_models
from fswmpc.controllers.observer import AugmentedModel
from fswmpc.models.simulated_cell import softening_factor
from fswmpc.recipe import Limits, ModelParams
from fswmpc.recipe.controllers import NMPCParams

#: (probe temperature degC, unsoftened force N, measured force N) at start: the softening's origin
ORIGIN = 3

Row = tuple[ca.SX, ca.SX | None, ca.SX | None]  # (g, lo, hi); None: that side is open


@dataclass(frozen=True)
class Softening:
    """The [cell]'s softening (onset, solidus, depth): the simulator's, read from the same recipe."""

    onset_degC: float
    solidus_degC: float
    depth: float

    def factor(self, T_degC):
        """The force fraction left at ``T_degC`` (numbers or arrays; :func:`softening_factor`)."""
        return softening_factor(T_degC, self.onset_degC, self.solidus_degC, self.depth)

    def symbolic(self, T: ca.SX) -> ca.SX:
        """The same factor of a CasADi expression (the clamp by fmin/fmax)."""
        clip = lambda x: ca.fmin(ca.fmax(x, 0.0), 1.0)  # noqa: E731
        return softening_factor(T, self.onset_degC, self.solidus_degC, self.depth, clip=clip)


@dataclass(frozen=True)
class NMPCProblem:
    """The problem's constant parts (module docstring); w = [moves of the closed loops, s_T, s_F]."""

    layout: ParamLayout  # the linear MPC's, without feedforward; the softening's origin passed beside p
    blocks: tuple[int, ...]
    n: int  # decision variables
    first: tuple[int | None, int | None]  # index of the first move (w*, z*) of a closed loop
    slack: tuple[int, int]  # indices of s_T, s_F
    scale: np.ndarray  # (rpm, mm) per unit move
    G: np.ndarray  # (2 Ny, n): model outputs (T, F_lin) over the horizon per unit w
    M: np.ndarray  # (2 Ny, np)
    c: np.ndarray  # (2 Ny,)
    Rw: np.ndarray  # linear residuals
    Rp: np.ndarray
    rc: np.ndarray
    A_lin: np.ndarray  # (m_lin, n) linear rows; bounds lo/hi = L p + lc (+-inf where open)
    L_lo: np.ndarray
    c_lo: np.ndarray
    L_hi: np.ndarray
    c_hi: np.ndarray
    F_rows: np.ndarray  # horizon samples with a force ceiling row (a free command reaches them)
    w_F: float  # sqrt(weight_F) / F_scale when the force loop is closed, else 0
    F_scale: float
    shift: np.ndarray  # (n, n): the last solution moved one period on (warm start of the next step)
    soften_fn: ca.Function  # [Y_T; Y_Flin; origin] -> [F; dF/dY_T; dF/dY_Flin], each (Ny,)

    @property
    def H_lin(self) -> np.ndarray:
        return self.Rw.T @ self.Rw

    def soften(
        self, Y_T: np.ndarray, Y_Flin: np.ndarray, origin: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The softened force over the horizon and its derivatives (F, dF/dY_T, dF/dY_Flin), each (Ny,)."""
        out = np.asarray(self.soften_fn(np.concatenate((Y_T, Y_Flin, origin)))).ravel()
        Ny = self.layout.Ny
        return out[:Ny], out[Ny : 2 * Ny], out[2 * Ny :]


class SofteningEval:
    """The problem's softening function (:attr:`NMPCProblem.soften_fn`) evaluated through CasADi's
    buffer interface, into arrays allocated once: a call costs about 7 us against 50 us through
    numpy conversions, a fifth of the nmpc's step. One per controller: the buffers are its own."""

    def __init__(self, prob: NMPCProblem):
        Ny = prob.layout.Ny
        self.Ny = Ny
        self._in = np.zeros(2 * Ny + ORIGIN)
        self._out = np.zeros(3 * Ny)
        self._buffer, self._evaluate = prob.soften_fn.buffer()
        self._buffer.set_arg(0, memoryview(self._in))
        self._buffer.set_res(0, memoryview(self._out))

    def __call__(
        self, Y_T: np.ndarray, Y_Flin: np.ndarray, origin: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`NMPCProblem.soften` (copies: the next call overwrites the buffers)."""
        Ny = self.Ny
        self._in[:Ny], self._in[Ny : 2 * Ny], self._in[2 * Ny :] = Y_T, Y_Flin, origin
        self._evaluate()
        out = self._out.copy()
        return out[:Ny], out[Ny : 2 * Ny], out[2 * Ny :]


def _shift_matrix(blocks: tuple[int, ...]) -> np.ndarray:
    """Per channel: moves per block -> per period, one period on (the last repeated), re-blocked."""
    nb, N = len(blocks), sum(blocks)
    expand = np.zeros((N, nb))
    j = 0
    for b, L in enumerate(blocks):
        expand[j : j + L, b] = 1.0
        j += L
    ahead = np.zeros((N, N))
    ahead[np.arange(N - 1), np.arange(1, N)] = 1.0
    ahead[N - 1, N - 1] = 1.0
    average = expand.T / np.array(blocks, float)[:, None]
    return average @ ahead @ expand


def _affine(expr: ca.SX, w: ca.SX, p: ca.SX) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d expr/dw, d expr/dp, expr at 0) of an expression affine in both."""
    f = ca.Function("aff", [w, p], [ca.jacobian(expr, w), ca.jacobian(expr, p), expr])
    Jw, Jp, e0 = f(ca.DM.zeros(w.numel()), ca.DM.zeros(p.numel()))
    return np.array(Jw), np.array(Jp), np.array(e0).ravel()


@functools.lru_cache(maxsize=16)
def build_problem(
    model: ModelParams,
    params: NMPCParams,
    limits: Limits,
    Ts: float,
    temperature_loop: bool,
    force_loop: bool,
    softening: Softening,
) -> NMPCProblem:
    """Write the problem (once per model, tuning and loop set). The move parameterisation, the
    reference moves and the cost are the linear MPC's (:func:`fswmpc.controllers.mpc.build_qp`)."""
    if not (temperature_loop or force_loop):
        raise ValueError("no closed loop: nothing to optimise")
    aug = scenario_models((model,), Ts)[0]
    Ny = int(round(params.horizon_s / Ts))
    reach = checked_reach(aug, Ny)
    seen = reach.any(axis=0)
    Nu = free_move_count(seen, Ny)
    blocks = move_block_lengths(Nu, params.move_blocks)
    nb = len(blocks)
    lay = ParamLayout(aug.nx, Ny, Nu, feedforward=False)
    closed = (temperature_loop, force_loop)
    scale = np.array([limits.rpm_rate * Ts, limits.z_rate * Ts])

    p = ca.SX.sym("p", lay.size)
    v = [ca.SX.sym(f"v{ch}", nb) if closed[ch] else None for ch in (0, 1)]
    s = ca.SX.sym("s", 2)
    w = ca.vertcat(*[x for x in v if x is not None], s)
    h = int(round(params.ref_smoothing_s / (2 * Ts)))
    du_ref, ff, _ = reference_moves(aug, seen, p, lay, p[lay.xa], closed, h, Ts)
    traj, moves = command_trajectories(p, lay, closed, blocks, v, scale, du_ref, ff)
    residuals, rows = _move_terms(moves, p, lay, params)
    Y, out_res, out_rows = _prediction(aug, reach, traj, p, lay, s, params, closed)
    w_slack = params.slack_weights
    residuals += out_res + [np.sqrt(w_slack[0]) * s[0], np.sqrt(w_slack[1]) * s[1]]
    rows += [*out_rows, (s, ca.SX.zeros(2), None)]

    G, M, c = _affine(Y, w, p)
    Rw, Rp, rc = _affine(ca.vertcat(*residuals), w, p)
    A_lin, L_lo, c_lo, L_hi, c_hi = _linear_rows(rows, w, p)
    # force rows: where z* (force loop) or w* (through the softening's temperature) reaches the force
    reach_F = (closed[1] and reach[1, 1]) | (closed[0] and reach[0, 0])
    F_rows = np.flatnonzero(reach_F) if force_loop else np.zeros(0, int)
    n_moves = sum(x.numel() for x in v if x is not None)
    return NMPCProblem(
        layout=lay,
        blocks=blocks,
        n=w.numel(),
        first=(0 if closed[0] else None, (nb if closed[0] else 0) if closed[1] else None),
        slack=(n_moves, n_moves + 1),
        scale=scale,
        G=G,
        M=M,
        c=c,
        Rw=Rw,
        Rp=Rp,
        rc=rc,
        A_lin=A_lin,
        L_lo=L_lo,
        c_lo=c_lo,
        L_hi=L_hi,
        c_hi=c_hi,
        F_rows=F_rows,
        w_F=float(np.sqrt(params.weight_F) / params.F_scale_N) if force_loop else 0.0,
        F_scale=params.F_scale_N,
        shift=_shift(blocks, w.numel(), n_moves),
        soften_fn=_soften_function(softening, Ny),
    )


def _move_terms(
    moves: list[BlockMove], p: ca.SX, lay: ParamLayout, params: NMPCParams
) -> tuple[list[ca.SX], list[Row]]:
    """The moves' cost residuals and their rate and bound rows (bounds at block ends: linear in between)."""
    w_move = (params.weight_move_rpm, params.weight_move_z)
    residuals: list[ca.SX] = []
    rows: list[Row] = []
    for mv in moves:
        rows.append((mv.v, ca.SX(-1.0), ca.SX(1.0)))
        rows.append((mv.end, p[lay.u_lo][mv.ch], p[lay.u_hi][mv.ch]))
        residuals += [np.sqrt(w_move[mv.ch]) * e for e in mv.errors]
    return residuals, rows


def _prediction(
    aug: AugmentedModel,
    reach: np.ndarray,
    traj: list[list[ca.SX]],
    p: ca.SX,
    lay: ParamLayout,
    s: ca.SX,
    params: NMPCParams,
    closed: tuple[bool, bool],
) -> tuple[ca.SX, list[ca.SX], list[Row]]:
    """The model outputs over the horizon [Y_T; Y_Flin], the temperature error residuals and the
    temperature ceiling rows (the force's are the softened force's, written per step)."""
    A, B, C = ca.DM(aug.A), ca.DM(aug.B), ca.DM(aug.C)
    T_sc, r_T = params.T_scale_degC, p[lay.r_T]
    x = p[lay.xa]
    Y_T, Y_F = [], []
    residuals: list[ca.SX] = []
    rows: list[Row] = []
    for j in range(lay.Ny):
        x = ca.mtimes(A, x) + ca.mtimes(B, ca.vertcat(traj[0][j], traj[1][j]))
        y = ca.mtimes(C, x)
        Y_T.append(y[0])
        Y_F.append(y[1])
        if closed[0]:
            residuals.append(np.sqrt(params.weight_T) * (y[0] - r_T[j]) / T_sc)
        # a temperature ceiling row where a free command reaches it; through z* alone only with
        # ceiling_T_by_z (heat from a deeper plunge is what softens the material)
        by = [
            closed[0] and reach[0, 0, j],
            closed[1] and reach[1, 0, j] and (closed[0] or params.ceiling_T_by_z),
        ]
        if any(by):
            rows.append((y[0] - T_sc * s[0] - p[lay.y_hi][0], None, ca.SX(0.0)))
    return ca.vertcat(*Y_T, *Y_F), residuals, rows


def _linear_rows(
    rows: list[Row], w: ca.SX, p: ca.SX
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A_lin, L_lo, c_lo, L_hi, c_hi) of the rows: A_lin w within L p + c, open sides +-inf."""
    g = ca.vertcat(*[r[0] for r in rows])
    A_lin, Gp, g0 = _affine(g, w, p)
    lo_parts, hi_parts = [], []
    for gi, lo, hi in rows:
        k = gi.numel()
        lo_parts.append(-np.inf * ca.SX.ones(k) if lo is None else lo * ca.SX.ones(k) if lo.numel() == 1 else lo)
        hi_parts.append(np.inf * ca.SX.ones(k) if hi is None else hi * ca.SX.ones(k) if hi.numel() == 1 else hi)
    # rows g(w, p) = A_lin w + Gp p + g0 in [lo(p), hi(p)]: A_lin w in [lo(p) - Gp p - g0, hi(p) - ...]
    L_lo, c_lo = _bounds(ca.vertcat(*lo_parts), p)
    L_hi, c_hi = _bounds(ca.vertcat(*hi_parts), p)
    return A_lin, L_lo - Gp, c_lo - g0, L_hi - Gp, c_hi - g0


def _soften_function(softening: Softening, Ny: int) -> ca.Function:
    """[Y_T; Y_Flin; origin] -> [F; dF/dY_T; dF/dY_Flin] over the horizon. One vector in and one out:
    each CasADi argument costs a numpy conversion, more than the arithmetic."""
    yT, yF, org = ca.SX.sym("yT", Ny), ca.SX.sym("yF", Ny), ca.SX.sym("org", ORIGIN)
    soft = softening.symbolic(org[0] + yT)
    F = soft * (org[1] + yF) - org[2]
    dT = ca.diag(ca.jacobian(F, yT))
    dF = ca.diag(ca.jacobian(F, yF))
    return ca.Function("soften", [ca.vertcat(yT, yF, org)], [ca.vertcat(F, dT, dF)])


def _shift(blocks: tuple[int, ...], n: int, n_moves: int) -> np.ndarray:
    """The warm start's shift of all ``n`` variables: each closed loop's moves one period on, the
    slacks kept."""
    nb = len(blocks)
    shift = np.eye(n)
    S1 = _shift_matrix(blocks)
    for k in range(n_moves // nb):
        shift[k * nb : (k + 1) * nb, k * nb : (k + 1) * nb] = S1
    return shift


def _bounds(expr: ca.SX, p: ca.SX) -> tuple[np.ndarray, np.ndarray]:
    """(d expr/dp, expr at p = 0) of a bound vector affine in p (open entries: +-inf constants)."""
    f = ca.Function("bounds", [p], [ca.jacobian(expr, p), expr])
    Jp, e0 = f(ca.DM.zeros(p.numel()))
    return np.array(Jp), np.array(e0).ravel()
