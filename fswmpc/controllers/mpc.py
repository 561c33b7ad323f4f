"""Delay-aware model-predictive control of temperature and force (CasADi + OSQP).

Prediction model: the recipe's coupled model at the control period
(:func:`fswmpc.models.discrete.discretize`, Table 1's whole-cell delays as
delay-line states: 17 states at 0.05 s), augmented with drifting input
disturbances and estimated by a stationary Kalman filter
(:mod:`fswmpc.controllers.observer`). Because the delays are states, the
optimiser knows that a command only shows up 0.3-0.4 s later, and because
the set-point schedules are known ahead (``Plan.T_ref``/``F_ref``), it moves
early enough for the measurement to meet the future set-point on time.

The problem solved every period. Outputs are predicted ``horizon_s`` ahead
(Ny = 40 samples); the commands are free over the samples a command can
still show in (Ny minus the longer delay), as per-period moves du = S v,
constant within blocks of growing length (``move_blocks``), with S = rate
limit x Ts so that the hard rate limits are the unit box |v| <= 1:

    min  sum_j wT ((T_j - T*_j)/T_sc)^2 + wF ((F_j - F*_j)/F_sc)^2
         + sum_j w_rpm ((dw_j - dw_ref_j)/(rpm_rate Ts))^2 + w_z ((dz_j - dz_ref_j)/(z_rate Ts))^2
         + w_slack (s_T^2 + s_F^2)
    s.t. |v_j| <= 1                                      (hard rate limits)
         u_min <= u_prev + sum_i<=j du_i <= u_max         (hard bounds, at block ends)
         T_j <= T_ceil + T_sc s_T,  F_j <= F_ceil + F_sc s_F,  s >= 0   (soft ceilings)

The reference moves du_ref are what a static inverse of the model would do
to follow the previewed set-points (spread over ``ref_smoothing_s``), plus
-Ts x the estimated disturbance slopes, plus the moves of the recipe's
``[feedforward]`` over the horizon. Following the preview and ramps is
therefore almost free (no lag on fig21, no lasting error after a ramp), and
the move weights damp only feedback corrections: that is what keeps the loop
stable for plants +-30 % in gain, +-25 % in delay, +-30 % in natural
frequency (``benchmarks/mismatch_sweep.py``). The previewed set-points are
clamped to the ceilings, so the optimiser never aims where the slack must
pay; ceiling rows nothing can change any more (inside the delay) are left
out. An open loop's command is a parameter of the problem (its program,
bounded and rate limited); its output has neither weight nor ceiling.

Feedforward (``Plan.feedforward``, offsets by position along the seam) is a
known future input: its values at the positions the tool will reach over
the horizon are parameters. The commands the QP chooses are the whole
commands sent; the model is driven by them less the feedforward (it
compensates a disturbance the model does not have, and the observer keeps
estimating only what the feedforward leaves), and following the
feedforward's moves is free. So the optimiser starts a feedforward move
early where the rate limits or bounds would otherwise delay it.

CasADi writes the problem once, symbolically, and yields the constant
Hessian and constraint matrix and the affine maps from the parameters
(estimate, last command, preview, programs, bounds) to the vectors q, l, u.
OSQP is set up once per weld; each step only evaluates those maps (numpy)
and calls ``update(q=, l=, u=)`` and a warm-started ``solve``. Condensed
(moves only) and sparse (moves, commands and states) forms are both
available and solve the same problem; the condensed one is the default: on
this problem it needs ~20 OSQP iterations of a few microseconds, the sparse
one thousands of ten times dearer ones (``benchmarks/mpc_step_time.py``).

Safe answer: if OSQP does not return "solved" (iteration or time limit,
numerical trouble) or the step overruns ``time_budget_ms`` (live only: a simulation
has no wall-time limit, ``Controller.wall_time_limits``), the step falls
back to the paper's integral law, which is kept aligned with the applied
commands every step so the switch is bumpless; the step is reported with
status "fallback" and the solver's status. Commands always pass the
recipe's limiter, so bounds and rate limits hold exactly whatever the solver
returned.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp

from fswmpc.controllers.base import Controller, StepResult
from fswmpc.controllers.integral import DecoupledIntegral
from fswmpc.controllers.observer import (
    AugmentedModel,
    DisturbanceObserver,
    augment_input_disturbances,
    kalman_gain,
)
from fswmpc.limits import LimitFlags
from fswmpc.measurement import Measurement
from fswmpc.models.discrete import discretize
from fswmpc.recipe import Limits, ModelParams, MPCParams, Recipe
from fswmpc.signals import Profile

#: OSQP status that counts as a usable answer.
SOLVED = "solved"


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

    p = [x_a (estimate), u_prev (2), T* (Ny), F* (Ny), w program (Nu), z program (Nu),
    u_lo (2), u_hi (2), y_hi (2), w feedforward (Ny + 1), z feedforward (Ny + 1)], all
    deviations from the values at start; a feedforward's first value is the one inside u_prev.
    """

    nxa: int
    Ny: int
    Nu: int

    def _at(self, i: int, n: int) -> slice:
        return slice(i, i + n)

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

    @property
    def size(self) -> int:
        return self.nxa + 10 + 4 * self.Ny + 2 * self.Nu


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
    slack: np.ndarray  # indices of (s_T, s_F)
    blocks: tuple[int, ...]
    layout: ParamLayout
    scale: np.ndarray  # (rpm, mm) per unit move (= the rate limit over one period)
    formulation: str
    kinds: tuple[str, ...]  # what each constraint row is: rate0/1, bound0/1, ceil<o>:<j>, slack, eq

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


