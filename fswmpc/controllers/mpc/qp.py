"""QP of the MPC: written once with CasADi, its matrices and parameter maps extracted for the solver."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from fswmpc.controllers.mpc.moves import (
    ParamLayout,
    checked_reach,
    command_trajectories,
    free_move_count,
    move_block_lengths,
    reach_table,
    reference_moves,
)
from fswmpc.controllers.mpc.scenarios import ScenarioSet, nominal_set, scenario_models
from fswmpc.controllers.observer import augment_input_disturbances
from fswmpc.models.discrete import discretize
from fswmpc.recipe import Limits, ModelParams, MPCParams


@dataclass(frozen=True)
class QPData:
    """A QP in OSQP's form (DAQP takes it too) whose vectors are affine in the parameters: [q; l; u] = M p + c."""

    P: sp.csc_matrix  # upper triangle
    A: sp.csc_matrix
    M: np.ndarray | sp.csr_matrix
    c: np.ndarray
    l_inf: np.ndarray  # rows of l that are -inf
    u_inf: np.ndarray  # rows of u that are +inf
    first: tuple[int | None, int | None]  # index of the first move (w, z) if that loop is closed
    slack: tuple[np.ndarray, np.ndarray]  # indices of the ceiling slacks of T and of F
    blocks: tuple[int, ...]
    layout: ParamLayout
    scale: np.ndarray  # (rpm, mm) per unit move (= the rate limit over one period)
    formulation: str
    kinds: tuple[str, ...]  # what each constraint row is: rate0/1, bound0/1, ceil<o>:<j>:<s>, slack, eq
    scenarios: ScenarioSet
    shared_blocks: int  # move blocks every scenario shares (the robust horizon)
    weight_parts: WeightParts | None = None  # multi-stage, adaptive weights: the QP per scenario weight

    @property
    def n(self) -> int:
        return self.P.shape[0]

    @property
    def m(self) -> int:
        return self.A.shape[0]


def _dm(a: np.ndarray) -> ca.DM:
    return ca.DM(sp.csc_matrix(a))


def _to_scipy(d: ca.DM) -> sp.csc_matrix:
    d = ca.DM(d)
    rows, cols = d.sparsity().get_triplet()
    return sp.csc_matrix((np.asarray(d.nonzeros(), float), (rows, cols)), shape=d.shape)


def shared_block_count(blocks: tuple[int, ...], robust_horizon_s: float, Ts: float) -> int:
    """Move blocks that start within ``robust_horizon_s``: shared by every scenario (at least the first)."""
    starts = np.cumsum((0, *blocks[:-1])) * Ts
    return max(1, int(np.count_nonzero(starts < robust_horizon_s - 1e-9)))


