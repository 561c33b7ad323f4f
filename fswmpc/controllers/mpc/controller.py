"""The MPC controller: observer(s), preview, the QP solver set up once per weld, warm-started steps, fallback."""

from __future__ import annotations

import time

import numpy as np

from fswmpc.controllers.base import StepResult
from fswmpc.controllers.mpc.handover import Handover, SofteningWatch
from fswmpc.controllers.mpc.predictive import PredictiveController
from fswmpc.controllers.mpc.qp import QPData, build_qp
from fswmpc.controllers.mpc.scenarios import ScenarioSet, scenario_observer_gains, scenario_set
from fswmpc.controllers.observer import AugmentedModel, DisturbanceObserver
from fswmpc.controllers.qp_solver import QPSolver, SolverSettings, qp_solver
from fswmpc.measurement import Measurement
from fswmpc.recipe import ModelParams, MPCParams, Recipe


def build_observer_gain(model: ModelParams, params: MPCParams, Ts: float) -> tuple[AugmentedModel, np.ndarray]:
    """Augmented model and stationary Kalman gain (solved once per model and tuning)."""
    return scenario_observer_gains((model,), params, Ts)[0]


#: adaptive weights: the QP takes the current weights once one has moved by more than this since
#: it last did (each time, the solver refactors its KKT matrix)
WEIGHT_STEP = 0.05