@functools.lru_cache(maxsize=16)
def build_qp(
    model: ModelParams,
    params: MPCParams,
    limits: Limits,
    Ts: float,
    temperature_loop: bool,
    force_loop: bool,
) -> QPData:
    """Write the MPC problem with CasADi and extract its matrices and parameter maps (once).

    Outputs are predicted over ``horizon_s`` (Ny samples); commands are free
    over the first Ny - (longest delay) samples, since a later command can no
    longer be seen inside the horizon, and continue at the disturbance-following
    rate after that. The decision variables are the moves (per-period command
    changes), constant within a move block, in units of the rate limit over
    one period, so the hard rate limits are unit boxes. (Commands at block
    ends as variables condition the Hessian better, but a rate limit active
    over many periods then becomes a chain of difference constraints that
    OSQP resolves slowly.) An open loop's command is a parameter: its
    rate-limited program.
    """
    if not (temperature_loop or force_loop):
        raise ValueError("no closed loop: nothing to optimise")
    aug = augment_input_disturbances(discretize(model, Ts))
    Ny = int(round(params.horizon_s / Ts))
    reach = reach_table(aug, Ny)
    seen = reach.any(axis=0)  # (out, j) reached by some command
    if not seen[:, -1].all():
        raise ValueError(f"a horizon of {Ny} samples does not reach beyond the delays")
    dead = int(max(np.argmax(seen[o]) for o in range(seen.shape[0])))
    Nu = Ny - dead
    blocks = move_block_lengths(Nu, params.move_blocks)
    nb = len(blocks)
    lay = ParamLayout(aug.nx, Ny, Nu)
    scale = np.array([limits.rpm_rate * Ts, limits.z_rate * Ts])
    closed = (temperature_loop, force_loop)
    w_out = (params.weight_T if temperature_loop else 0.0, params.weight_F if force_loop else 0.0)
    w_move = (params.weight_move_rpm, params.weight_move_z)
    y_sc = (params.T_scale_degC, params.F_scale_N)

    p = ca.SX.sym("p", lay.size)
    xa0 = p[lay.xa]
    u_prev = p[lay.u_prev]
    refs = (p[lay.r_T], p[lay.r_F])
    u_lo, u_hi, y_hi = p[lay.u_lo], p[lay.u_hi], p[lay.y_hi]
    ff = -Ts * xa0[aug.slope.start : aug.slope.stop]  # moves that follow the disturbance ramp
    fwd = [p[lay.fwd(ch)] for ch in (0, 1)]  # feedforward at the last command, then now .. Ny-1
    s = ca.SX.sym("s", 2)
    A, B, C = _dm(aug.A), _dm(aug.B), _dm(aug.C)

    moves: list[ca.SX | None] = [ca.SX.sym(f"v{ch}", nb) if closed[ch] else None for ch in (0, 1)]
    rows: list[tuple[ca.SX, ca.SX | None, ca.SX | None, str]] = []  # (g, lo, hi, kind)
    J = 0
    # Reference moves: what a static inverse of the model would do to follow the
    # previewed set-points (each aligned with its output's delay) and the estimated
    # disturbance drift. Moves are penalised relative to these, so following the
    # preview costs little while feedback corrections are damped by the move
    # weights: robustness to model mismatch without giving up tracking.
    nxp = aug.nx_plant
    G0 = aug.C[:, :nxp] @ np.linalg.solve(np.eye(nxp) - aug.A[:nxp, :nxp], aug.B[:nxp])
    lag = [int(np.argmax(seen[o])) for o in (0, 1)]

    def u_ref(j: int) -> ca.SX:
        """Commands that hold the set-points reached j samples after now, statically."""
        r = [refs[o][min(max(j + lag[o], 0), Ny - 1)] for o in (0, 1)]
        other = [p[lay.program(ch)][min(max(j, 0), Nu - 1)] if j >= 0 else u_prev[ch] for ch in (0, 1)]
        if closed[0] and closed[1]:
            return ca.mtimes(ca.DM(np.linalg.inv(G0)), ca.vertcat(*r))
        if closed[0]:
            return ca.vertcat((r[0] - G0[0, 1] * other[1]) / G0[0, 0], 0)
        return ca.vertcat(0, (r[1] - G0[1, 0] * other[0]) / G0[1, 1])

    # Spread over a centred window, so a set-point step asks for a ramp, not a jump.
    h = int(round(params.ref_smoothing_s / (2 * Ts)))
    du_fwd = [ca.vertcat(fwd[0][j + 1] - fwd[0][j], fwd[1][j + 1] - fwd[1][j]) for j in range(Ny)]
    du_ref = [(u_ref(j + h) - u_ref(j - h - 1)) / (2 * h + 1) + ff + du_fwd[j] for j in range(Nu)]
    # command trajectories u_c(j), j = 0..Ny-1, as expressions
    traj: list[list[ca.SX]] = [[], []]
    for ch in (0, 1):
        if not closed[ch]:
            prog = p[lay.program(ch)]
            traj[ch] = [prog[min(j, Nu - 1)] for j in range(Ny)]
            continue
        v = moves[ch]
        prev = u_prev[ch]
        for b, L in enumerate(blocks):
            du = scale[ch] * v[b]
            end = prev + L * du
            rows.append((v[b], ca.SX(-1.0), ca.SX(1.0), f"rate{ch}"))
            rows.append((end, u_lo[ch], u_hi[ch], f"bound{ch}"))  # at block ends: linear in between
            for i in range(L):
                traj[ch].append(prev + (i + 1) * du)
                J += w_move[ch] * ((du - du_ref[len(traj[ch]) - 1][ch]) / scale[ch]) ** 2
            prev = end
        for i in range(Ny - Nu):
            traj[ch].append(prev + (i + 1) * ff[ch] + fwd[ch][Nu + i + 1] - fwd[ch][Nu])

    sparse = params.formulation == "sparse"
    extra: list[ca.SX] = []
    if sparse:
        U = ca.SX.sym("U", 2, Ny)
        X = ca.SX.sym("X", aug.nx, Ny)
        extra = [ca.vec(U), ca.vec(X)]
    x = xa0
    for j in range(Ny):
        u = ca.vertcat(traj[0][j] - fwd[0][j + 1], traj[1][j] - fwd[1][j + 1])  # the model's input
        if sparse:
            rows.append((U[:, j] - u, ca.SX.zeros(2), ca.SX.zeros(2), "eq"))
            rows.append(
                (
                    X[:, j] - ca.mtimes(A, x) - ca.mtimes(B, U[:, j]),
                    ca.SX.zeros(aug.nx),
                    ca.SX.zeros(aug.nx),
                    "eq",
                )
            )
            x = X[:, j]
        else:
            x = ca.mtimes(A, x) + ca.mtimes(B, u)
        y = ca.mtimes(C, x)
        for o in (0, 1):
            J += w_out[o] * ((y[o] - refs[o][j]) / y_sc[o]) ** 2
            if closed[o]:  # rows no free command can change are dropped below
                rows.append((y[o] - y_sc[o] * s[o] - y_hi[o], None, ca.SX(0.0), f"ceil{o}:{j}"))
    J += params.weight_slack * ca.sumsqr(s)
    rows.append((s, ca.SX.zeros(2), None, "slack"))

    free = [v for v in moves if v is not None]
    w = ca.vertcat(*free, s, *extra)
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
    f = ca.Function("mpc_qp", [p], [H, Ag, ca.jacobian(vec, p), vec])
    H_v, A_v, M_v, c_v = f(ca.DM.zeros(lay.size))
    P = sp.triu(_to_scipy(H_v), format="csc")
    Amat = _to_scipy(A_v).tocsr()
    Mmat = _to_scipy(M_v).toarray()
    cvec = np.asarray(c_v, float).ravel()

    # Ceiling rows that no free command can change (inside the delay) are
    # dropped: they would only inflate the slack with violations nobody can
    # prevent. A ceiling acts only through its own loop: a temperature ceiling
    # enforced with z* alone (force-only weld) fights the force loop and, on a
    # plant off the model, drives it into oscillation (benchmarks/mismatch_sweep.py).
    keep = np.ones(len(kinds), bool)
    for i, kind in enumerate(kinds):
        if kind.startswith("ceil"):
            o, j = (int(t) for t in kind[4:].split(":"))
            keep[i] = any(closed[ch] and reach[ch, o, j] for ch in (0, 1))
    m_all, nw = len(kinds), w.numel()
    Amat = Amat[keep]
    sel = np.concatenate([np.arange(nw), nw + np.flatnonzero(keep), nw + m_all + np.flatnonzero(keep)])
    Mmat, cvec = Mmat[sel], cvec[sel]
    density = np.count_nonzero(Mmat) / Mmat.size
    n_free = sum(nb for ch in (0, 1) if closed[ch])
    first = (0 if closed[0] else None, (nb if closed[0] else 0) if closed[1] else None)
    return QPData(
        P=P,
        A=sp.csc_matrix(Amat),
        M=Mmat if density > 0.25 else sp.csr_matrix(Mmat),
        c=cvec,
        l_inf=np.flatnonzero(np.array(lo_inf)[keep]),
        u_inf=np.flatnonzero(np.array(hi_inf)[keep]),
        first=first,
        slack=np.array([n_free, n_free + 1]),
        blocks=blocks,
        layout=lay,
        scale=scale,
        formulation=params.formulation,
        kinds=tuple(k for k, kept in zip(kinds, keep, strict=True) if kept),
    )


