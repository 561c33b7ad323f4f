"""The control loop: measurement in, controller, guard, command out.

:class:`ControlLoop` is the one place where a controller is driven; the live
weld's run (:func:`fswmpc.runtime.run.run_weld`) uses it on a cell and on the
simulated cell alike (the simulator, :mod:`fswmpc.loop`, sits above both). The
guard applies the recipe's limiter once more to whatever the controller
returned, so no command outside the bounds or rates can leave the loop even
if a controller is wrong; each time the guard had to act is recorded.
:func:`plan_for` turns a scenario into what the controllers are told of it.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

from fswmpc.controllers import Controller, Plan, StepResult
from fswmpc.controllers.integral import IntegralController
from fswmpc.limits import CommandLimiter
from fswmpc.measurement import Measurement
from fswmpc.recipe import Recipe
from fswmpc.scenarios import Scenario

__all__ = ["ControlLoop", "ControllerFailed", "Shadow", "Tick", "plan_for"]


@dataclass(frozen=True)
class Tick:
    """One control period: what the controller said and what was sent."""

    rpm_cmd: float
    z_cmd_mm: float
    result: StepResult
    guard_acted: bool
    step_ms: float
    degraded: str = ""  # why the paper's controller took over (this period or earlier); "" if not


class ControllerFailed(RuntimeError):
    """The paper's integral controller, the last resort, failed too."""


class ControlLoop:
    """Drives one controller; the same code runs against the simulator and the cell.

    If the controller raises or returns a non-finite command (or, with a
    ``step_budget_s``, overruns it ``overrun_max`` times in a row), the paper's
    integral controller takes over in the same period, started bumplessly from
    the last command sent (safety rules C01, C02); if that fails as well,
    :class:`ControllerFailed` is raised and the caller stops the weld.
    """

    def __init__(
        self,
        controller: Controller,
        recipe: Recipe,
        *,
        step_budget_s: float | None = None,
        overrun_max: int = 3,
    ):
        self.controller = controller
        self.recipe = recipe
        self.guard = CommandLimiter(recipe.limits, recipe.control_period_s)
        self.rpm_sent = recipe.operating_point.rpm
        self.z_sent = recipe.operating_point.z_mm
        self.step_budget_s = step_budget_s
        self.overrun_max = overrun_max
        self.degraded = ""
        self._overruns = 0
        self._plan: Plan | None = None

    def start(self, t_s: float, meas: Measurement, plan: Plan) -> None:
        self.rpm_sent, self.z_sent = self.guard.clamp_position(meas.rpm_applied, meas.z_applied_mm)
        self._plan = plan
        self.controller.start(t_s, meas, plan)

    def resume(self, t_s: float, meas: Measurement) -> None:
        """Restart the controller after a hold, bumplessly from the last command sent."""
        bumpless = dataclasses.replace(meas, rpm_applied=self.rpm_sent, z_applied_mm=self.z_sent)
        self.controller.start(t_s, bumpless, self._plan)

    def _step(self, t_s: float, meas: Measurement) -> tuple[StepResult | None, str, float]:
        t0 = time.perf_counter()
        try:
            result = self.controller.step(t_s, meas)
        except Exception as exc:  # any failure of the law; the loop itself goes on
            return None, f"raised {type(exc).__name__}: {exc}", (time.perf_counter() - t0) * 1e3
        step_ms = (time.perf_counter() - t0) * 1e3
        if not (math.isfinite(result.rpm_cmd) and math.isfinite(result.z_cmd_mm)):
            return None, f"returned a non-finite command ({result.rpm_cmd}, {result.z_cmd_mm})", step_ms
        return result, "", step_ms

    def hand_over(self, controller: Controller, t_s: float, meas: Measurement) -> str:
        """Make ``controller`` the active one, started bumplessly from the last command sent.

        The one mechanism for an operator's hand-over (e.g. integral -> MPC) and for the
        take-over by the paper's controller when the active one fails (C01, C02).
        """
        old = self.controller.name
        bumpless = dataclasses.replace(meas, rpm_applied=self.rpm_sent, z_applied_mm=self.z_sent)
        controller.start(t_s, bumpless, self._plan)
        self.controller = controller
        self._overruns = 0
        return f"hand-over {old} -> {controller.name} (bumpless from {self.rpm_sent:.0f} rpm, {self.z_sent:.3f} mm)"

    def _take_over(self, t_s: float, meas: Measurement, why: str) -> None:
        if isinstance(self.controller, IntegralController):
            raise ControllerFailed(f"the paper's integral controller {why}")
        name = self.controller.name
        self.hand_over(IntegralController(self.recipe), t_s, meas)
        code = "C02" if "overran" in why else "C01"
        self.degraded = f"{code} controller {name!r} {why}: the paper's integral controller took over"

    def tick(self, t_s: float, meas: Measurement, dt_s: float | None = None, rpm_cap: float | None = None) -> Tick:
        """One period: step (with take-over), cap, guard. ``dt_s``: wall time since the last command."""
        result, failure, step_ms = self._step(t_s, meas)
        if not failure and self.step_budget_s is not None:
            self._overruns = self._overruns + 1 if step_ms > self.step_budget_s * 1e3 else 0
            if self._overruns >= self.overrun_max:
                failure = f"overran {self.step_budget_s * 1e3:g} ms {self.overrun_max} times in a row"
        if failure:
            self._take_over(t_s, meas, failure)
            result, failure2, step_ms = self._step(t_s, meas)
            if failure2:
                raise ControllerFailed(f"the paper's integral controller {failure2}")
        rpm, z = result.rpm_cmd, result.z_cmd_mm
        if rpm_cap is not None:
            rpm = min(rpm, rpm_cap)
        rpm_s, z_s, _ = self.guard.clamp(rpm, z, self.rpm_sent, self.z_sent, dt_s)
        acted = rpm_s != result.rpm_cmd or z_s != result.z_cmd_mm
        self.rpm_sent, self.z_sent = rpm_s, z_s
        return Tick(rpm_s, z_s, result, acted, step_ms, self.degraded)