class MPCController(PredictiveController):
    """Delay-aware MPC with disturbance observer and reference preview, ``[controller.mpc]``.

    With ``robust = "multistage"`` it is the multi-stage MPC over the recipe's
    ``[uncertainty]`` (one observer and one prediction per scenario, see the package docstring).
    """

    name = "mpc"

    def __init__(self, recipe: Recipe, params: MPCParams | None = None):
        super().__init__(recipe, params or recipe.controller(self.name))
        self.scenarios: ScenarioSet = scenario_set(recipe, self.params)
        gains = scenario_observer_gains(self.scenarios.plants, self.params, self.Ts)
        self.observers = [DisturbanceObserver(aug, K) for aug, K in gains]
        self.aug = gains[0][0]
        self.obs = self.observers[0]  # the first scenario's (the nominal's when it is one): reported
        # the softening the linear model cannot represent: detected, handed over to the paper's law
        self.watch = SofteningWatch(recipe, self.Ts)
        self.handover: Handover | None = None
        self._hold_until = -np.inf  # s: z* is held at the hand-over's back-off until then (inf: backing off)
        # Derive the QPs of every loop configuration now (cached per process), so
        # that start() -- when the weld is already running -- only sets the solver up.
        for loops in ((True, True), (True, False), (False, True)):
            self._build(*loops)
        self.qp: QPData | None = None
        self.solver: QPSolver | None = None
        self.solver_ms = float("nan")  # the solver's own time in the last step (its C code)
        self.x_last: np.ndarray | None = None  # the last usable QP solution
        self._y = np.zeros(2)
        self._u = np.zeros(2)
        self._cmd = np.zeros(2)
        self._p = np.zeros(0)
        self._vec = np.zeros(0)
        self._ff_ahead = np.arange(self.Ny) * self.Ts  # s ahead of now of each feedforward value
        self.ceilings = np.zeros(2)  # (degC in the regulated channel, N)
        self._band_margins = (self.params.robust_band_T_degC, self.params.robust_band_F_N)
        # adaptive scenario weights (multi-stage): the fixed weights are the prior
        self.prior = np.array(self.scenarios.weights)
        self.adaptive = len(self.scenarios) > 1 and self.params.robust_weights == "adaptive"
        self.weights = self.prior.copy()
        self._evidence = np.zeros(len(self.scenarios))  # faded log-likelihood of each scenario's filter
        self._P_weights = self.prior.copy()  # the weights the solver's P was last given
        prm = self.params
        self._inv_var = prm.robust_adapt_temper / np.array([prm.obs_T_std_degC, prm.obs_F_std_N]) ** 2
        self._P_pending = False
        self._fade = float(np.exp(-self.Ts / prm.robust_adapt_memory_s))

    def _build(self, temperature_loop: bool, force_loop: bool) -> QPData:
        sc = self.scenarios if len(self.scenarios) > 1 else None
        return build_qp(self.recipe.model, self.params, self.recipe.limits, self.Ts, temperature_loop, force_loop, sc)

    # ------------------------------------------------------------------ start
    def _start(self, t_s: float, meas: Measurement) -> None:
        prm = self.params
        for obs in self.observers:
            obs.reset()
        self._predict_pending = False
        self._evidence[:] = 0.0
        self.weights[:] = self.prior
        self._P_weights[:] = self.prior
        self._P_pending = False
        self.watch.reset()
        self.handover, self._hold_until = None, -np.inf
        T_ceiling = self._start_previews(t_s, meas)
        self.ceilings = np.array([T_ceiling, prm.F_ceiling_N])
        if not any(self.closed):
            self.qp, self.solver = None, None
            self._start_programs(t_s, 1)
            return
        qp = self._build(*self.closed)
        self.qp = qp
        lay = qp.layout
        self._start_programs(t_s, lay.Nu)
        self._p = np.zeros(lay.size)
        self._p[lay.u_lo] = self.lo_dev
        self._p[lay.u_hi] = self.hi_dev
        self._p[lay.y_hi] = self.ceilings - self.y0
        self._vec = np.zeros(len(qp.c))
        self._n, self._m = qp.n, qp.m
        self._fill_vectors(np.array(self.ff_last), self._fwd_preview(t_s, meas))
        n, m = self._n, self._m
        settings = SolverSettings(
            prm.solver,
            eps_abs=prm.eps_abs,
            eps_rel=prm.eps_rel,
            max_iter=prm.max_iter,
            time_limit_s=prm.time_budget_ms * 1e-3 if self.wall_time_limits else None,
            rho_interval=25,
        )
        vec = self._vec
        self.solver = qp_solver(qp.P, vec[:n], qp.A, vec[n : n + m], vec[n + m :], settings)

    # ------------------------------------------------------------------ step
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
        for i, obs in enumerate(self.observers):
            p[lay.xa_of(i)] = obs.x
        p[lay.u_prev] = u_prev
        if fwd is not None:
            for ch in (0, 1):
                sl = p[lay.fwd(ch)]
                sl[0] = self.ff_last[ch]
                sl[1:] = fwd[ch]
        p[lay.r_T] = self.ref[0].window(k)
        p[lay.r_F] = self.ref[1].window(k)
        if lay.bands:
            self._fill_bands(p, lay)
        for ch in (0, 1):
            if not self.closed[ch]:
                p[lay.program(ch)] = self._program(ch, u_prev[ch])
        vec = self._vec
        vec[:] = qp.M @ p
        vec += qp.c
        if self.adaptive:
            # P and q take the same weights: they move to the current ones in steps of WEIGHT_STEP
            # (each move refactors the KKT matrix)
            if np.abs(self.weights - self._P_weights).max() > WEIGHT_STEP:
                self._P_weights[:] = self.weights
                self._P_pending = True
            vec[: self._n] += qp.weight_parts.q_offset(p, self._P_weights - self.prior)
        n, m = self._n, self._m
        vec[n + qp.l_inf] = -np.inf
        vec[n + m + qp.u_inf] = np.inf

    def _solve(self) -> tuple[np.ndarray | None, tuple[float, float], int, str]:
        """The QP for the vectors just filled: (first moves (rpm, mm) or None if unusable,
        the largest ceiling slacks (degC, N), iterations, solver status)."""
        qp = self.qp
        n, m = self._n, self._m
        vec = self._vec
        if self._P_pending:
            wp = qp.weight_parts
            self.solver.update(P_data=wp.P0 + self._P_weights @ wp.P_s)
            self._P_pending = False
        self.solver.update(q=vec[:n], l=vec[n : n + m], u=vec[n + m :])
        ans = self.solver.solve()
        self.solver_ms = ans.solver_ms
        x = self.x_last = ans.x
        if x is None:
            return None, (0.0, 0.0), ans.iterations, ans.status
        first = np.array([0.0 if i is None else qp.scale[ch] * x[i] for ch, i in enumerate(qp.first)])
        slack = (  # the largest over the scenarios
            float(x[qp.slack[0]].max(initial=0.0)) * self.params.T_scale_degC,
            float(x[qp.slack[1]].max(initial=0.0)) * self.params.F_scale_N,
        )
        return first, slack, ans.iterations, ans.status

    def _fill_bands(self, p: np.ndarray, lay) -> None:
        """Multi-stage: each output's band over the horizon, between the output measured now and the
        set-points reached within the reference smoothing window ahead (a ramp that starts before a
        step stays inside), widened by the band margins; its upper edge is capped at the ceiling."""
        h = int(round(self.params.ref_smoothing_s / (2 * self.Ts)))
        for o, (r, margin) in enumerate(zip((p[lay.r_T], p[lay.r_F]), self._band_margins, strict=True)):
            lo, hi = p[lay.band(o, 0)], p[lay.band(o, 1)]
            np.minimum(r, self._y[o], out=lo)
            np.maximum(r, self._y[o], out=hi)
            for i in range(1, min(h, len(r) - 1) + 1):
                np.minimum(lo[:-i], r[i:], out=lo[:-i])
                np.maximum(hi[:-i], r[i:], out=hi[:-i])
            lo -= margin
            hi += margin
            np.minimum(hi, p[lay.y_hi][o], out=hi)  # the ceiling caps the band (one row for both)

    def _adapt_weights(self) -> None:
        """Weigh each scenario by how well its filter has been predicting the measurements.

        The evidence is each filter's Gaussian log-likelihood of its innovations (invalid channels
        give none), faded with ``robust_adapt_memory_s`` so that it follows a plant that changes
        and no old burst locks it; the posterior (prior x likelihood) is mixed with the fixed
        weights at ``robust_adapt_prior``, so no scenario ever drops out of the expected cost.
        """
        ev = self._evidence
        ev *= self._fade
        for i, obs in enumerate(self.observers):
            ev[i] -= 0.5 * float(self._inv_var @ obs.innovation**2)
        post = self.prior * np.exp(ev - ev.max())
        post /= post.sum()
        a = self.params.robust_adapt_prior
        self.weights[:] = (1.0 - a) * post + a * self.prior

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
        for obs in self.observers:
            if self._predict_pending:  # the observer takes the last command applied (own, or followed)
                obs.predict(u_prev - self.ff_last)  # less the feedforward, as the prediction model
            obs.correct(y, valid)
        if self.adaptive and self._predict_pending:
            self._adapt_weights()
        xa = self.obs.x
        fwd = self._fwd_preview(t_s, meas)
        ff_now = (0.0, 0.0) if fwd is None else (float(fwd[0][0]), float(fwd[1][0]))
        status = "ok"
        solve_ms = iterations = solver_status = None
        slack = (0.0, 0.0)
        at_rate = [False, False]
        cmd = self._cmd
        if self.handover is None and plan.force_loop:
            self.handover = self.watch.update(
                t_s, self.z_last, self.own_last[1], meas.F_N, meas.T_probe_degC, meas.tc_ok and meas.force_ok
            )
            if self.handover is not None:
                self._hold_until = np.inf
        if self.handover is not None:  # the rest of the weld is the paper's law's
            status = "fallback"
            solver_status = f"handed over to the paper's law at {self.handover.t_s:.2f} s: {self.handover.reason}"
        elif self.solver is None:  # both loops open: follow the programs
            cmd[0] = self.prog[0].window(k)[0]
            cmd[1] = self.prog[1].window(k)[0]
        else:
            t0 = time.perf_counter()
            self._fill_vectors(u_prev, fwd)
            first, slack, iterations, solver_status = self._solve()
            solve_ms = (time.perf_counter() - t0) * 1e3
            in_time = solve_ms <= self.params.time_budget_ms or not self.wall_time_limits
            if first is not None and in_time:
                at_rate = self._first_commands(first, u_prev, cmd)
            else:
                status = "fallback"
        if status == "fallback":
            z_open = self._open_command(1)
            if t_s < self._hold_until:  # z* back to before the softening, held there, then the law
                if self._hold_until == np.inf and self.own_last[1] <= self.handover.z_backoff_mm + 1e-9:
                    self._hold_until = t_s + self.watch.rule.hold_s
                if t_s < self._hold_until:
                    z_open = self.handover.z_backoff_mm
                    solver_status += f"; z* backs off to {z_open:.2f} mm and waits there"
            rpm, z = self._paper_law(t_s, meas, z_open)
        else:  # the QP's command is the whole command: its own part is it less the feedforward
            rpm, z = self.u0[0] + cmd[0] - ff_now[0], self.u0[1] + cmd[1] - ff_now[1]
        rpm, z, flags = self._limit(rpm, z, ff_now)
        self.fallback_law.track(*self.own_last, plan.temperature_loop, plan.force_loop)
        self._predict_pending = True  # predicted at the next step, with what was applied
        flags = self._with_rate_flags(flags, at_rate)
        if status == "ok" and flags.any:
            status = "limited"
        terms = self._estimate_terms(xa, slack) | {"handed_over": float(self.handover is not None)}
        if self.adaptive:  # which plant the scenario tree believes it welds on (scenarios.labels[i])
            top = int(np.argmax(self.weights))
            terms |= {"scenario_top": float(top), "weight_top": float(self.weights[top])}
        return self.with_feedforward(
            StepResult(rpm, z, status, flags, terms, solve_ms, iterations, solver_status), ff_now
        )


class RobustMPCController(MPCController):
    """The multi-stage MPC, ``[controller.mpc_robust]`` (``robust = "multistage"`` by default).

    A controller of its own, so that ``compare``, ``robustness`` and ``select`` run it
    beside the nominal MPC from one recipe, each with its own section.
    """

    name = "mpc_robust"