@functools.lru_cache(maxsize=16)
def build_observer_gain(model: ModelParams, params: MPCParams, Ts: float) -> tuple[AugmentedModel, np.ndarray]:
    """Augmented model and stationary Kalman gain (solved once per model and tuning)."""
    aug = augment_input_disturbances(discretize(model, Ts))
    K = kalman_gain(
        aug,
        meas_std=np.array([params.obs_T_std_degC, params.obs_F_std_N]),
        level_std=np.array([params.obs_heat_level_rpm, params.obs_surface_level_mm]),
        slope_std=np.array([params.obs_heat_slope_rpm, params.obs_surface_slope_mm]),
    )
    return aug, K


class _Preview:
    """A profile sampled on the control grid, evaluated in chunks (no per-step Profile calls)."""

    CHUNK = 400

    def __init__(
        self,
        profile: Profile,
        t0: float,
        Ts: float,
        length: int,
        offset: float = 0.0,
        ceiling: float = np.inf,
    ):
        self.profile = profile
        self.t0 = t0
        self.Ts = Ts
        self.length = length
        self.offset = offset
        self.ceiling = ceiling
        self.base = 0
        self.values = np.empty(0)
        self._fill(0)

    def _fill(self, k: int) -> None:
        self.base = k
        t = self.t0 + self.Ts * np.arange(k, k + self.CHUNK + self.length)
        self.values = np.minimum(self.profile(t), self.ceiling) - self.offset

    def window(self, k: int) -> np.ndarray:
        """Values at grid indices k .. k+length-1."""
        i = k - self.base
        if i < 0 or i + self.length > len(self.values):
            self._fill(k)
            i = 0
        return self.values[i : i + self.length]


