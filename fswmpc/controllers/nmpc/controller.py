"""The nonlinear MPC controller: observer on the unsoftened force, one SQP step per period, fallback."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from fswmpc.controllers.base import StepResult
from fswmpc.controllers.mpc.predictive import PredictiveController
from fswmpc.controllers.mpc.scenarios import scenario_observer_gains
from fswmpc.controllers.nmpc.problem import NMPCProblem, Softening, SofteningEval, build_problem
from fswmpc.controllers.observer import DisturbanceObserver
from fswmpc.controllers.qp_solver import PatternQP, SolverSettings
from fswmpc.measurement import Measurement
from fswmpc.recipe import Recipe
from fswmpc.recipe.controllers import NMPCParams

#: A step is "held below the ceiling" when the predicted process temperature at the horizon's end is
#: within this of the ceiling (or the soften onset, the lower) while the force stays short of its set-point.
HOLD_NEAR_DEGC = 1.0


def softening_of(recipe: Recipe) -> Softening:
    """The recipe's [material] softening: the description the simulated cell applies."""
    c = recipe.material
    return Softening(c.soften_onset_degC, c.solidus_degC, c.soften_depth)


class NMPCController(PredictiveController):
    """Nonlinear MPC, ``[controller.nmpc]`` (see :mod:`fswmpc.controllers.nmpc`)."""

    name = "nmpc"

    def __init__(self, recipe: Recipe, params: NMPCParams | None = None):
        super().__init__(recipe, params or recipe.controller(self.name))
        self.params: NMPCParams
        self.softening = softening_of(recipe)
        ((aug, K),) = scenario_observer_gains((recipe.model,), self.params, self.Ts)
        # with the temperature loop open the heat estimate only serves the ceiling's prediction: a
        # slower one there (the *_open settings), since a fast heat slope extrapolated over the
        # horizon swings the ceiling, and z* with it, on a plant hotter than the model
        prm_open = dataclasses.replace(
            self.params,
            obs_heat_level_rpm=self.params.obs_heat_level_open_rpm,
            obs_heat_slope_rpm=self.params.obs_heat_slope_open_rpm,
        )
        ((_, K_open),) = scenario_observer_gains((recipe.model,), prm_open, self.Ts)
        self.aug = aug
        self.observers = {True: DisturbanceObserver(aug, K), False: DisturbanceObserver(aug, K_open)}
        self.obs = self.observers[True]
        for loops in ((True, True), (True, False), (False, True)):  # written now, not when the weld runs
            self._build(*loops)
        self.prob: NMPCProblem | None = None
        self.qp: PatternQP | None = None
        self.origin = np.zeros(3)  # probe degC, unsoftened force N, measured force N at start
        self._w = np.zeros(0)
        self._p = np.zeros(0)
        self._predict_pending = False
        self.solver_ms = float("nan")  # the solver's own time in the last step (its C code, all SQP steps)

    def _build(self, temperature_loop: bool, force_loop: bool) -> NMPCProblem:
        return build_problem(
            self.recipe.model, self.params, self.recipe.limits, self.Ts, temperature_loop, force_loop, self.softening
        )

    # ------------------------------------------------------------------ start
    def _start(self, t_s: float, meas: Measurement) -> None:
        plan, prm, Ny = self.plan, self.params, self.Ny
        s0 = float(self.softening.factor(meas.T_probe_degC))
        self.origin[:] = (meas.T_probe_degC, meas.F_N / s0, meas.F_N)
        self.obs = self.observers[plan.temperature_loop]
        self.obs.reset()
        self._predict_pending = False
        T_ceiling = self._start_previews(t_s, meas, F_ramp_per_sample=prm.F_ramp_N_s * self.Ts)
        if not any(self.closed):
            self.prob, self.qp = None, None
            self._start_programs(t_s, 1)
            return
        prob = self._build(*self.closed)
        self.prob = prob
        lay = prob.layout
        self._start_programs(t_s, lay.Nu)
        p = np.zeros(lay.size)
        p[lay.u_lo], p[lay.u_hi] = self.lo_dev, self.hi_dev
        p[lay.y_hi] = np.array([T_ceiling, prm.F_ceiling_N]) - self.y0
        self._p = p
        self._w = np.zeros(prob.n)
        self._GT, self._GF = prob.G[:Ny], prob.G[Ny:]
        end = [Ny - 1, 2 * Ny - 1]  # rows of the horizon's last T and F_lin
        self._G_end, self._M_end, self._c_end = prob.G[end], prob.M[end], prob.c[end]
        self._H_lin = prob.H_lin
        self._soften = SofteningEval(prob)
        mask = np.vstack([prob.A_lin != 0.0, np.zeros((len(prob.F_rows), prob.n), bool)])
        moves = prob.slack[0]
        mask[len(prob.A_lin) :, :moves] = True
        mask[len(prob.A_lin) :, prob.slack[1]] = True
        self._A = np.vstack([prob.A_lin, np.zeros((len(prob.F_rows), prob.n))])
        self._lo = np.full(len(self._A), -np.inf)
        self._hi = np.full(len(self._A), np.inf)
        self.qp = PatternQP(
            prob.n,
            mask,
            SolverSettings(
                prm.solver,
                eps_abs=prm.eps_abs,
                eps_rel=prm.eps_rel,
                max_iter=prm.max_iter,
                time_limit_s=prm.time_budget_ms * 1e-3 if self.wall_time_limits else None,
            ),
        )

    # ------------------------------------------------------------------ the SQP
    def _predict(self, w: np.ndarray, base: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(model temperature, softened force, dF/dT, dF/dF_lin) over the horizon for moves ``w``."""
        Y = self.prob.G @ w + base
        Ny = self.Ny
        F, dT, dF = self._soften(Y[:Ny], Y[Ny:], self.origin)
        return Y[:Ny], F, dT, dF

    def _sqp(self, p: np.ndarray) -> tuple[np.ndarray | None, int, str]:
        """``sqp_iterations`` Gauss-Newton steps from the shifted last solution: (moves or None, solver
        iterations, status)."""
        prob = self.prob
        base = prob.M @ p + prob.c
        q_lin = prob.Rw.T @ (prob.Rp @ p + prob.rc)
        m_lin = len(prob.A_lin)
        self._lo[:m_lin] = prob.L_lo @ p + prob.c_lo
        self._hi[:m_lin] = prob.L_hi @ p + prob.c_hi
        rF = p[prob.layout.r_F]
        yF_hi = p[prob.layout.y_hi][1]
        wF2 = prob.w_F**2
        w = self._w
        iterations, status = 0, "solved"
        self.solver_ms = 0.0
        for _ in range(self.params.sqp_iterations):
            _, F, dT, dF = self._predict(w, base)
            JF = dT[:, None] * self._GT + dF[:, None] * self._GF
            F_at0 = F - JF @ w  # the force, linearised at w, where w = 0
            H = self._H_lin + wF2 * (JF.T @ JF)
            q = q_lin + wF2 * (JF.T @ (F_at0 - rF))
            rows = prob.F_rows
            self._A[m_lin:] = JF[rows]
            self._A[m_lin:, prob.slack[1]] = -prob.F_scale
            self._hi[m_lin:] = yF_hi - F_at0[rows]
            ans = self.qp.solve(H, q, self._A, self._lo, self._hi, w)
            iterations += ans.iterations
            status = ans.status
            self.solver_ms += ans.solver_ms
            if ans.x is None:
                return None, iterations, status
            w = ans.x
        return w, iterations, status

    # ------------------------------------------------------------------ step
    def _measured(self, meas: Measurement) -> tuple[np.ndarray, np.ndarray | None, float]:
        """The filter's measurement (regulated temperature, unsoftened force; deviations), its valid
        channels, and the softening factor it was divided by (at the measured probe temperature, or
        the filter's own where the thermocouple is out)."""
        T_probe = meas.T_probe_degC if meas.tc_ok else self.origin[0] + float(self.aug.C[0] @ self.obs.x_prior)
        s = float(self.softening.factor(T_probe))
        y = np.array([self.plan.temperature(meas) - self.y0[0], meas.F_N / s - self.origin[1]])
        valid = None if (meas.tc_ok and meas.force_ok) else np.array([meas.tc_ok, meas.force_ok])
        return y, valid, s

    def step(self, t_s: float, meas: Measurement) -> StepResult:
        plan, prm = self.plan, self.params
        self._k = k = int(round((t_s - self.t0) / self.Ts))
        u_prev = np.array(self.own_last) - self.u0
        if self._predict_pending:
            self.obs.predict(u_prev)
        y, valid, soft_now = self._measured(meas)
        self.obs.correct(y, valid)
        self._predict_pending = True
        ff = self.ramped(self.feedforward(t_s, meas))
        status, cmd = "ok", u_prev.copy()
        solve_ms = iterations = solver_status = None
        at_rate = [False, False]
        slack = (0.0, 0.0)
        held, F_end = False, float("nan")
        if self.prob is None:  # both loops open: follow the programs
            cmd[:] = (self.prog[0].window(k)[0], self.prog[1].window(k)[0])
        else:
            prob, p = self.prob, self._p
            lay = prob.layout
            p[lay.xa] = self.obs.x
            p[lay.u_prev] = u_prev
            p[lay.r_T] = self.ref[0].window(k)
            p[lay.r_F] = self.ref[1].window(k)
            for ch in (0, 1):
                if not self.closed[ch]:
                    p[lay.program(ch)] = self._program(ch, u_prev[ch])
            t0 = time.perf_counter()
            w, iterations, solver_status = self._sqp(p)
            solve_ms = (time.perf_counter() - t0) * 1e3
            in_time = solve_ms <= prm.time_budget_ms or not self.wall_time_limits
            if w is None or not in_time:
                status = "fallback"
                self._w = np.zeros(prob.n)
            else:
                first = np.array([0.0 if i is None else prob.scale[ch] * w[i] for ch, i in enumerate(prob.first)])
                at_rate = self._first_commands(first, u_prev, cmd)
                slack = (float(w[prob.slack[0]]) * prm.T_scale_degC, float(w[prob.slack[1]]) * prm.F_scale_N)
                held, F_end = self._held(w, p)
                self._w = prob.shift @ w
        if status == "fallback":
            rpm, z = self._paper_law(t_s, meas, self._open_command(1))
        else:
            rpm, z = self.u0 + cmd
        rpm, z, flags = self._limit(rpm, z, ff)
        self.fallback_law.track(*self.own_last, plan.temperature_loop, plan.force_loop)
        flags = self._with_rate_flags(flags, at_rate)
        if status == "ok" and (flags.any or held):
            status = "limited"
        terms = self._estimate_terms(self.obs.x, slack) | {
            "soften_factor": soft_now,
            "held_below_ceiling": float(held),
            "F_held_N": F_end if held else float("nan"),
        }
        if held:
            solver_status = f"{solver_status}: force held below the temperature ceiling"
        return self.with_feedforward(StepResult(rpm, z, status, flags, terms, solve_ms, iterations, solver_status), ff)

    def _held(self, w: np.ndarray, p: np.ndarray) -> tuple[bool, float]:
        """Whether the plan holds the force short of its set-point because of the temperature ceiling:
        at the horizon's end the force is more than ``hold_margin_N`` short while the probe temperature
        is at the ceiling (or the soften onset). Also the predicted force there (absolute, N)."""
        prob, prm = self.prob, self.params
        if not self.closed[1]:
            return False, float("nan")
        # the horizon's last sample only: two rows of the prediction, the softening as numbers
        T0, Flin0, F0 = self.origin
        T_end, Flin_end = self._G_end @ w + self._M_end @ p + self._c_end
        T_probe_end = T0 + T_end
        F_end = float(self.softening.factor(T_probe_end)) * (Flin0 + Flin_end) - F0
        near = min(prm.T_ceiling_degC, self.softening.onset_degC) - HOLD_NEAR_DEGC
        short = p[prob.layout.r_F][-1] - F_end > prm.hold_margin_N
        return bool(short and T_probe_end >= near), float(F_end + self.y0[1])
