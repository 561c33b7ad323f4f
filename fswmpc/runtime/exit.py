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
report) or reported as failed within its expected time plus
``exit_margin_s``, and the next step is taken anyway.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

from fswmpc.measurement import CellStatus
from fswmpc.recipe import Recipe
from fswmpc.runtime.cellio import CellIO, Clock

#: The retract counts as reached within this much of the clearance [mm].
Z_TOL_MM = 0.05
#: The spindle counts as stopped below this speed [rpm].
STOPPED_RPM = 5.0
POLL_S = 0.02
ACK_TIMEOUT_S = 1.0  # per exit command, resent by the cell I/O within it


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
        """Poll the status until ``cond`` holds or ``timeout_s`` after ``start`` (when the request went out)."""
        deadline = start + timeout_s
        while True:
            st = self._status()
            if st is not None and cond(st):
                return True, st, self.clock.now() - start
            if self.clock.now() >= deadline:
                return False, st, self.clock.now() - start
            self.clock.sleep_until(min(self.clock.now() + POLL_S, deadline))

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
        err = self._ask(lambda: self.io.retract(p.z_clear_mm, p.retract_rate_mm_s, ACK_TIMEOUT_S))
        expected = abs(z0 - p.z_clear_mm) / p.retract_rate_mm_s + p.exit_margin_s
        ok, st, took = self._wait(lambda s: s.z_applied_mm <= p.z_clear_mm + Z_TOL_MM, expected, asked)
        where = f"z {st.z_applied_mm:.2f} mm" if st is not None else "robot state unknown"
        if ok:
            detail = f"tool retracted to {p.z_clear_mm:g} mm in {took:.2f} s"
            if err:
                detail += f" (the request was not acknowledged: {err}; the robot retracted on its own)"
        else:
            detail = f"retract not confirmed within {expected:.2f} s ({where})" + (
                f"; request failed: {err}" if err else ""
            )
        self._record("retract", ok, detail, st)
        # then stop the spindle
        asked = self.clock.now()
        err = self._ask(lambda: self.io.spindle(0.0, p.spindle_stop_rate_rpm_s, ACK_TIMEOUT_S))
        expected = rpm0 / p.spindle_stop_rate_rpm_s + p.exit_margin_s

        def stopped(s: CellStatus) -> bool:
            drive_fresh = math.isfinite(s.drive_age_s) and s.drive_age_s <= p.drive_stale_s
            drive_stopped = not drive_fresh or (abs(s.drive_speed_rpm) <= STOPPED_RPM and not s.drive_running)
            return abs(s.rpm_applied) <= STOPPED_RPM and drive_stopped

        ok, st, took = self._wait(stopped, expected, asked)
        if ok:
            drive = "drive reads it stopped" if st.drive_age_s <= p.drive_stale_s else "drive not readable"
            detail = f"spindle stopped in {took:.2f} s ({drive})"
            if err:
                detail += f" (the request was not acknowledged: {err}; the robot stopped it on its own)"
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