class MPCController(Controller):
    """Delay-aware MPC with disturbance observer and reference preview, ``[controller.mpc]``."""

    name = "mpc"

    def __init__(self, recipe: Recipe, params: MPCParams | None = None):
        super().__init__(recipe)
        self.params = params or recipe.controller("mpc")
        self.aug, K = build_observer_gain(recipe.model, self.params, self.Ts)
        self.obs = DisturbanceObserver(self.aug, K)
        self.Ny = int(round(self.params.horizon_s / self.Ts))
        self.fallback_law = DecoupledIntegral(recipe.controller("integral"), self.Ts)
        # Derive the QPs of every loop configuration now (cached per process), so
        # that start() -- when the weld is already running -- only sets OSQP up.
        for loops in ((True, True), (True, False), (False, True)):
            build_qp(recipe.model, self.params, recipe.limits, self.Ts, *loops)
        self.qp: QPData | None = None
        self.solver: osqp.OSQP | None = None
        self.closed = (True, True)
        self.u0 = np.zeros(2)  # (rpm, mm) at start: origin of the command deviations
        self.y0 = np.zeros(2)  # (degC, N) at start: origin of the output deviations
        self._y = np.zeros(2)
        self._u = np.zeros(2)
        self._cmd = np.zeros(2)
        self._p = np.zeros(0)
        self._vec = np.zeros(0)
        self._traj = (np.zeros(0), np.zeros(0))
        self._ff_ahead = np.arange(self.Ny) * self.Ts  # s ahead of now of each feedforward value
        self._k = 0
        self.t0 = 0.0
        self.ceilings = np.zeros(2)  # (degC in the regulated channel, N)

    # ------------------------------------------------------------------ start
    def _start(self, t_s: float, meas: Measurement) -> None:
        plan = self.plan
        prm, L = self.params, self.recipe.limits
        Ts, Ny = self.Ts, self.Ny
        self.u0[:] = self.own_last  # origin of the model's input (commands less feedforward)
        self.y0[:] = (plan.temperature(meas), meas.F_N)
        self.t0 = t_s
        self._k = 0
        self.obs.reset()
        self._predict_pending = False
        self.fallback_law.start(*self.own_last)
        self.closed = (plan.temperature_loop, plan.force_loop)
        self.lo_dev = np.array([L.rpm_min, L.z_min_mm]) - self.u0
        self.hi_dev = np.array([L.rpm_max, L.z_max_mm]) - self.u0
        self.step_max = np.array([L.rpm_rate, L.z_rate]) * Ts
        # The ceiling is a probe temperature; the loop may regulate the shoulder
        # (Plan.feedback), which moves with the probe at its own offset.
        T_ceiling = prm.T_ceiling_degC + self.y0[0] - meas.T_probe_degC
        self.ceilings = np.array([T_ceiling, prm.F_ceiling_N])
        # set-points for the outputs y(k+1 .. k+Ny), never above the ceilings (the
        # optimiser should not aim where the slack must pay); programs for u(k ..)
        self.ref = (
            _Preview(plan.T_ref, t_s + Ts, Ts, Ny, self.y0[0], T_ceiling),
            _Preview(plan.F_ref, t_s + Ts, Ts, Ny, self.y0[1], prm.F_ceiling_N),
        )
        if not any(self.closed):
            self.qp, self.solver = None, None
            self.prog = tuple(
                _Preview(pr, t_s, Ts, 1, u0) for pr, u0 in zip((plan.rpm_program, plan.z_program), self.u0, strict=True)
            )
            return
        qp = build_qp(self.recipe.model, prm, L, Ts, *self.closed)
        self.qp = qp
        lay = qp.layout
        self.prog = tuple(
            _Preview(pr, t_s, Ts, lay.Nu, u0)
            for pr, u0 in zip((plan.rpm_program, plan.z_program), self.u0, strict=True)
        )
        self._traj = (np.zeros(lay.Nu), np.zeros(lay.Nu))
        self._p = np.zeros(lay.size)
        self._p[lay.u_lo] = self.lo_dev
        self._p[lay.u_hi] = self.hi_dev
        self._p[lay.y_hi] = self.ceilings - self.y0
        self._vec = np.zeros(len(qp.c))
        self._n, self._m = qp.n, qp.m
        self._fill_vectors(np.array(self.ff_last), self._fwd_preview(t_s, meas))
        n, m = self._n, self._m
        solver = osqp.OSQP()
        solver.setup(
            qp.P,
            self._vec[:n].copy(),
            qp.A,
            self._vec[n : n + m].copy(),
            self._vec[n + m :].copy(),
            verbose=False,
            eps_abs=prm.eps_abs,
            eps_rel=prm.eps_rel,
            max_iter=prm.max_iter,
            polishing=False,
            warm_starting=True,
            adaptive_rho=True,
            adaptive_rho_interval=25,
            check_termination=5,
            time_limit=prm.time_budget_ms * 1e-3 if self.wall_time_limits else 1e10,  # OSQP default: none
        )
        self.solver = solver

    # ------------------------------------------------------------------ step
    def _program(self, ch: int, u_prev: float) -> np.ndarray:
        """An open loop's commands over the move horizon: its program, bounded and rate limited."""
        target = self.prog[ch].window(self._k)
        lo, hi, d = self.lo_dev[ch], self.hi_dev[ch], self.step_max[ch]
        out = self._traj[ch]
        u = u_prev
        for j in range(len(target)):
            u = min(max(min(max(target[j], lo), hi), u - d), u + d)
            out[j] = u
        return out

    def _fwd_preview(self, t_s: float, meas: Measurement) -> tuple[np.ndarray, np.ndarray] | None:
        """The feedforward (rpm, mm) at the positions of now .. Ny-1 periods ahead (None: no table)."""
        plan = self.plan
        if plan.feedforward is None:
            return None
        pos = plan.position(t_s, meas) + plan.travel_mm_s * self._ff_ahead
        rpm, z = plan.feedforward.along(pos)
        return (rpm if plan.temperature_loop else 0.0 * rpm), (z if plan.force_loop else 0.0 * z)

    def _fill_vectors(self, u_prev: np.ndarray, fwd: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """[q; l; u] = M p + c for the current estimate, last command, preview, programs, feedforward."""
        qp = self.qp
        lay = qp.layout
        p = self._p
        k = self._k
        p[lay.xa] = self.obs.x
        p[lay.u_prev] = u_prev
        if fwd is not None:
            for ch in (0, 1):
                sl = p[lay.fwd(ch)]
                sl[0] = self.ff_last[ch]
                sl[1:] = fwd[ch]
        p[lay.r_T] = self.ref[0].window(k)
        p[lay.r_F] = self.ref[1].window(k)
        for ch in (0, 1):
            if not self.closed[ch]:
                p[lay.program(ch)] = self._program(ch, u_prev[ch])
        vec = self._vec
        vec[:] = qp.M @ p
        vec += qp.c
        n, m = self._n, self._m
        vec[n + qp.l_inf] = -np.inf
        vec[n + m + qp.u_inf] = np.inf

    def _follow(self, rpm: float, z_mm: float) -> None:
        self.fallback_law.track(*self.own_last, self.plan.temperature_loop, self.plan.force_loop)

    def step(self, t_s: float, meas: Measurement) -> StepResult:
        plan = self.plan
        self._k = k = int(round((t_s - self.t0) / self.Ts))
        y = self._y
        y[0] = plan.temperature(meas) - self.y0[0]
        y[1] = meas.F_N - self.y0[1]
        valid = None if (meas.tc_ok and meas.force_ok) else np.array([meas.tc_ok, meas.force_ok])
        u_prev = self._u
        u_prev[0] = self.rpm_last - self.u0[0]
        u_prev[1] = self.z_last - self.u0[1]
        if self._predict_pending:  # the observer takes the last command applied (own, or followed)
            self.obs.predict(u_prev - self.ff_last)  # less the feedforward, as the prediction model
        xa = self.obs.correct(y, valid)
        fwd = self._fwd_preview(t_s, meas)
        ff_now = (0.0, 0.0) if fwd is None else (float(fwd[0][0]), float(fwd[1][0]))
        status = "ok"
        solve_ms = iterations = solver_status = None
        slack = (0.0, 0.0)
        at_rate = [False, False]
        cmd = self._cmd
        if self.solver is None:  # both loops open: follow the programs
            cmd[0] = self.prog[0].window(k)[0]
            cmd[1] = self.prog[1].window(k)[0]
        else:
            qp = self.qp
            t0 = time.perf_counter()
            self._fill_vectors(u_prev, fwd)
            n, m = self._n, self._m
            vec = self._vec
            self.solver.update(q=vec[:n], l=vec[n : n + m], u=vec[n + m :])
            res = self.solver.solve(raise_error=False)
            solve_ms = (time.perf_counter() - t0) * 1e3
            info = res.info
            iterations, solver_status = int(info.iter), str(info.status)
            x = res.x
            in_time = solve_ms <= self.params.time_budget_ms or not self.wall_time_limits
            ok = solver_status == SOLVED and in_time and bool(np.all(np.isfinite(x)))
            if ok:
                for ch in (0, 1):
                    i = qp.first[ch]
                    if i is None:
                        cmd[ch] = self._traj[ch][0]
                        continue
                    d = self.step_max[ch]
                    du = qp.scale[ch] * x[i]
                    at_rate[ch] = abs(du) >= d * (1.0 - 1e-6)
                    cmd[ch] = u_prev[ch] + min(max(du, -d), d)
                slack = (
                    float(x[qp.slack[0]]) * self.params.T_scale_degC,
                    float(x[qp.slack[1]]) * self.params.F_scale_N,
                )
            else:
                status = "fallback"
        if status == "fallback":
            law = self.fallback_law
            e_T = plan.T_ref.value(t_s) - plan.temperature(meas)
            e_F = plan.F_ref.value(t_s) - meas.F_N
            law.integrate(e_T if plan.temperature_loop else None, e_F if plan.force_loop else None)
            rpm, z = law.command(
                None if plan.temperature_loop else self.u0[0] + self.prog[0].window(k)[0],
                None if plan.force_loop else self.u0[1] + self.prog[1].window(k)[0],
            )
        else:  # the QP's command is the whole command: its own part is it less the feedforward
            rpm, z = self.u0[0] + cmd[0] - ff_now[0], self.u0[1] + cmd[1] - ff_now[1]
        rpm, z, flags = self._limit(rpm, z, ff_now)
        self.fallback_law.track(*self.own_last, plan.temperature_loop, plan.force_loop)
        self._predict_pending = True  # predicted at the next step, with what was applied
        if at_rate[0] or at_rate[1]:
            flags = LimitFlags(
                flags.rpm_bound,
                flags.rpm_rate or at_rate[0],
                flags.z_bound,
                flags.z_rate or at_rate[1],
            )
        if status == "ok" and flags.any:
            status = "limited"
        lvl, slp = self.aug.level.start, self.aug.slope.start
        terms = {
            "d_heat_rpm": float(xa[lvl]),
            "d_surface_mm": float(xa[lvl + 1]),
            "s_heat_rpm_s": float(xa[slp]),
            "s_surface_mm_s": float(xa[slp + 1]),
            "slack_T_degC": slack[0],
            "slack_F_N": slack[1],
        }
        return self.with_feedforward(
            StepResult(rpm, z, status, flags, terms, solve_ms, iterations, solver_status), ff_now
        )
