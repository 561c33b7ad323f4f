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
    free_move_count,
    move_block_lengths,
    reach_table,
)
from fswmpc.controllers.mpc.qp_terms import QPShape, QPSymbols, Row, qp_symbols, write_terms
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
    shape = _qp_shape(model, params, limits, Ts, (temperature_loop, force_loop), sc)
    sym = qp_symbols(shape)
    terms = write_terms(shape, sym)
    free = sym.free
    w = ca.vertcat(*free, *sym.slacks, *terms.row_slacks, *terms.extra)
    g, lo_e, hi_e, kinds, l_inf, u_inf = _constraint_rows(terms.rows)
    adaptive = shape.S > 1 and params.robust_weights == "adaptive"
    P, Amat, Mmat, cvec, parts = _extract(terms.J, w, g, lo_e, hi_e, sym, sc.weights, adaptive)

    density = np.count_nonzero(Mmat) / Mmat.size
    n_free = sum(v.numel() for v in free)
    closed, n_sh = shape.closed, shape.n_sh
    first = (0 if closed[0] else None, (n_sh if closed[0] else 0) if closed[1] else None)
    return QPData(
        P=P,
        A=sp.csc_matrix(Amat),
        M=Mmat if density > 0.25 else sp.csr_matrix(Mmat),
        c=cvec,
        l_inf=l_inf,
        u_inf=u_inf,
        first=first,
        slack=_ceiling_slacks(n_free, shape.S, terms.soft_of),
        blocks=shape.blocks,
        layout=shape.lay,
        scale=shape.scale,
        formulation=params.formulation,
        kinds=kinds,
        scenarios=sc,
        shared_blocks=n_sh,
        weight_parts=parts,
    )


def _qp_shape(
    model: ModelParams,
    params: MPCParams,
    limits: Limits,
    Ts: float,
    closed: tuple[bool, bool],
    sc: ScenarioSet,
) -> QPShape:
    """The sizes of the QP: the scenario models, the horizon, the free moves and their blocks (the
    free samples are the nominal model's, so every scenario's commands share one time grid)."""
    augs = scenario_models(sc.plants, Ts)
    S, nxs = len(augs), augs[0].nx
    Ny = int(round(params.horizon_s / Ts))
    reaches = [checked_reach(a, Ny) for a in augs]
    Nu = free_move_count(reach_table(augment_input_disturbances(discretize(model, Ts)), Ny).any(axis=0), Ny)
    blocks = move_block_lengths(Nu, params.move_blocks)
    nb = len(blocks)
    n_sh = nb if S == 1 else min(nb, shared_block_count(blocks, params.robust_horizon_s, Ts))
    if params.formulation == "sparse" and S > 1:
        raise ValueError("the multi-stage MPC is written in the condensed form only")
    lay = ParamLayout(S * nxs, Ny, Nu, S, bands=S > 1)
    scale = np.array([limits.rpm_rate * Ts, limits.z_rate * Ts])
    return QPShape(params, Ts, augs, reaches, Ny, Nu, blocks, n_sh, lay, scale, closed)


def _constraint_rows(rows: list[Row]) -> tuple[ca.SX, ca.SX, ca.SX, tuple[str, ...], np.ndarray, np.ndarray]:
    """The rows stacked: g, its bounds (0 where open), the kind of each row and the open rows of l
    (-inf) and of u (+inf)."""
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
    return g, ca.vertcat(*lo_parts), ca.vertcat(*hi_parts), tuple(kinds), np.flatnonzero(lo_inf), np.flatnonzero(hi_inf)


def _extract(
    J: ca.SX,
    w: ca.SX,
    g: ca.SX,
    lo_e: ca.SX,
    hi_e: ca.SX,
    sym: QPSymbols,
    weights: tuple[float, ...],
    adaptive: bool,
) -> tuple[sp.csc_matrix, sp.csr_matrix, np.ndarray, np.ndarray, WeightParts | None]:
    """P (upper triangle), A, M and c at the scenario ``weights``, with the parts per scenario weight
    when ``adaptive``: J is quadratic in w, g affine in w, everything affine in p."""
    p, omega = sym.p, sym.omega
    n_par = p.numel()
    H, grad = ca.hessian(J, w)
    w0 = ca.DM.zeros(w.numel())
    q_e = ca.substitute(grad, w, w0)
    g0 = ca.substitute(g, w, w0)
    Ag = ca.jacobian(g, w)
    vec = ca.vertcat(q_e, lo_e - g0, hi_e - g0)
    f = ca.Function("mpc_qp", [p, omega], [H, Ag])
    f_vec = ca.Function("mpc_qp_vec", [p, omega], [vec])
    H_v, A_v = f(ca.DM.zeros(n_par), ca.DM(weights))
    P = sp.triu(_to_scipy(H_v), format="csc")
    Amat = _to_scipy(A_v).tocsr()
    Mmat, cvec = affine_map(f_vec, n_par, weights)
    f_q = ca.Function("mpc_qp_q", [p, omega], [q_e])
    parts = _weight_parts(f, f_q, n_par, omega.numel(), P) if adaptive else None
    return P, Amat, Mmat, cvec, parts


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
