"""The safety supervisor: a latched state machine that decides every control period.

It never computes a command: it lets the controller's command through, holds
the last one, restricts it (degraded), or aborts. Every rule is a row of
:mod:`fswmpc.runtime.safety`; its reasons start with the row's code.

States (as in machine-control practice: start latched, arm explicitly, latch
faults until a reset)::

    disarmed --arm() ok--> armed --first period--> welding <--> holding / degraded
        ^                                              |
        |                                    abort / stop / end
        |                                              v
        +------ end_exit(fault=False) ---------- exiting ---- end_exit(fault=True) --> faulted
        +------------------------------ reset() ----------------------------------------+

A sensor or link that comes back lifts a hold or a degradation, but never
leaves ``faulted``: only :meth:`Supervisor.reset` does, and only
:meth:`Supervisor.arm` (which re-runs every start-up check) closes the loops.
Times are the loop clock's (monotonic on a cell, virtual in tests).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

from fswmpc.measurement import CellStatus, Measurement
from fswmpc.phases import RobotPhase
from fswmpc.recipe import Recipe
from fswmpc.runtime.redundancy import AnalyticalRedundancy
from fswmpc.runtime.safety import reason

STATES = ("disarmed", "armed", "welding", "holding", "degraded", "exiting", "faulted")
ACTIONS = ("continue", "hold", "degrade", "abort")
#: The degradation of rule P04 is lifted this far below T_degrade_degC (hysteresis).
T_DEGRADE_HYSTERESIS_DEGC = 5.0


class SupervisorStateError(RuntimeError):
    """An operation the supervisor's state does not allow (e.g. arm while faulted)."""


@dataclass(frozen=True)
class Verdict:
    """The supervisor's decision for one period."""

    action: str  # continue | hold | degrade | abort
    reasons: tuple[str, ...] = ()
    rpm_cap: float | None = None  # degraded: the spindle speed may not exceed this [rpm]
    ramp_down: bool = False  # abort: ramp the spindle down before retracting (over-temperature)

    @property
    def text(self) -> str:
        return "; ".join(self.reasons)

    @property
    def codes(self) -> tuple[str, ...]:
        return tuple(r.split(" ", 1)[0] for r in self.reasons)