class Shadow:
    """A controller that sees every measurement the active one sees and computes commands that are
    never sent (shadow mode): a lab's way to watch a new controller on its cell before trusting it.

    Its failures never touch the weld: an exception, a non-finite command or ``overrun_max``
    overruns of ``step_budget_s`` in a row switch it off for the rest of the weld, with the reason.
    """

    def __init__(self, controller: Controller, step_budget_s: float | None = None, overrun_max: int = 3):
        self.controller = controller
        self.step_budget_s = step_budget_s
        self.overrun_max = overrun_max
        self.off = ""  # why it was switched off
        self._overruns = 0
        self._started = False

    @property
    def name(self) -> str:
        return self.controller.name

    def _fail(self, why: str) -> tuple[float, float, str]:
        self.off = f"shadow {self.name} switched off: {why}"
        return math.nan, math.nan, "off"

    def start(self, t_s: float, meas: Measurement, plan: Plan) -> None:
        try:
            self.controller.start(t_s, meas, plan)
        except Exception as exc:
            self._fail(f"start raised {type(exc).__name__}: {exc}")

    def step(self, t_s: float, meas: Measurement, sent: tuple[float, float]) -> tuple[float, float, str]:
        """(rpm, z, status) the shadow would send now; NaN and ``off`` once switched off.

        ``sent`` is what the active controller sent this period: the shadow follows it
        (:meth:`Controller.follow`), so it never drifts on commands that were not applied.
        """
        if self.off:
            return math.nan, math.nan, "off"
        t0 = time.perf_counter()
        try:
            r = self.controller.step(t_s, meas)
        except Exception as exc:
            return self._fail(f"raised {type(exc).__name__}: {exc}")
        if not (math.isfinite(r.rpm_cmd) and math.isfinite(r.z_cmd_mm)):
            return self._fail("returned a non-finite command")
        if self.step_budget_s is not None:
            slow = time.perf_counter() - t0 > self.step_budget_s
            self._overruns = self._overruns + 1 if slow else 0
            if self._overruns >= self.overrun_max:
                return self._fail(f"overran {self.step_budget_s * 1e3:g} ms {self.overrun_max} times in a row")
        try:
            self.controller.follow(*sent)
        except Exception as exc:
            return self._fail(f"follow raised {type(exc).__name__}: {exc}")
        return r.rpm_cmd, r.z_cmd_mm, r.status

    def period(self, t_s: float, meas: Measurement, plan: Plan, sent: tuple[float, float], event: str) -> dict:
        """The shadow's columns of a logged period (started on the first one, so a replay of the log
        matches), and the period's event with the reason it was switched off, when it was now."""
        if not self._started:
            self.start(t_s, meas, plan)
            self._started = True
        was_on = not self.off
        out: dict = {}
        out["rpm_shadow"], out["z_shadow_mm"], out["shadow_status"] = self.step(t_s, meas, sent)
        if was_on and self.off:
            out["event"] = f"{event}; {self.off}" if event else self.off
        return out


def plan_for(scenario: Scenario, recipe: Recipe, feedback: str = "probe") -> Plan:
    """What the controllers are told of ``scenario``: its set-point schedules and open-loop programs,
    which loops are closed, the feedback thermocouple, the recipe's feedforward and the travel speed
    (the same for a simulation and a live weld, so a controller cannot tell them apart)."""
    return Plan(
        T_ref=scenario.T_ref,
        F_ref=scenario.F_ref,
        rpm_program=scenario.rpm_open_loop(recipe),
        z_program=scenario.z_open_loop(recipe),
        temperature_loop=scenario.temperature_loop,
        force_loop=scenario.force_loop,
        feedback=feedback,
        feedforward=recipe.feedforward,
        travel_mm_s=scenario.travel_mm_min / 60.0,
    )
