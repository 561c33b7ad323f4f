"""The nonlinear MPC controller: observer on the unsoftened force, one SQP step per period, fallback."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from fswmpc.controllers.base import Controller, StepResult
from fswmpc.controllers.integral import DecoupledIntegral
from fswmpc.controllers.mpc.controller import _Preview
from fswmpc.controllers.mpc.scenarios import scenario_observer_gains
from fswmpc.controllers.nmpc.problem import NMPCProblem, Softening, build_problem
from fswmpc.controllers.observer import DisturbanceObserver
from fswmpc.controllers.qp_solver import PatternQP, SolverSettings
from fswmpc.limits import LimitFlags, bounded, toward
from fswmpc.measurement import Measurement
from fswmpc.recipe import Recipe
from fswmpc.recipe.controllers import NMPCParams

#: A step is "held below the ceiling" when the predicted process temperature at the horizon's end is
#: within this of the ceiling (or the soften onset, the lower) while the force stays short of its set-point.
HOLD_NEAR_DEGC = 1.0


class _RampedPreview(_Preview):
    """A set-point preview whose changes are rate limited both ways in time and averaged (zero phase):
    a step of A becomes a centred ramp of 2 A / ``rate`` per sample, a change slower than the rate
    (fig26's sinusoid) passes unchanged. The force the optimiser tracks then rises no faster than a
    plant off the model (stiffer, slower) follows without overshoot."""

    PAD = 100  # samples of the profile before and after a chunk, so a ramp across its edge is whole

    def __init__(self, *args, rate: float = 0.0, **kw):
        self.rate = rate  # per sample; 0: no ramp
        super().__init__(*args, **kw)

    def _fill(self, k: int) -> None:
        if self.rate <= 0.0:
            super()._fill(k)
            return
        pad, d = self.PAD, self.rate
        t = self.t0 + self.Ts * np.arange(k - pad, k + self.CHUNK + self.length + pad)
        raw = np.minimum(self.profile(t), self.ceiling) - self.offset
        fwd, bwd = raw.copy(), raw.copy()
        for i in range(1, len(raw)):
            fwd[i] = min(max(raw[i], fwd[i - 1] - d), fwd[i - 1] + d)
        for i in range(len(raw) - 2, -1, -1):
            bwd[i] = min(max(raw[i], bwd[i + 1] - d), bwd[i + 1] + d)
        self.base = k
        self.values = 0.5 * (fwd + bwd)[pad:-pad]


def softening_of(recipe: Recipe) -> Softening:
    """The recipe's [material] softening: the description the simulated cell applies."""
    c = recipe.material
    return Softening(c.soften_onset_degC, c.solidus_degC, c.soften_depth)


class NMPCController(Controller):
    """Nonlinear MPC, ``[controller.nmpc]`` (see :mod:`fswmpc.controllers.nmpc`)."""

    name = "nmpc"

    def __init__(self, recipe: Recipe, params: NMPCParams | None = None):
        super().__init__(recipe)
        self.params: NMPCParams = params or recipe.controller(self.name)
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
        self.Ny = int(round(self.params.horizon_s / self.Ts))
        self.fallback_law = DecoupledIntegral(recipe.controller("integral"), self.Ts)
        for loops in ((True, True), (True, False), (False, True)):  # written now, not when the weld runs
            self._build(*loops)
        self.prob: NMPCProblem | None = None
        self.qp: PatternQP | None = None
        self.closed = (True, True)
        self.u0 = np.zeros(2)  # (rpm, mm): origin of the model's inputs (the commands' own part)
        self.y0 = np.zeros(2)  # (degC in the regulated channel, N measured) at start
        self.origin = np.zeros(3)  # probe degC, unsoftened force N, measured force N at start
        self._w = np.zeros(0)
        self._p = np.zeros(0)
        self._k = 0
        self.t0 = 0.0
        self._predict_pending = False
        self.solver_ms = float("nan")  # the solver's own time in the last step (its C code, all SQP steps)

    def _build(self, temperature_loop: bool, force_loop: bool) -> NMPCProblem:
        return build_problem(
            self.recipe.model, self.params, self.recipe.limits, self.Ts, temperature_loop, force_loop, self.softening
        )

    # ------------------------------------------------------------------ start
    def _start(self, t_s: float, meas: Measurement) -> None:
        plan, prm, L = self.plan, self.params, self.recipe.limits
        Ts, Ny = self.Ts, self.Ny
        self.u0[:] = self.own_last
        self.y0[:] = (plan.temperature(meas), meas.F_N)
        s0 = float(self.softening.factor(meas.T_probe_degC))
        self.origin[:] = (meas.T_probe_degC, meas.F_N / s0, meas.F_N)
        self.t0, self._k = t_s, 0
        self.obs = self.observers[plan.temperature_loop]
        self.obs.reset()
        self._predict_pending = False
        self.fallback_law.start(*self.own_last)
        self.closed = (plan.temperature_loop, plan.force_loop)
        self.lo_dev = np.array([L.rpm_min, L.z_min_mm]) - self.u0
        self.hi_dev = np.array([L.rpm_max, L.z_max_mm]) - self.u0
        self.step_max = np.array([L.rpm_rate, L.z_rate]) * Ts
        T_ceiling = prm.T_ceiling_degC + self.y0[0] - meas.T_probe_degC  # in the regulated channel
        self.ref = (
            _Preview(plan.T_ref, t_s + Ts, Ts, Ny, self.y0[0], T_ceiling),
            _RampedPreview(plan.F_ref, t_s + Ts, Ts, Ny, self.y0[1], prm.F_ceiling_N, rate=prm.F_ramp_N_s * Ts),
        )
        if not any(self.closed):
            self.prob, self.qp = None, None
            self.prog = tuple(
                _Preview(pr, t_s, Ts, 1, u) for pr, u in zip((plan.rpm_program, plan.z_program), self.u0, strict=True)
            )
            return
        prob = self._build(*self.closed)
        self.prob = prob
        lay = prob.layout
        self.prog = tuple(
            _Preview(pr, t_s, Ts, lay.Nu, u) for pr, u in zip((plan.rpm_program, plan.z_program), self.u0, strict=True)
        )
        self._traj = (np.zeros(lay.Nu), np.zeros(lay.Nu))
        p = np.zeros(lay.size)
        p[lay.u_lo], p[lay.u_hi] = self.lo_dev, self.hi_dev
        p[lay.y_hi] = np.array([T_ceiling, prm.F_ceiling_N]) - self.y0
        self._p = p
        self._w = np.zeros(prob.n)
        self._GT, self._GF = prob.G[:Ny], prob.G[Ny:]
        end = [Ny - 1, 2 * Ny - 1]  # rows of the horizon's last T and F_lin
        self._G_end, self._M_end, self._c_end = prob.G[end], prob.M[end], prob.c[end]
        self._H_lin = prob.H_lin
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
    def _program(self, ch: int, u_prev: float) -> np.ndarray:
        """An open loop's commands over the move horizon: its program, bounded and rate limited."""
        target = self.prog[ch].window(self._k)
        lo, hi, d = self.lo_dev[ch], self.hi_dev[ch], self.step_max[ch]
        out = self._traj[ch]
        u = u_prev
        for j in range(len(target)):
            u = toward(u, bounded(target[j], lo, hi), d)
            out[j] = u
        return out

    def _predict(self, w: np.ndarray, base: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(model temperature, softened force, dF/dT, dF/dF_lin) over the horizon for moves ``w``."""
        Y = self.prob.G @ w + base
        Ny = self.Ny
        F, dT, dF = self.prob.soften(Y[:Ny], Y[Ny:], self.origin)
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
    def _follow(self, rpm: float, z_mm: float) -> None:
        self.fallback_law.track(*self.own_last, self.plan.temperature_loop, self.plan.force_loop)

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
                for ch in (0, 1):
                    i = prob.first[ch]
                    if i is None:
                        cmd[ch] = self._traj[ch][0]
                        continue
                    d = self.step_max[ch]
                    du = prob.scale[ch] * w[i]
                    at_rate[ch] = abs(du) >= d * (1.0 - 1e-6)
                    cmd[ch] = u_prev[ch] + min(max(du, -d), d)
                slack = (float(w[prob.slack[0]]) * prm.T_scale_degC, float(w[prob.slack[1]]) * prm.F_scale_N)
                held, F_end = self._held(w, p)
                self._w = prob.shift @ w
        if status == "fallback":
            law = self.fallback_law
            e_T = plan.T_ref.value(t_s) - plan.temperature(meas)
            e_F = plan.F_ref.value(t_s) - meas.F_N
            law.integrate(e_T if plan.temperature_loop else None, e_F if plan.force_loop else None)
            rpm, z = law.command(
                None if plan.temperature_loop else self.u0[0] + self.prog[0].window(k)[0],
                None if plan.force_loop else self.u0[1] + self.prog[1].window(k)[0],
            )
        else:
            rpm, z = self.u0 + cmd
        rpm, z, flags = self._limit(rpm, z, ff)
        self.fallback_law.track(*self.own_last, plan.temperature_loop, plan.force_loop)
        if at_rate[0] or at_rate[1]:
            flags = LimitFlags(flags.rpm_bound, flags.rpm_rate or at_rate[0], flags.z_bound, flags.z_rate or at_rate[1])
        if status == "ok" and (flags.any or held):
            status = "limited"
        lvl, slp = self.aug.level.start, self.aug.slope.start
        xa = self.obs.x
        terms = {
            "d_heat_rpm": float(xa[lvl]),
            "d_surface_mm": float(xa[lvl + 1]),
            "s_heat_rpm_s": float(xa[slp]),
            "s_surface_mm_s": float(xa[slp + 1]),
            "slack_T_degC": slack[0],
            "slack_F_N": slack[1],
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
