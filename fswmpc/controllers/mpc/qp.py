"""QP of the MPC: written once with CasADi, its matrices and parameter maps extracted for OSQP."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from fswmpc.controllers.mpc.scenarios import ScenarioSet, nominal_set, scenario_models
from fswmpc.controllers.observer import AugmentedModel, augment_input_disturbances
from fswmpc.models.discrete import discretize
from fswmpc.recipe import Limits, ModelParams, MPCParams


def move_block_lengths(steps: int, moves: int) -> tuple[int, ...]:
    """Lengths of ``moves`` blocks covering ``steps`` periods, short first, growing later.

    Within a block the move (rate) is constant, so every period still obeys
    the rate limit. ``moves == 0`` or ``moves >= steps`` gives one move per period.
    """
    if moves <= 0 or moves >= steps:
        return (1,) * steps
    expo = math.log(steps) / math.log(moves) if moves > 1 else 1.0
    ends = []
    last = 0
    for i in range(1, moves + 1):
        e = int(round(steps * (i / moves) ** expo))
        e = max(e, last + 1)
        e = min(e, steps - (moves - i))
        ends.append(e)
        last = e
    ends[-1] = steps
    return tuple(b - a for a, b in zip([0, *ends[:-1]], ends, strict=True))


@dataclass(frozen=True)
class ParamLayout:
    """Where each group sits in the parameter vector p of the QP maps.

    p = [x_a (estimates: one per scenario, each of nxa / scenarios states), u_prev (2),
    T* (Ny), F* (Ny), w program (Nu), z program (Nu), u_lo (2), u_hi (2), y_hi (2),
    w feedforward (Ny + 1), z feedforward (Ny + 1), and with several scenarios the bands
    (T low, T high, F low, F high; Ny each)], all deviations from the values at start; a
    feedforward's first value is the one inside u_prev.
    """

    nxa: int
    Ny: int
    Nu: int
    scenarios: int = 1
    bands: bool = False

    def _at(self, i: int, n: int) -> slice:
        return slice(i, i + n)

    def xa_of(self, s: int) -> slice:
        """The estimate of scenario ``s``."""
        n = self.nxa // self.scenarios
        return self._at(s * n, n)

    @property
    def xa(self) -> slice:
        return self._at(0, self.nxa)

    @property
    def u_prev(self) -> slice:
        return self._at(self.nxa, 2)

    @property
    def r_T(self) -> slice:
        return self._at(self.nxa + 2, self.Ny)

    @property
    def r_F(self) -> slice:
        return self._at(self.nxa + 2 + self.Ny, self.Ny)

    def program(self, ch: int) -> slice:
        return self._at(self.nxa + 2 + 2 * self.Ny + ch * self.Nu, self.Nu)

    @property
    def u_lo(self) -> slice:
        return self._at(self.nxa + 2 + 2 * self.Ny + 2 * self.Nu, 2)

    @property
    def u_hi(self) -> slice:
        return self._at(self.nxa + 4 + 2 * self.Ny + 2 * self.Nu, 2)

    @property
    def y_hi(self) -> slice:
        return self._at(self.nxa + 6 + 2 * self.Ny + 2 * self.Nu, 2)

    def fwd(self, ch: int) -> slice:
        return self._at(self.nxa + 8 + 2 * self.Ny + 2 * self.Nu + ch * (self.Ny + 1), self.Ny + 1)

    def band(self, o: int, side: int) -> slice:
        """Multi-stage only: the band output ``o`` must stay below (side 1) or above (side 0) over the horizon."""
        if not self.bands:
            raise IndexError("this layout has no bands (one scenario)")
        return self._at(self.nxa + 10 + 4 * self.Ny + 2 * self.Nu + (2 * o + side) * self.Ny, self.Ny)

    @property
    def size(self) -> int:
        return self.nxa + 10 + 4 * self.Ny + 2 * self.Nu + (4 * self.Ny if self.bands else 0)


@dataclass(frozen=True)
class QPData:
    """A QP in OSQP form whose vectors are affine in the parameters: [q; l; u] = M p + c."""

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


def reach_table(aug: AugmentedModel, steps: int) -> np.ndarray:
    """reach[ch, out, j]: does command ``ch`` sent now change output ``out`` j+1 samples ahead?

    Output j+1 samples ahead sees the command u(k) iff C A^i B != 0 for some
    i <= j; the leading False entries are the delay.
    """
    nu, ny = aug.B.shape[1], aug.C.shape[0]
    reach = np.zeros((nu, ny, steps), bool)
    AiB = aug.B.copy()
    tol = 1e-12 * max(1.0, float(np.abs(aug.C).max()))
    for i in range(steps):
        hit = (np.abs(aug.C @ AiB) > tol).T  # (nu, ny)
        reach[:, :, i] = hit | (reach[:, :, i - 1] if i else False)
        AiB = aug.A @ AiB
    return reach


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
    reaches = [reach_table(a, Ny) for a in augs]
    for reach in reaches:
        if not reach.any(axis=0)[:, -1].all():
            raise ValueError(f"a horizon of {Ny} samples does not reach beyond the delays")
    seen_nom = reach_table(augment_input_disturbances(discretize(model, Ts)), Ny).any(axis=0)
    dead = int(max(np.argmax(seen_nom[o]) for o in range(seen_nom.shape[0])))
    Nu = Ny - dead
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
    u_prev = p[lay.u_prev]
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
        ff = -Ts * xa0[aug.slope.start : aug.slope.stop]  # moves that follow the disturbance ramp
        seen = reach.any(axis=0)  # (out, j) reached by some command
        A, B, C = _dm(aug.A), _dm(aug.B), _dm(aug.C)
        s = slacks[i] if not lay.bands else None
        # Reference moves: what a static inverse of the model would do to follow the
        # previewed set-points (each aligned with its output's delay) and the estimated
        # disturbance drift. Moves are penalised relative to these, so following the
        # preview costs little while feedback corrections are damped by the move
        # weights: robustness to model mismatch without giving up tracking.
        nxp = aug.nx_plant
        G0 = aug.C[:, :nxp] @ np.linalg.solve(np.eye(nxp) - aug.A[:nxp, :nxp], aug.B[:nxp])
        lag = [int(np.argmax(seen[o])) for o in (0, 1)]

        def u_ref(j: int, G0=G0, lag=lag) -> ca.SX:
            """Commands that hold the set-points reached j samples after now, statically."""
            r = [refs[o][min(max(j + lag[o], 0), Ny - 1)] for o in (0, 1)]
            other = [p[lay.program(ch)][min(max(j, 0), Nu - 1)] if j >= 0 else u_prev[ch] for ch in (0, 1)]
            if closed[0] and closed[1]:
                return ca.mtimes(ca.DM(np.linalg.inv(G0)), ca.vertcat(*r))
            if closed[0]:
                return ca.vertcat((r[0] - G0[0, 1] * other[1]) / G0[0, 0], 0)
            return ca.vertcat(0, (r[1] - G0[1, 0] * other[0]) / G0[1, 1])

        # Spread over a centred window, so a set-point step asks for a ramp, not a jump.
        du_ref = [(u_ref(j + h) - u_ref(j - h - 1)) / (2 * h + 1) + ff + du_fwd[j] for j in range(Nu)]
        # command trajectories u_c(j), j = 0..Ny-1, as expressions
        traj: list[list[ca.SX]] = [[], []]
        for ch in (0, 1):
            if not closed[ch]:
                prog = p[lay.program(ch)]
                traj[ch] = [prog[min(j, Nu - 1)] for j in range(Ny)]
                continue
            prev = u_prev[ch]
            for b, L in enumerate(blocks):
                v = shared[ch][b] if b < n_sh else own[i][ch][b - n_sh]
                du = scale[ch] * v
                end = prev + L * du
                if b >= n_sh or i == 0:  # a shared block's rows once
                    rows.append((v, ca.SX(-1.0), ca.SX(1.0), f"rate{ch}"))
                    rows.append((end, u_lo[ch], u_hi[ch], f"bound{ch}"))  # at block ends: linear in between
                for step in range(L):
                    traj[ch].append(prev + (step + 1) * du)
                    J += wgt * w_move[ch] * ((du - du_ref[len(traj[ch]) - 1][ch]) / scale[ch]) ** 2
                prev = end
            for k in range(Ny - Nu):
                traj[ch].append(prev + (k + 1) * ff[ch] + fwd[ch][Nu + k + 1] - fwd[ch][Nu])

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
    f = ca.Function("mpc_qp", [p, omega], [H, Ag, ca.jacobian(vec, p), vec])
    H_v, A_v, M_v, c_v = f(ca.DM.zeros(lay.size), ca.DM(sc.weights))
    P = sp.triu(_to_scipy(H_v), format="csc")
    Amat = _to_scipy(A_v).tocsr()
    Mmat = _to_scipy(M_v).toarray()
    cvec = np.asarray(c_v, float).ravel()
    parts = _weight_parts(f, lay.size, S, P) if S > 1 and params.robust_weights == "adaptive" else None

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


def _weight_parts(f: ca.Function, n_par: int, S: int, P: sp.csc_matrix) -> WeightParts:
    """Split the QP into its weight-free part and one part per unit scenario weight (all linear in
    the weights: evaluations at 0 and at the unit vectors)."""
    n = P.shape[0]
    p0 = ca.DM.zeros(n_par)

    def at(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        H_v, _, M_v, c_v = f(p0, ca.DM(w))
        Pw = sp.triu(_to_scipy(H_v), format="csc")
        if Pw.nnz != P.nnz or not (np.array_equal(Pw.indices, P.indices) and np.array_equal(Pw.indptr, P.indptr)):
            raise RuntimeError("the Hessian's pattern depends on the scenario weights")
        return Pw.data, _to_scipy(M_v).toarray()[:n], np.asarray(c_v, float).ravel()[:n]

    P0, M0, c0 = at(np.zeros(S))
    P_s, M_s, c_s = [], [], []
    for i in range(S):
        Pi, Mi, ci = at(np.eye(S)[i])
        P_s.append(Pi - P0)
        M_s.append(Mi - M0)
        c_s.append(ci - c0)
    return WeightParts(P0, np.array(P_s), sp.csr_matrix(np.vstack(M_s)), np.array(c_s))
