"""The controllers of a batch: the paper's law, integral_ff and Smith over all draws at once, any
other controller (the MPCs, the NMPC) one instance per draw through its public interface.

All draws of a batch share the controllers' ``[model]``, the set-points, the programs and the
position along the seam, so whatever a law computes from those alone is the same in every
draw: the feedforward, its ramp, the integral_ff preview and reference model. That part is
taken from one instance of the real controller, stepped on a nominal measurement (it never
sees a draw's); only what depends on a draw's measurement is vectorised here: the
integrators (:class:`fswmpc.controllers.integral.DecoupledIntegral`, which takes arrays as
they are), the Smith predictor's model runs (:class:`fswmpc.models.discrete.ModelRun` with
one state column per draw), the limits (:meth:`fswmpc.limits.CommandLimiter.clamp_batch`).
The closed loop's guard then re-applies the limiter to every draw's command, as
:class:`fswmpc.runtime.control.ControlLoop` does for one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from fswmpc.batch.cell import BatchMeasurement
from fswmpc.controllers import Plan, make_controller
from fswmpc.controllers.integral import DecoupledIntegral
from fswmpc.limits import CommandLimiter
from fswmpc.measurement import Measurement
from fswmpc.models.discrete import ModelRun, discretize
from fswmpc.recipe import Recipe
from fswmpc.runtime.control import ControllerFailed, ControlLoop

#: Controllers with a vectorised law here; every other one runs one instance per draw.
VECTORISED = ("integral", "integral_ff", "smith")


@dataclass
class BatchTick:
    """One control period of every draw: what each controller said and what was sent, shape (N,)."""

    rpm_cmd: np.ndarray  # sent (after the guard) [rpm]
    z_cmd_mm: np.ndarray
    rpm_ctrl: np.ndarray  # the controller's own command [rpm]
    z_ctrl_mm: np.ndarray
    guard_acted: np.ndarray  # bool
    fallback: np.ndarray  # bool: the controller's safe fallback, or the paper's law took over
    rpm_ff: np.ndarray
    z_ff_mm: np.ndarray
    step_ms: np.ndarray  # the controller's time per draw [ms] (a vectorised law's share of the batch's)
    solve_ms: np.ndarray
    degraded: list[str] = field(default_factory=list)  # per draw: why the paper's law took over ("")


def _as_measurement(m: BatchMeasurement, i: int) -> Measurement:
    return Measurement(
        t_s=m.t_s,
        T_probe_degC=float(m.T_probe_degC[i]),
        T_shoulder_degC=float(m.T_shoulder_degC[i]),
        F_N=float(m.F_N[i]),
        rpm_applied=float(m.rpm_applied[i]),
        z_applied_mm=float(m.z_applied_mm[i]),
        position_mm=m.position_mm,
    )


class VectorisedLaw:
    """The paper's decoupled integral law on every draw; subclasses change only the errors."""

    name = "integral"

    def __init__(self, recipe: Recipe, plan: Plan, n: int):
        self.recipe, self.plan, self.N = recipe, plan, n
        self.Ts = recipe.control_period_s
        self.ref = make_controller(self.name, recipe)  # the draw-independent part (module docstring)
        self.ref.wall_time_limits = False
        self.law = DecoupledIntegral(self.ref.gains, self.Ts)
        self.limiter = CommandLimiter(recipe.limits, self.Ts)
        self.terms: dict[str, float] = {}

    def _nominal(self, meas: BatchMeasurement) -> Measurement:
        """A measurement on the set-points: what the draw-independent part is stepped on."""
        t, op = meas.t_s, self.recipe.operating_point
        T, F = self.plan.T_ref.value(t), self.plan.F_ref.value(t)
        return Measurement(t, T, T, F, op.rpm, op.z_mm, position_mm=meas.position_mm)

    def _bounded(self, rpm: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        L = self.recipe.limits
        return np.clip(rpm, L.rpm_min, L.rpm_max), np.clip(z, L.z_min_mm, L.z_max_mm)

    def start(self, meas: BatchMeasurement) -> None:
        """Bumpless start of every draw from its applied commands (as :meth:`Controller.start`)."""
        self.ref.start(meas.t_s, self._nominal(meas), self.plan)
        self.ff_last = self.ref.ff_last
        self.rpm_last, self.z_last = self._bounded(meas.rpm_applied, meas.z_applied_mm)
        self.rpm_sent, self.z_sent = self.rpm_last.copy(), self.z_last.copy()
        self.law.start(*self.own_last)
        self._start(meas)

    def _start(self, meas: BatchMeasurement) -> None:
        return None

    @property
    def own_last(self) -> tuple[np.ndarray, np.ndarray]:
        """Every draw's own part of its last command (less the feedforward)."""
        return self.rpm_last - self.ff_last[0], self.z_last - self.ff_last[1]

    def errors(self, meas: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        """Set-point minus measurement (degC, N) of every draw."""
        t = meas.t_s
        return self.plan.T_ref.value(t) - self._temperature(meas), self.plan.F_ref.value(t) - meas.F_N

    def _temperature(self, meas: BatchMeasurement) -> np.ndarray:
        return meas.T_probe_degC if self.plan.feedback == "probe" else meas.T_shoulder_degC

    def step(self, meas: BatchMeasurement) -> BatchTick:
        w0 = time.perf_counter()
        t, plan, law = meas.t_s, self.plan, self.law
        self.terms = self.ref.step(t, self._nominal(meas)).terms
        ff = (self.terms["rpm_ff"], self.terms["z_ff_mm"])  # already ramped by the real controller
        e_T, e_F = self.errors(meas)
        law.integrate(e_T if plan.temperature_loop else None, e_F if plan.force_loop else None)
        rpm, z = law.command(
            None if plan.temperature_loop else plan.rpm_program.value(t),
            None if plan.force_loop else plan.z_program.value(t),
        )
        rpm, z = np.broadcast_to(rpm, (self.N,)), np.broadcast_to(z, (self.N,))
        rpm, z = self.limiter.clamp_batch(rpm + ff[0], z + ff[1], self.rpm_last, self.z_last)
        self.rpm_last, self.z_last, self.ff_last = rpm, z, ff
        law.track(*self.own_last, plan.temperature_loop, plan.force_loop)
        rpm_s, z_s = self.limiter.clamp_batch(rpm, z, self.rpm_sent, self.z_sent)  # the loop's guard
        acted = (rpm_s != rpm) | (z_s != z)
        self.rpm_sent, self.z_sent = rpm_s, z_s
        ms = np.full(self.N, (time.perf_counter() - w0) * 1e3 / self.N)
        no = np.zeros(self.N, bool)
        ffs = (np.full(self.N, ff[0]), np.full(self.N, ff[1]))
        return BatchTick(rpm_s, z_s, rpm, z, acted, no, *ffs, ms, np.full(self.N, math.nan), [""] * self.N)


class VectorisedFeedforward(VectorisedLaw):
    """integral_ff: the paper's law on the error against the reference model (the preview's)."""

    name = "integral_ff"

    def errors(self, meas: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        y_T, y_F = self.terms["T_reference_degC"], self.terms["F_reference_N"]
        return y_T - self._temperature(meas), y_F - meas.F_N


class VectorisedSmith(VectorisedLaw):
    """Smith: the recipe's model with and without its delays, one state column per draw."""

    name = "smith"

    def _start(self, meas: BatchMeasurement) -> None:
        from fswmpc.controllers.smith import delay_free_model

        m = self.recipe.model
        self.delayed = ModelRun(discretize(m, self.Ts))
        self.fast = ModelRun(delay_free_model(m, self.Ts))
        for run in (self.delayed, self.fast):
            run.x = np.zeros((run.A.shape[0], self.N))
        self.u0 = np.stack(self.own_last)  # (2, N)
        self.y0 = np.stack([self._temperature(meas), meas.F_N])
        self._pending = False

    def errors(self, meas: BatchMeasurement) -> tuple[np.ndarray, np.ndarray]:
        if self._pending:  # the models take the last command applied, less the feedforward
            u = np.stack(self.own_last) - self.u0
            self.delayed.advance(u)
            self.fast.advance(u)
        self._pending = True
        y_d, y_f = self.delayed.output(), self.fast.output()
        T_model_err = self._temperature(meas) - self.y0[0] - y_d[0]
        F_model_err = meas.F_N - self.y0[1] - y_d[1]
        t = meas.t_s
        e_T = self.plan.T_ref.value(t) - self.y0[0] - (T_model_err + y_f[0])
        e_F = self.plan.F_ref.value(t) - self.y0[1] - (F_model_err + y_f[1])
        return e_T, e_F


class PerDrawLaw:
    """Any controller, one instance per draw, each in its own :class:`ControlLoop` (guard and
    take-over by the paper's law included); the MPCs solve their QPs per draw this way."""

    def __init__(self, name: str, recipes: Sequence[Recipe], plan: Plan):
        self.name, self.plan = name, plan
        self.loops = []
        for r in recipes:
            ctrl = make_controller(name, r)
            ctrl.wall_time_limits = False  # as the simulator runs it: the same result on any machine
            self.loops.append(ControlLoop(ctrl, r))
        self.N = len(self.loops)
        self.failed = [""] * self.N  # why a draw's run stopped (the paper's law failed as well)
        self._last_t: float | None = None

    def start(self, meas: BatchMeasurement) -> None:
        for i, loop in enumerate(self.loops):
            loop.start(meas.t_s, _as_measurement(meas, i), self.plan)

    def step(self, meas: BatchMeasurement) -> BatchTick:
        N, nan = self.N, math.nan
        out = {k: np.full(N, nan) for k in ("rpm", "z", "rpm_c", "z_c", "rff", "zff", "ms", "solve")}
        acted, fallback, degraded = np.zeros(N, bool), np.zeros(N, bool), [""] * N
        dt = None if self._last_t is None else meas.t_s - self._last_t
        for i, loop in enumerate(self.loops):
            if self.failed[i]:
                out["rpm"][i], out["z"][i] = loop.rpm_sent, loop.z_sent
                continue
            try:
                tick = loop.tick(meas.t_s, _as_measurement(meas, i), dt_s=dt)
            except ControllerFailed as exc:
                self.failed[i] = str(exc)
                out["rpm"][i], out["z"][i] = loop.rpm_sent, loop.z_sent
                continue
            res = tick.result
            out["rpm"][i], out["z"][i], out["rpm_c"][i], out["z_c"][i] = (
                tick.rpm_cmd,
                tick.z_cmd_mm,
                res.rpm_cmd,
                res.z_cmd_mm,
            )
            out["rff"][i], out["zff"][i] = res.terms.get("rpm_ff", nan), res.terms.get("z_ff_mm", nan)
            out["ms"][i] = tick.step_ms
            out["solve"][i] = nan if res.solve_ms is None else res.solve_ms
            acted[i], degraded[i] = tick.guard_acted, tick.degraded
            fallback[i] = res.status == "fallback" or bool(tick.degraded)
        self._last_t = meas.t_s
        o = out
        return BatchTick(
            o["rpm"], o["z"], o["rpm_c"], o["z_c"], acted, fallback, o["rff"], o["zff"], o["ms"], o["solve"], degraded
        )


def make_batch_law(name: str, recipes: Sequence[Recipe], plan: Plan, vectorised: bool = True):
    """The batch's controller: vectorised where this module has the law (and ``vectorised``),
    else one instance per draw."""
    laws = {c.name: c for c in (VectorisedLaw, VectorisedFeedforward, VectorisedSmith)}
    if vectorised and name in laws:
        return laws[name](recipes[0], plan, len(recipes))
    return PerDrawLaw(name, recipes, plan)