def _ceiling_slacks(n_free: int, scenarios: int, soft_of: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the slacks of the T and F ceiling rows (after the free moves); ``soft_of``: the
    (output, side) of each multi-stage slack (side 1: the band's upper edge, in the ceiling's row)."""
    if not soft_of:  # one (s_T, s_F) per scenario
        idx = n_free + np.arange(2 * scenarios).reshape(scenarios, 2)
        return idx[:, 0], idx[:, 1]
    ceiling = [[k for k, (o, side) in enumerate(soft_of) if side and o == out] for out in (0, 1)]
    return n_free + np.array(ceiling[0], int), n_free + np.array(ceiling[1], int)


@functools.lru_cache(maxsize=16)
def build_qp(
    model: ModelParams,
    params: MPCParams,
    limits: Limits,
    Ts: float,
    temperature_loop: bool,
    force_loop: bool,
    scenarios: ScenarioSet | None = None,
) -> QPData:
    """Write the MPC problem with CasADi and extract its matrices and parameter maps (once).

    Outputs are predicted over ``horizon_s`` (Ny samples); commands are free
    over the first Ny - (longest delay of ``model``) samples, since a later command can no
    longer be seen inside the horizon, and continue at the disturbance-following
    rate after that. The decision variables are the moves (per-period command
    changes), constant within a move block, in units of the rate limit over
    one period, so the hard rate limits are unit boxes. (Commands at block
    ends as variables condition the Hessian better, but a rate limit active
    over many periods then becomes a chain of difference constraints that
    OSQP resolves slowly.) An open loop's command is a parameter: its
    rate-limited program.

    With ``scenarios`` (multi-stage), the outputs are predicted for every scenario
    plant from its own estimate; the move blocks inside ``robust_horizon_s`` are
    shared, the later ones are each scenario's own; the cost is the scenarios'
    weighted sum (the expected cost); bounds and rate limits hold for every
    scenario's moves and every scenario has its own slacks (``robust_slack``: one per
    output and band edge over the horizon, or one per soft row), penalised at the full
    ``weight_slack`` (``weight_slack_F`` on force rows) whatever the scenario's weight,
    without s >= 0 rows (a slack is never negative at the optimum; the rows only made
    OSQP's active sets degenerate).
    Soft rows sit on every ``robust_band_stride``-th sample from the first one a command
    reaches, and on the last.
    """
    if not (temperature_loop or force_loop):
        raise ValueError("no closed loop: nothing to optimise")
    sc = scenarios if scenarios is not None else nominal_set(model)
    augs = scenario_models(sc.plants, Ts)
    S, nxs = len(augs), augs[0].nx
    Ny = int(round(params.horizon_s / Ts))
    reaches = [checked_reach(a, Ny) for a in augs]
    Nu = free_move_count(reach_table(augment_input_disturbances(discretize(model, Ts)), Ny).any(axis=0), Ny)
    blocks = move_block_lengths(Nu, params.move_blocks)
    nb = len(blocks)
    n_sh = nb if S == 1 else min(nb, shared_block_count(blocks, params.robust_horizon_s, Ts))
    sparse = params.formulation == "sparse"
    if sparse and S > 1:
        raise ValueError("the multi-stage MPC is written in the condensed form only")
    lay = ParamLayout(S * nxs, Ny, Nu, S, bands=S > 1)
    scale = np.array([limits.rpm_rate * Ts, limits.z_rate * Ts])
    closed = (temperature_loop, force_loop)
    w_out = (params.weight_T if temperature_loop else 0.0, params.weight_F if force_loop else 0.0)
    w_move = (params.weight_move_rpm, params.weight_move_z)
    y_sc = (params.T_scale_degC, params.F_scale_N)

    p = ca.SX.sym("p", lay.size)
    refs = (p[lay.r_T], p[lay.r_F])
    u_lo, u_hi, y_hi = p[lay.u_lo], p[lay.u_hi], p[lay.y_hi]
    fwd = [p[lay.fwd(ch)] for ch in (0, 1)]  # feedforward at the last command, then now .. Ny-1
    # the nominal: one slack per output for all its ceiling rows; multi-stage: see soft_slack below
    slacks = [ca.SX.sym(f"s{i}", 2) for i in range(S)] if not lay.bands else []
    row_slacks: list[ca.SX] = []
    soft_slack: dict[tuple[int, ...], ca.SX] = {}  # (scenario, output, side[, sample]): its slack
    soft_of: list[tuple[int, int]] = []  # (output, side) of each of row_slacks
    w_slack = params.slack_weights
    shared = [ca.SX.sym(f"v{ch}", n_sh) if closed[ch] else None for ch in (0, 1)]
    own = [
        [ca.SX.sym(f"v{ch}_{i}", nb - n_sh) if closed[ch] and nb > n_sh else None for ch in (0, 1)] for i in range(S)
    ]
    rows: list[tuple[ca.SX, ca.SX | None, ca.SX | None, str]] = []  # (g, lo, hi, kind)
    J = 0
    h = int(round(params.ref_smoothing_s / (2 * Ts)))
    du_fwd = [ca.vertcat(fwd[0][j + 1] - fwd[0][j], fwd[1][j + 1] - fwd[1][j]) for j in range(Ny)]
    extra: list[ca.SX] = []
    # the scenarios' weights as a symbol: the cost is linear in them, so the Hessian and the q map
    # split into a common part and one part per scenario (adaptive weights recombine them online)
    omega = ca.SX.sym("omega", S)
    for i, (aug, reach) in enumerate(zip(augs, reaches, strict=True)):
        wgt = omega[i]
        xa0 = p[lay.xa_of(i)]
        seen = reach.any(axis=0)  # (out, j) reached by some command
        A, B, C = _dm(aug.A), _dm(aug.B), _dm(aug.C)
        s = slacks[i] if not lay.bands else None
        du_ref, ff, lag = reference_moves(aug, seen, p, lay, xa0, closed, h, Ts)
        du_ref = [d + du_fwd[j] for j, d in enumerate(du_ref)]  # the feedforward's own moves are free too
        move = [
            [shared[ch][b] if b < n_sh else own[i][ch][b - n_sh] for b in range(nb)] if closed[ch] else None
            for ch in (0, 1)
        ]
        fwd_tail = [[fwd[ch][Nu + k + 1] - fwd[ch][Nu] for k in range(Ny - Nu)] for ch in (0, 1)]
        traj, moves = command_trajectories(p, lay, closed, blocks, move, scale, du_ref, ff, fwd_tail)
        for mv in moves:
            if mv.index >= n_sh or i == 0:  # a shared block's rows once
                rows.append((mv.v, ca.SX(-1.0), ca.SX(1.0), f"rate{mv.ch}"))
                rows.append((mv.end, u_lo[mv.ch], u_hi[mv.ch], f"bound{mv.ch}"))  # at block ends: linear in between
            for e in mv.errors:
                J += wgt * w_move[mv.ch] * e**2

        if sparse:
            U = ca.SX.sym("U", 2, Ny)
            X = ca.SX.sym("X", aug.nx, Ny)
            extra = [ca.vec(U), ca.vec(X)]
        x = xa0
        for j in range(Ny):
            u = ca.vertcat(traj[0][j] - fwd[0][j + 1], traj[1][j] - fwd[1][j + 1])  # the model's input
            if sparse:
                rows.append((U[:, j] - u, ca.SX.zeros(2), ca.SX.zeros(2), "eq"))
                zeros = ca.SX.zeros(aug.nx)
                rows.append((X[:, j] - ca.mtimes(A, x) - ca.mtimes(B, U[:, j]), zeros, zeros, "eq"))
                x = X[:, j]
            else:
                x = ca.mtimes(A, x) + ca.mtimes(B, u)
            y = ca.mtimes(C, x)
            for o in (0, 1):
                J += wgt * w_out[o] * ((y[o] - refs[o][j]) / y_sc[o]) ** 2
                # A ceiling row no free command can change (inside the delay) is left out: it would
                # only inflate the slack with violations nobody can prevent. A ceiling acts only
                # through its own loop: a temperature ceiling enforced with z* alone (force-only
                # weld) fights the force loop and, on a plant off the model, drives it into
                # oscillation (benchmarks/mismatch_sweep.py).
                if not closed[o] or not any(closed[ch] and reach[ch, o, j] for ch in (0, 1)):
                    continue
                if not lay.bands:
                    rows.append((y[o] - y_sc[o] * s[o] - y_hi[o], None, ca.SX(0.0), f"ceil{o}:{j}:{i}"))
                elif (j - lag[o]) % params.robust_band_stride == 0 or j == Ny - 1:
                    # multi-stage: the band's upper edge, already capped at the ceiling, in the ceiling's
                    # row; slacks per robust_slack (see the docstring)
                    for side, kind in ((1, "ceil"), (0, "undr")):
                        key = (i, o, side) if params.robust_slack == "horizon" else (i, o, side, j)
                        if key not in soft_slack:
                            soft_slack[key] = ca.SX.sym(f"s{kind}{o}_{j}_{i}")
                            row_slacks.append(soft_slack[key])
                            soft_of.append((o, side))
                        sj = soft_slack[key]
                        edge = y[o] + (-1 if side else 1) * y_sc[o] * sj - p[lay.band(o, side)][j]
                        lim = (None, ca.SX(0.0)) if side else (ca.SX(0.0), None)
                        rows.append((edge, *lim, f"{kind}{o}:{j}:{i}"))
        if not lay.bands:
            J += w_slack[0] * s[0] ** 2 + w_slack[1] * s[1] ** 2
            rows.append((s, ca.SX.zeros(2), None, "slack"))
    if row_slacks:
        J += ca.dot(ca.DM([w_slack[o] for o, _ in soft_of]), ca.vertcat(*row_slacks) ** 2)

    free = [v for v in shared if v is not None] + [v for vs in own for v in vs if v is not None]
    w = ca.vertcat(*free, *slacks, *row_slacks, *extra)
    g = ca.vertcat(*[r[0] for r in rows])
    kinds: list[str] = []
    lo_parts, hi_parts, lo_inf, hi_inf = [], [], [], []
    for gi, lo, hi, kind in rows:
        k = gi.numel()
        kinds += [kind] * k
        lo_parts.append(ca.SX.zeros(k) if lo is None else (lo * ca.SX.ones(k) if lo.numel() == 1 else lo))
        hi_parts.append(ca.SX.zeros(k) if hi is None else (hi * ca.SX.ones(k) if hi.numel() == 1 else hi))
        lo_inf += [lo is None] * k
        hi_inf += [hi is None] * k
    lo_e, hi_e = ca.vertcat(*lo_parts), ca.vertcat(*hi_parts)

    # Extraction: J is quadratic in w, g affine in w, everything affine in p.
    H, grad = ca.hessian(J, w)
    w0 = ca.DM.zeros(w.numel())
    q_e = ca.substitute(grad, w, w0)
    g0 = ca.substitute(g, w, w0)
    Ag = ca.jacobian(g, w)
    vec = ca.vertcat(q_e, lo_e - g0, hi_e - g0)
    f = ca.Function("mpc_qp", [p, omega], [H, Ag])
    f_vec = ca.Function("mpc_qp_vec", [p, omega], [vec])
    H_v, A_v = f(ca.DM.zeros(lay.size), ca.DM(sc.weights))
    P = sp.triu(_to_scipy(H_v), format="csc")
    Amat = _to_scipy(A_v).tocsr()
    Mmat, cvec = affine_map(f_vec, lay.size, sc.weights)
    f_q = ca.Function("mpc_qp_q", [p, omega], [q_e])
    parts = _weight_parts(f, f_q, lay.size, S, P) if S > 1 and params.robust_weights == "adaptive" else None

    density = np.count_nonzero(Mmat) / Mmat.size
    n_free = sum(v.numel() for v in free)
    first = (0 if closed[0] else None, (n_sh if closed[0] else 0) if closed[1] else None)
    return QPData(
        P=P,
        A=sp.csc_matrix(Amat),
        M=Mmat if density > 0.25 else sp.csr_matrix(Mmat),
        c=cvec,
        l_inf=np.flatnonzero(lo_inf),
        u_inf=np.flatnonzero(hi_inf),
        first=first,
        slack=_ceiling_slacks(n_free, S, soft_of),
        blocks=blocks,
        layout=lay,
        scale=scale,
        formulation=params.formulation,
        kinds=tuple(kinds),
        scenarios=sc,
        shared_blocks=n_sh,
        weight_parts=parts,
    )


@dataclass(frozen=True)
class WeightParts:
    """The multi-stage QP per scenario weight: P.data = P0 + w @ P_s and q = q0(p) + sum_s w_s (M_s p + c_s),
    on the pattern of ``QPData.P``; the constraint rows do not depend on the weights."""

    P0: np.ndarray  # (nnz,) the common part (slack penalties)
    P_s: np.ndarray  # (S, nnz) each scenario's part per unit weight
    M_s: sp.csr_matrix  # (S * n, params): each scenario's q map per unit weight, stacked (3 % filled)
    c_s: np.ndarray  # (S, n)

    def q_offset(self, p: np.ndarray, dw: np.ndarray) -> np.ndarray:
        """What weights changed by ``dw`` add to q at parameters ``p``."""
        S = len(dw)
        return dw @ ((self.M_s @ p).reshape(S, -1) + self.c_s)


def affine_map(fn: ca.Function, n_par: int, omega) -> tuple[np.ndarray, np.ndarray]:
    """``M`` and ``c`` of ``fn(p, omega) = M p + c``, a function affine in ``p``: one batched evaluation
    at 0 and at the unit vectors. Ten times quicker than CasADi's symbolic Jacobian of a multi-stage
    QP (0.2 s against 2.6 s at nine scenarios), and as exact: an entry that does not depend on ``p_k``
    is computed by the same operations at 0 and at ``e_k``, so it stays an exact zero; the others
    carry one rounding of ``c`` (1e-16 relative)."""
    pts = np.hstack([np.zeros((n_par, 1)), np.eye(n_par)])
    w = ca.repmat(ca.DM(np.asarray(omega, float)), 1, n_par + 1)
    out = np.asarray(fn.map(n_par + 1)(pts, w), float)
    c = out[:, 0].copy()
    return out[:, 1:] - c[:, None], c


def _weight_parts(f: ca.Function, f_q: ca.Function, n_par: int, S: int, P: sp.csc_matrix) -> WeightParts:
    """Split the QP into its weight-free part and one part per unit scenario weight (all linear in
    the weights: evaluations at 0 and at the unit vectors)."""
    p0 = ca.DM.zeros(n_par)

    def at(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        H_v, _ = f(p0, ca.DM(w))
        Pw = sp.triu(_to_scipy(H_v), format="csc")
        if Pw.nnz != P.nnz or not (np.array_equal(Pw.indices, P.indices) and np.array_equal(Pw.indptr, P.indptr)):
            raise RuntimeError("the Hessian's pattern depends on the scenario weights")
        M, c = affine_map(f_q, n_par, w)
        return Pw.data, M, c

    P0, M0, c0 = at(np.zeros(S))
    P_s, M_s, c_s = [], [], []
    for i in range(S):
        Pi, Mi, ci = at(np.eye(S)[i])
        P_s.append(Pi - P0)
        M_s.append(Mi - M0)
        c_s.append(ci - c0)
    return WeightParts(P0, np.array(P_s), sp.csr_matrix(np.vstack(M_s)), np.array(c_s))