class Supervisor:
    """Checks each period's measurement and cell status against the recipe's ``[supervisor]``."""

    def __init__(self, recipe: Recipe):
        self.recipe = recipe
        self.params = recipe.supervisor
        self.Ts = recipe.control_period_s
        self.state = "disarmed"
        self.fault = ""  # why it is faulted (latched)
        self.events: list[tuple[float, str, str]] = []  # (t, state, reason) at every state change
        self.redundancy = AnalyticalRedundancy(recipe)  # rules P08-P10, R06
        self._clear_timers()

    # ------------------------------------------------------------------ life cycle
    def _clear_timers(self) -> None:
        self._unusable_since: float | None = None
        self._unusable_times: collections.deque[float] = collections.deque()
        self._ack_bad_since: float | None = None
        self._follow_since: float | None = None
        self._drive_follow_since: float | None = None
        self._last_values: dict[str, float] = {}  # per channel: the last value and since when
        self._same_since: dict[str, float] = {}
        self._accepted: tuple[float, float] | None = None  # last accepted (T, F)
        self._rpm_cap: float | None = None

    def _set(self, t: float, state: str, why: str = "") -> None:
        if state != self.state:
            self.state = state
            self.events.append((t, state, why))

    def arm(self, t: float, meas: Measurement, status: CellStatus) -> Verdict:
        """Run every start-up check; ``armed`` only if all pass (rule S01). Latched while faulted."""
        if self.state == "faulted":
            raise SupervisorStateError(f"supervisor is faulted ({self.fault}); reset() before arming")
        if self.state != "disarmed":
            raise SupervisorStateError(f"arm() needs the disarmed state, not {self.state}")
        p = self.params
        problems = []
        if not status.robot_link_ok:
            problems.append(f"robot link down ({status.robot_error})")
        else:
            if status.phase != RobotPhase.TRAVERSE:
                problems.append(f"robot in phase {status.phase}, not TRAVERSE")
            if not status.host_link_ok:
                problems.append("the robot's watchdog does not see the host heartbeat")
        if not math.isfinite(status.drive_age_s) or status.drive_age_s > p.drive_stale_s:
            problems.append(f"no fresh spindle drive reading ({status.drive_error or 'none yet'})")
        else:
            if status.drive_tripped:
                problems.append(f"spindle drive tripped (trip code {status.trip_code})")
            if not status.drive_ready:
                problems.append("spindle drive not ready")
            if not status.drive_running:
                problems.append("spindle not running")
        if not (meas.tc_ok and meas.force_ok):
            problems.append("sensor unusable (thermocouple or force)")
        values = (meas.T_probe_degC, meas.F_N)
        if not all(math.isfinite(v) for v in values):
            problems.append("non-finite sensor value")
        elif not (p.F_min_N <= meas.F_N <= p.F_max_N):
            problems.append(f"axial force {meas.F_N:.0f} N outside {p.F_min_N:g}..{p.F_max_N:g} N")
        elif meas.T_probe_degC >= p.T_max_degC:
            problems.append(f"probe temperature {meas.T_probe_degC:.1f} degC at or above {p.T_max_degC:g} degC")
        if problems:
            v = Verdict("abort", tuple(reason("S01", f"start-up check: {x}") for x in problems))
            self.events.append((t, "disarmed", v.text))
            return v
        self._clear_timers()
        self._accepted = (meas.T_probe_degC, meas.F_N)
        self.redundancy.start(
            t, status.rpm_applied, status.z_applied_mm, meas.T_probe_degC, meas.T_shoulder_degC, meas.F_N
        )
        self._set(t, "armed", "every start-up check passed")
        return Verdict("continue")

    def begin_exit(self, t: float, why: str) -> None:
        self._set(t, "exiting", why)

    def end_exit(self, t: float, fault: str = "") -> None:
        """After the exit sequence: ``faulted`` (latched) if it was an abort, else ``disarmed``."""
        if fault:
            self.fault = fault
            self._set(t, "faulted", fault)
        else:
            self._set(t, "disarmed", "weld ended")

    def reset(self, t: float = math.nan) -> None:
        """The explicit reset that leaves ``faulted`` (to ``disarmed``: arm() must pass again)."""
        if self.state not in ("faulted", "disarmed"):
            raise SupervisorStateError(f"reset() is for a faulted or disarmed supervisor, not {self.state}")
        self.fault = ""
        self._set(t, "disarmed", "reset")

    @property
    def closing_loops(self) -> bool:
        return self.state in ("armed", "welding", "holding", "degraded")

    # ------------------------------------------------------------------ every period
    def check(
        self,
        t: float,
        meas: Measurement,
        status: CellStatus,
        rpm_sent: float,
        z_sent: float,
        controller_degraded: str = "",
    ) -> Verdict:
        """The decision for this period (see the safety table for every rule)."""
        if not self.closing_loops:
            return Verdict("abort", (reason("S01", f"supervisor is {self.state}, not armed"),))
        v = self._decide(t, meas, status, rpm_sent, z_sent, controller_degraded)
        state = {"continue": "welding", "hold": "holding", "degrade": "degraded", "abort": "exiting"}[v.action]
        self._set(t, state, v.text)
        return v

    def _decide(self, t, meas, st, rpm_sent, z_sent, controller_degraded) -> Verdict:
        """The rules in the table's order of precedence: the command path, the drive, the process
        ceilings, following errors, analytical redundancy, then holds, then degradations."""
        verdict = self._command_path(st) or self._ceilings(meas)
        if verdict is not None:
            return verdict
        # --- following errors (the robot does not do what it was told)
        aborts = self._following(t, st, rpm_sent, z_sent)
        if aborts:
            return Verdict("abort", aborts)
        sensor = self._sensor_problems(t, meas)
        verdict = self._redundancy_check(t, meas, st, rpm_sent, z_sent, sensor) or self._holds(t, meas, st, sensor)
        return verdict or self._degradations(meas, st, rpm_sent, controller_degraded)

    def _command_path(self, st: CellStatus) -> Verdict | None:
        """R01-R03 (the robot link and phase) and D01, D02, D04 (the spindle drive): an abort or None."""
        p = self.params
        if not st.robot_link_ok:
            return Verdict("abort", (reason("R01", f"robot link lost ({st.robot_error})"),))
        if not st.host_link_ok:
            return Verdict("abort", (reason("R02", "the robot does not hear the host (its watchdog tripped)"),))
        if st.phase != RobotPhase.TRAVERSE:
            return Verdict("abort", (reason("R03", f"robot left the traverse (phase {st.phase})"),))
        if not (math.isfinite(st.drive_age_s) and st.drive_age_s <= p.drive_stale_s):
            age = (
                "no reading yet" if not math.isfinite(st.drive_age_s) else f"newest reading {st.drive_age_s:.2f} s old"
            )
            return Verdict("abort", (reason("D02", f"spindle drive unreadable ({age}; {st.drive_error})"),))
        if st.drive_tripped or not st.drive_ready:
            what = f"tripped (trip code {st.trip_code})" if st.drive_tripped else "not ready"
            return Verdict("abort", (reason("D01", f"spindle drive {what}"),))
        if math.isfinite(st.torque_Nm) and st.torque_Nm > p.torque_max_Nm:
            return Verdict(
                "abort", (reason("D04", f"spindle torque {st.torque_Nm:.1f} N m above {p.torque_max_Nm:g} N m"),)
            )
        return None

    def _ceilings(self, meas: Measurement) -> Verdict | None:
        """P01-P03, the process ceilings: abort whatever the sensors' flags say."""
        p = self.params
        if math.isfinite(meas.F_N) and meas.F_N > p.F_max_N:
            sat = ", saturated reading" if not meas.force_ok else ""
            return Verdict("abort", (reason("P01", f"axial force {meas.F_N:.0f} N above {p.F_max_N:g} N{sat}"),))
        if math.isfinite(meas.T_probe_degC) and meas.T_probe_degC > p.T_max_degC:
            text = f"probe temperature {meas.T_probe_degC:.1f} degC above {p.T_max_degC:g} degC"
            return Verdict("abort", (reason("P03", text),), ramp_down=True)
        if meas.force_ok and math.isfinite(meas.F_N) and meas.F_N < p.F_min_N:
            return Verdict(
                "abort", (reason("P02", f"axial force {meas.F_N:.0f} N below {p.F_min_N:g} N: tool lost contact"),)
            )
        return None

    def _redundancy_check(self, t, meas: Measurement, st: CellStatus, rpm_sent, z_sent, sensor) -> Verdict | None:
        """P08-P10, R06: do the sensors and the robot follow the model of what was applied?"""
        acked = st.acks_ok > 0 and not st.ack_problems
        lies = self.redundancy.update(
            t,
            st.rpm_applied,
            st.z_applied_mm,
            meas.T_probe_degC,
            meas.T_shoulder_degC,
            meas.F_N,
            not sensor,
            rpm_sent,
            z_sent,
            acked,
        )
        if not lies:
            return None
        hot = any(code in ("P08", "P09") for code, _ in lies)  # a thermocouple in doubt: ramp down first
        return Verdict("abort", tuple(reason(code, text) for code, text in lies), ramp_down=hot)

    def _holds(self, t, meas: Measurement, st: CellStatus, sensor: list[str]) -> Verdict | None:
        """R04 (acknowledgements), P05-P07 (sensors): a hold, its abort when it lasts, or None."""
        p = self.params
        holds: list[str] = []
        if st.ack_problems:
            more = f" (+{len(st.ack_problems) - 1} more)" if len(st.ack_problems) > 1 else ""
            holds.append(reason("R04", st.ack_problems[0] + more))
            if self._ack_bad_since is None:
                self._ack_bad_since = t
        elif st.acks_ok:
            self._ack_bad_since = None
        if self._ack_bad_since is not None and t - self._ack_bad_since >= p.ack_abort_s - 1e-9:
            return Verdict(
                "abort", (reason("R04", f"no command acknowledged for {t - self._ack_bad_since:.2f} s"), *holds)
            )
        if sensor:
            holds.extend(sensor)
            if self._unusable_since is None:
                self._unusable_since = t
            self._unusable_times.append(t)
            while self._unusable_times and self._unusable_times[0] <= t - p.unusable_window_s:
                self._unusable_times.popleft()
            if t - self._unusable_since >= p.hold_timeout_s - 1e-9:
                return Verdict("abort", (reason("P06", f"sensors unusable for {p.hold_timeout_s:g} s"), *sensor))
            if len(self._unusable_times) > p.unusable_max:
                n = len(self._unusable_times)
                text = f"{n} unusable periods within {p.unusable_window_s:g} s (at most {p.unusable_max})"
                return Verdict("abort", (reason("P07", text), *sensor))
        else:
            self._unusable_since = None
            self._accepted = (meas.T_probe_degC, meas.F_N)
        return Verdict("hold", tuple(holds)) if holds else None

    def _degradations(self, meas: Measurement, st: CellStatus, rpm_sent, controller_degraded: str) -> Verdict:
        """P04 (the speed cap toward the solidus), D02 (a failed drive poll), the controller's own."""
        p = self.params
        degrade: list[str] = []
        T, release = meas.T_probe_degC, p.T_degrade_degC - T_DEGRADE_HYSTERESIS_DEGC
        if T > p.T_degrade_degC and self._rpm_cap is None:
            self._rpm_cap = rpm_sent  # P04: from now on the speed may not rise
        elif self._rpm_cap is not None and T < release:
            self._rpm_cap = None
        cap = self._rpm_cap
        if cap is not None:
            text = f"probe temperature {T:.1f} degC (above {p.T_degrade_degC:g} degC since the cap was set)"
            degrade.append(reason("P04", f"{text}: speed capped at {cap:.0f} rpm until below {release:g} degC"))
        if st.drive_error:
            degrade.append(
                reason(
                    "D02", f"spindle drive poll failed ({st.drive_error}); newest reading {st.drive_age_s:.2f} s old"
                )
            )
        if controller_degraded:
            degrade.append(controller_degraded)
        if degrade:
            return Verdict("degrade", tuple(degrade), rpm_cap=cap)
        return Verdict("continue")

    def _following(self, t: float, st: CellStatus, rpm_sent: float, z_sent: float) -> tuple[str, ...]:
        p = self.params
        errs = []
        if math.isfinite(st.z_applied_mm) and abs(z_sent - st.z_applied_mm) > p.z_follow_mm:
            errs.append(f"|z* sent - applied| = {abs(z_sent - st.z_applied_mm):.2f} mm > {p.z_follow_mm:g} mm")
        if math.isfinite(st.rpm_applied) and abs(rpm_sent - st.rpm_applied) > p.rpm_follow:
            errs.append(f"|w* sent - applied| = {abs(rpm_sent - st.rpm_applied):.0f} rpm > {p.rpm_follow:g} rpm")
        out: list[str] = []
        if errs:
            if self._follow_since is None:
                self._follow_since = t
            if t - self._follow_since >= p.follow_s - 1e-9:
                out.append(reason("R05", "robot following error: " + ", ".join(errs)))
        else:
            self._follow_since = None
        d = abs(st.rpm_applied - st.drive_speed_rpm)
        if math.isfinite(d) and d > p.drive_follow_rpm:
            if self._drive_follow_since is None:
                self._drive_follow_since = t
            if t - self._drive_follow_since >= p.follow_s - 1e-9:
                out.append(
                    reason(
                        "D03",
                        f"robot applies {st.rpm_applied:.0f} rpm, drive turns {st.drive_speed_rpm:.0f} rpm "
                        f"(more than {p.drive_follow_rpm:g} rpm apart)",
                    )
                )
        else:
            self._drive_follow_since = None
        return tuple(out)

    def _sensor_problems(self, t: float, meas: Measurement) -> list[str]:
        p = self.params
        problems = []
        values = (meas.T_probe_degC, meas.T_shoulder_degC, meas.F_N)
        if not all(math.isfinite(v) for v in values):
            problems.append("non-finite sensor value")
        if not meas.tc_ok:
            problems.append("thermocouple unusable (open, frozen or stale)")
        if not meas.force_ok:
            problems.append("force sensor unusable (stale, saturated or frozen)")
        frozen = self._frozen(t, {"probe": values[0], "shoulder": values[1], "force": values[2]})
        if frozen:
            problems.append(f"{' and '.join(frozen)} reading unchanged for {p.frozen_s:g} s (frozen)")
        out = [reason("P06", x) for x in problems]
        if self._accepted is not None and not problems:
            T0, F0 = self._accepted
            if abs(meas.F_N - F0) > p.F_jump_N:
                out.append(reason("P05", f"axial force jumped {meas.F_N - F0:+.0f} N (more than {p.F_jump_N:g} N)"))
            if abs(meas.T_probe_degC - T0) > p.T_jump_degC:
                jump = meas.T_probe_degC - T0
                out.append(
                    reason("P05", f"probe temperature jumped {jump:+.1f} degC (more than {p.T_jump_degC:g} degC)")
                )
        return out

    def _frozen(self, t: float, values: dict[str, float]) -> list[str]:
        """The channels whose average has been bit-identical for ``frozen_s``: real sensors always carry
        noise, so one channel repeating itself is a frozen source even while the others move."""
        out = []
        for name, v in values.items():
            if self._last_values.get(name) != v:
                self._last_values[name] = v
                self._same_since[name] = t
            elif t - self._same_since[name] >= self.params.frozen_s:
                out.append(name)
        return out
