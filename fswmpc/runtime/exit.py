"""The one exit sequence: every way out of the traverse ends in the same safe stop.

Completion, abort, operator stop, a signal, a driver error, any exception in
the loop or the controller, and the loop watchdog all end here, once:

1. **stop the loops** -- no further command is sent (the send path takes the
   same lock and checks :attr:`ExitSequence.started`);
2. **hold the spindle speed** -- or, after an over-temperature abort, ramp it
   down to ``rpm_min`` at the recipe's ``rpm_rate``;
3. **retract** to ``z_clear_mm`` at ``retract_rate_mm_s`` while the spindle
   keeps turning (a tool stopped in the plate is welded in), confirmed when
   the robot reports the clearance reached;
4. **stop the spindle** at ``spindle_stop_rate_rpm_s``, confirmed when the
   robot applies 0 rpm and the drive reads it stopped.

Each step is confirmed (acknowledgement, then the robot's or the drive's own
report) or reported as failed at its deadline, and the next step is taken
anyway. A deadline is the step's expected time from the recipe plus
``exit_margin_s``: the retract's travel from the applied z* (at most from
``[limits] z_max_mm``) at ``retract_rate_mm_s``, the spindle's stop from the
applied speed (at most ``rpm_max``) at ``spindle_stop_rate_rpm_s``, each
expected time capped at the recipe's own bound (30 s,
:data:`fswmpc.recipe.supervisor.MAX_RETRACT_S`). A step that is not confirmed by
its deadline failed, whatever the robot does later; a request the robot refused
or never acknowledged counts as done only if the robot's own report shows it
done within the deadline. Nothing here waits on a signal or on anything
unbounded, so the whole sequence ends within :func:`exit_bound_s` of its start.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

from fswmpc.cellio import CellIO, Clock
from fswmpc.measurement import CellStatus
from fswmpc.recipe import Recipe
from fswmpc.recipe.supervisor import MAX_EXIT_MARGIN_S, MAX_RETRACT_S, MAX_SPINDLE_STOP_S

#: The retract counts as reached within this much of the clearance [mm].
Z_TOL_MM = 0.05
#: The spindle counts as stopped below this speed [rpm].
STOPPED_RPM = 5.0
POLL_S = 0.02
ACK_TIMEOUT_S = 1.0  # per exit command, resent by the cell I/O within it (never past the step's deadline)
#: How much a request may overrun the timeout it was given (the driver's last wait for an
#: acknowledgement ends up to 10 ms after it, then one status read) [s].
REQUEST_SLACK_S = 0.1


def _margin(recipe: Recipe) -> float:
    return min(recipe.supervisor.exit_margin_s, MAX_EXIT_MARGIN_S)


def _capped_time(distance: float, rate: float, cap_s: float) -> float:
    return min(distance / rate, cap_s) if rate > 0 else cap_s


def retract_deadline_s(recipe: Recipe, z_mm: float = math.nan) -> float:
    """Deadline of the retract from ``z_mm`` (unknown: from ``[limits] z_max_mm``), after its request."""
    p, L = recipe.supervisor, recipe.limits
    farthest = max(L.z_max_mm - p.z_clear_mm, 0.0)
    travel = min(max(z_mm - p.z_clear_mm, 0.0), farthest) if math.isfinite(z_mm) else farthest
    return _capped_time(travel, p.retract_rate_mm_s, MAX_RETRACT_S) + _margin(recipe)


def spindle_stop_deadline_s(recipe: Recipe, rpm: float = math.nan) -> float:
    """Deadline of the spindle stop from ``rpm`` (unknown: from ``[limits] rpm_max``), after its request."""
    p, L = recipe.supervisor, recipe.limits
    speed = min(abs(rpm), L.rpm_max) if math.isfinite(rpm) else L.rpm_max
    return _capped_time(speed, p.spindle_stop_rate_rpm_s, MAX_SPINDLE_STOP_S) + _margin(recipe)


def exit_bound_s(recipe: Recipe) -> float:
    """The longest the exit sequence takes with ``recipe``, from its start to its last step [s].

    ``ACK_TIMEOUT_S`` (the ramp-down request after an over-temperature abort) + the retract's
    deadline from ``z_max_mm`` + the spindle stop's deadline from ``rpm_max`` + ``REQUEST_SLACK_S``
    per request. For the paper's recipe 1 + (18 / 5 + 2) + (2900 / 1000 + 2) + 0.3 = 11.8 s; for
    any recipe ``fswmpc recipe check`` accepts at most 1 + (30 + 10) + (30 + 10) + 0.3 = 81.3 s.
    """
    return ACK_TIMEOUT_S + retract_deadline_s(recipe) + spindle_stop_deadline_s(recipe) + 3 * REQUEST_SLACK_S


@dataclass(frozen=True)
class ExitStep:
    """One step of the exit sequence, as logged."""

    name: str  # stop_loops | hold_speed | ramp_down | retract | stop_spindle
    ok: bool
    detail: str
    t_s: float  # when it ended (loop clock, since the weld's start)
    rpm_applied: float = math.nan
    z_applied_mm: float = math.nan


class ExitSequence:
    """Runs the safe stop at most once, from whichever thread gets there first."""

    def __init__(
        self,
        recipe: Recipe,
        io: CellIO,
        clock: Clock,
        t0: float,
        on_step: Callable[[ExitStep], None] | None = None,
    ):
        self.recipe = recipe
        self.io = io
        self.clock = clock
        self.t0 = t0
        self.on_step = on_step
        self.lock = threading.RLock()  # the loop sends under it: nothing is sent once started
        self.started = False
        self.why = ""
        self.steps: list[ExitStep] = []
        self._done = threading.Event()

    @property
    def ok(self) -> bool:
        return bool(self.steps) and all(s.ok for s in self.steps)

    def _now(self) -> float:
        return self.clock.now() - self.t0

    def _status(self) -> CellStatus | None:
        try:
            return self.io.status()
        except Exception:  # a broken status read must not stop the safe stop
            return None

    def _record(self, name: str, ok: bool, detail: str, st: CellStatus | None = None) -> None:
        st = st if st is not None else self._status()
        step = ExitStep(
            name,
            ok,
            detail,
            self._now(),
            st.rpm_applied if st else math.nan,
            st.z_applied_mm if st else math.nan,
        )
        self.steps.append(step)
        if self.on_step is not None:
            try:
                self.on_step(step)
            except Exception:  # logging is best effort here; the stop goes on
                pass

    def _wait(
        self, cond: Callable[[CellStatus], bool], timeout_s: float, start: float
    ) -> tuple[bool, CellStatus | None, float]:
        """Poll the status until ``cond`` holds, up to ``timeout_s`` after ``start`` (when the request
        went out): a condition first seen after the deadline is a missed deadline."""
        deadline = start + timeout_s
        while True:
            st = self._status()
            now = self.clock.now()
            if st is not None and cond(st) and now <= deadline:
                return True, st, now - start
            if now >= deadline:
                return False, st, now - start
            self.clock.sleep_until(min(now + POLL_S, deadline))

    def _ask(self, what: Callable[[], str]) -> str:
        try:
            return what()
        except Exception as exc:
            return f"{type(exc).__name__}: {exc}"

    def run(self, why: str, ramp_down: bool = False) -> list[ExitStep]:
        """The safe stop (see module docstring); a second call waits for the first and returns its steps."""
        with self.lock:
            first = not self.started
            self.started = True
        if not first:
            self._done.wait()
            return self.steps
        self.why = why
        try:
            self._sequence(why, ramp_down)
        finally:
            self._done.set()
        return self.steps

    def _sequence(self, why: str, ramp_down: bool) -> None:
        p = self.recipe.supervisor
        L = self.recipe.limits
        st = self._status()
        self._record("stop_loops", True, f"loops opened: {why}", st)
        rpm0 = st.rpm_applied if st is not None and math.isfinite(st.rpm_applied) else L.rpm_max
        z0 = st.z_applied_mm if st is not None and math.isfinite(st.z_applied_mm) else L.z_max_mm
        if ramp_down:
            err = self._ask(lambda: self.io.spindle(L.rpm_min, L.rpm_rate, ACK_TIMEOUT_S))
            target = f"ramping down to {L.rpm_min:g} rpm at {L.rpm_rate:g} rpm/s"
            self._record("ramp_down", not err, target if not err else f"{target} not acknowledged: {err}")
            rpm0 = max(min(rpm0, L.rpm_max), L.rpm_min)
        else:
            self._record("hold_speed", True, f"spindle speed held at {rpm0:.0f} rpm")
        # retract, spindle turning
        asked = self.clock.now()
        expected = retract_deadline_s(self.recipe, z0)
        ack_s = min(ACK_TIMEOUT_S, expected)
        err = self._ask(lambda: self.io.retract(p.z_clear_mm, p.retract_rate_mm_s, ack_s))
        ok, st, took = self._wait(lambda s: s.z_applied_mm <= p.z_clear_mm + Z_TOL_MM, expected, asked)
        where = f"z {st.z_applied_mm:.2f} mm" if st is not None else "robot state unknown"
        if ok:
            detail = f"tool retracted to {p.z_clear_mm:g} mm in {took:.2f} s"
            if err:
                detail += f" (the request was not acknowledged: {err}; the robot's own report shows it done in time)"
        else:
            detail = f"retract not confirmed within {expected:.2f} s ({where})" + (
                f"; request failed: {err}" if err else ""
            )
        self._record("retract", ok, detail, st)
        # then stop the spindle
        asked = self.clock.now()
        expected = spindle_stop_deadline_s(self.recipe, rpm0)
        ack_s = min(ACK_TIMEOUT_S, expected)
        err = self._ask(lambda: self.io.spindle(0.0, p.spindle_stop_rate_rpm_s, ack_s))

        def stopped(s: CellStatus) -> bool:
            drive_fresh = math.isfinite(s.drive_age_s) and s.drive_age_s <= p.drive_stale_s
            drive_stopped = not drive_fresh or (abs(s.drive_speed_rpm) <= STOPPED_RPM and not s.drive_running)
            return abs(s.rpm_applied) <= STOPPED_RPM and drive_stopped

        ok, st, took = self._wait(stopped, expected, asked)
        if ok:
            drive = "drive reads it stopped" if st.drive_age_s <= p.drive_stale_s else "drive not readable"
            detail = f"spindle stopped in {took:.2f} s ({drive})"
            if err:
                detail += f" (the request was not acknowledged: {err}; the robot's own report shows it done in time)"
        else:
            where = (
                f"robot applies {st.rpm_applied:.0f} rpm, drive {st.drive_speed_rpm:.0f} rpm"
                if st is not None
                else "robot state unknown"
            )
            detail = f"spindle stop not confirmed within {expected:.2f} s ({where})" + (
                f"; request failed: {err}" if err else ""
            )
        self._record("stop_spindle", ok, detail, st)
