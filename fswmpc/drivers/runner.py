"""The cell behind its drivers, as the live weld loop's cell I/O.

:class:`DriverCell` opens the four drivers of a cell and implements
:class:`fswmpc.cellio.CellIO`, so :func:`fswmpc.runtime.run.run_weld`
(controller, guard, supervisor, exit sequence and log) runs on the real cell
and on the virtual cell with this same code:

* :meth:`measure` assembles the controller's measurement from the
  thermocouple receiver and the dynamometer (revolution averages at the speed
  the robot reports applied);
* :meth:`status` gathers the robot's state and the fate of earlier commands'
  acknowledgements, and the newest spindle drive reading, which a poller
  thread takes at ``spindle_poll_s``: a slow or dead Modbus link never blocks
  a control period, its staleness is what the supervisor sees;
* :meth:`send` sends a command without waiting for its acknowledgement;
* :meth:`retract` and :meth:`spindle` are the exit sequence's requests,
  resent until acknowledged or timed out;
* :meth:`prepare` waits for the plunge, tares the dynamometer, waits for the
  traverse.

Driver errors are not retried silently and not raised past the loop: an
unreadable sensor gives a measurement flagged unusable, a lost robot link a
status that says so, and every error is kept in ``errors`` with its time.
"""

from __future__ import annotations

import math
import threading
import time

from fswmpc.cellio import CellNotReady
from fswmpc.drivers.config import CellConfig
from fswmpc.drivers.dynamometer import Dynamometer
from fswmpc.drivers.interfaces import DeviceTimeout, DriverError, LinkLost, SpindleReading
from fswmpc.drivers.robot import SerialRobotLink
from fswmpc.drivers.spindle import ModbusSpindleDrive
from fswmpc.drivers.thermocouples import ThermocoupleReceiver
from fswmpc.measurement import CellStatus, Measurement
from fswmpc.phases import procedure_step

_MAX_ERRORS = 10_000
#: How long an exit request waits for its acknowledgement before it is sent again [s].
EXIT_ACK_WAIT_S = 0.4


def _channel_why(name: str, state, cfg) -> str:
    """Why a channel's reading is unusable, for the log: stale (how old its newest sample is, by
    the device's frame counter, against the limit), frozen, open, no data."""
    if state.state == "stale":
        limit = f"(limit {cfg.stale_after_s * 1e3:.0f} ms)"
        if not math.isfinite(state.since_s):
            return f"{name} stale: no sample in its window {limit}"
        age = time.monotonic() - state.since_s
        return f"{name} stale: newest sample {age * 1e3:.0f} ms old {limit}"
    if state.state == "frozen":
        return f"{name} frozen (identical samples for {cfg.frozen_after_s:g} s or more)"
    if state.state == "no_data":
        return f"{name}: no sample yet"
    return f"{name} {state.state}"


class DriverCell:
    """The robot link, spindle drive, thermocouple receiver and dynamometer of one cell."""

    def __init__(
        self,
        config: CellConfig,
        feedback: str = "probe",
        *,
        spindle_poll_s: float = 0.2,
        plunge_timeout_s: float = 30.0,
        traverse_timeout_s: float = 60.0,
        tare_s: float = 0.3,
        settle_s: float = 0.1,
    ):
        self.config = config
        self.feedback = feedback
        self.spindle_poll_s = spindle_poll_s
        self.plunge_timeout_s = plunge_timeout_s
        self.traverse_timeout_s = traverse_timeout_s
        self.tare_s = tare_s
        self.settle_s = settle_s  # after TRAVERSE: let the revolution averages leave the plunge behind
        self.errors: list[tuple[float, str]] = []
        self.error_count = 0
        self.robot = SerialRobotLink(config.robot)
        self.spindle_drive = ModbusSpindleDrive(config.spindle)
        self.thermocouples = ThermocoupleReceiver(config.thermocouples)
        self.force = Dynamometer(config.force)
        self._devices = (self.robot, self.spindle_drive, self.thermocouples, self.force)
        self._drive: SpindleReading | None = None
        self._drive_error = ""
        self._ack_ms = math.nan
        self._poll_stop = threading.Event()
        self._poller: threading.Thread | None = None
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ life cycle
    def open(self) -> DriverCell:
        try:
            for dev in self._devices:
                dev.open()
        except BaseException:
            self.close()
            raise
        self._poll_stop.clear()
        self._poller = threading.Thread(target=self._poll_drive, name="spindle-poll", daemon=True)
        self._poller.start()
        return self

    def close(self) -> None:
        self._poll_stop.set()
        if self._poller is not None:
            self._poller.join(timeout=self.config.spindle.timeout_s + 2.0)
            self._poller = None
        for dev in self._devices:
            dev.close()

    def __enter__(self) -> DriverCell:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _error(self, exc: BaseException) -> str:
        text = f"{type(exc).__name__}: {exc}"
        with self._lock:
            self.error_count += 1
            if len(self.errors) < _MAX_ERRORS:
                self.errors.append((time.monotonic(), text))
        return text

    # ------------------------------------------------------------------ spindle drive poller
    def _poll_drive(self) -> None:
        next_t = time.monotonic()
        while not self._poll_stop.is_set():
            try:
                reading = self.spindle_drive.read()
                self._drive, self._drive_error = reading, ""
            except DriverError as exc:
                self._drive_error = self._error(exc)
            except Exception as exc:  # a broken reply must not kill the poller; it is reported
                self._drive_error = self._error(exc)
            next_t += self.spindle_poll_s
            delay = next_t - time.monotonic()
            if delay < 0:  # the poll took longer than its period: no catch-up burst
                next_t = time.monotonic()
                delay = 0.0
            self._poll_stop.wait(delay)

    # ------------------------------------------------------------------ CellIO
    def prepare(self, stop, clock) -> None:
        """The weld procedure's first steps (:data:`fswmpc.phases.WELD_PROCEDURE`): wait for PLUNGE,
        tare the dynamometer there (tool out of contact), wait for TRAVERSE."""
        plunge, traverse = procedure_step("tare").phase, procedure_step("traverse").phase
        for phase, timeout in ((plunge, self.plunge_timeout_s), (traverse, self.traverse_timeout_s)):
            deadline = time.monotonic() + timeout
            while True:
                if stop.requested:
                    raise CellNotReady(f"stopped while waiting for the robot's {phase} phase ({stop.reason})")
                try:
                    state = self.robot.state()
                    if state.phase == phase or (phase == plunge and state.phase == traverse):
                        break
                except DeviceTimeout:
                    pass  # no heartbeat yet
                except LinkLost as exc:
                    if time.monotonic() > deadline:
                        raise CellNotReady(f"robot link down while waiting for {phase}: {exc}") from None
                if time.monotonic() > deadline:
                    raise CellNotReady(f"robot did not reach phase {phase} within {timeout:g} s")
                time.sleep(0.01)
            if phase == plunge and state.phase == plunge:
                try:
                    self.force.tare(self.tare_s)
                    after = self.robot.state().phase
                except DriverError as exc:
                    raise CellNotReady(f"dynamometer tare failed: {self._error(exc)}") from None
                if after != plunge:  # part of the tare was in contact: every force reading would be off
                    raise CellNotReady(
                        f"the robot left PLUNGE ({after}) during the {self.tare_s:g} s dynamometer tare; "
                        "the tare needs the tool out of contact for that long"
                    )
        time.sleep(self.settle_s)

    def measure(self, t_s: float) -> Measurement:
        """Revolution averages now, at the robot's applied speed; ``t_s`` is the loop's time."""
        nan = math.nan
        try:
            state = self.robot.state()
            rpm, z = state.rpm_applied, state.z_applied_mm
        except DriverError as exc:
            self._error(exc)
            return Measurement(t_s, nan, nan, nan, nan, nan, tc_ok=False, force_ok=False)
        tc_why = force_why = ""
        try:
            tc = self.thermocouples.read(rpm)
            probe, shoulder, tc_ok = tc.probe_degC, tc.shoulder_degC, tc.channel(self.feedback).ok
            if not tc_ok:
                tc_why = _channel_why(self.feedback, tc.channel(self.feedback), self.config.thermocouples)
        except DriverError as exc:
            tc_why = f"thermocouples silent: {self._error(exc)}"
            probe, shoulder, tc_ok = nan, nan, False
        try:
            f = self.force.read(rpm)
            F, force_ok = f.F_N, f.ok
            if not force_ok:
                force_why = _channel_why("force", f.axial, self.config.force)
                if f.saturated:
                    force_why = "force saturated" + ("" if f.axial.ok else f"; {force_why}")
        except DriverError as exc:
            force_why = f"force silent: {self._error(exc)}"
            F, force_ok = nan, False
        return Measurement(
            t_s, probe, shoulder, F, rpm, z, tc_ok=tc_ok, force_ok=force_ok, tc_why=tc_why, force_why=force_why
        )

    def status(self) -> CellStatus:
        """Robot state, acknowledgements since the last call, newest drive reading (never blocks)."""
        robot: dict = {}
        try:
            st = self.robot.state()
            robot = {
                "phase": st.phase,
                "host_link_ok": st.host_link_ok,
                "rpm_applied": st.rpm_applied,
                "z_applied_mm": st.z_applied_mm,
                "position_mm": st.position_mm,
            }
        except DriverError as exc:
            robot = {"robot_link_ok": False, "robot_error": self._error(exc), "phase": "UNKNOWN"}
        ok = 0
        problems: list[str] = []
        for o in self.robot.ack_outcomes():
            if o.kind == "ok":
                ok += 1
                self._ack_ms = o.latency_s * 1e3
            elif o.kind == "lost":
                problems.append(f"command {o.seq} not acknowledged within {self.config.robot.ack_timeout_s:g} s")
            elif o.kind == "refused":
                problems.append(f"command {o.seq} refused by the robot: {o.code}")
        drive = self._drive
        d: dict = {"drive_error": self._drive_error}
        if drive is not None:
            d.update(
                drive_age_s=max(time.monotonic() - drive.t_s, 0.0),
                drive_ready=drive.ready,
                drive_tripped=drive.tripped,
                drive_running=drive.running,
                drive_speed_rpm=drive.speed_rpm,
                torque_Nm=drive.torque_Nm,
                trip_code=drive.trip_code,
            )
        return CellStatus(acks_ok=ok, ack_ms=self._ack_ms, ack_problems=tuple(problems), **robot, **d)

    def send(self, t_s: float, rpm: float, z_mm: float) -> None:
        """Send the command; its acknowledgement's fate shows in a later :meth:`status`."""
        try:
            self.robot.send(rpm, z_mm)
        except DriverError as exc:  # a lost link shows in status(); the error is kept
            self._error(exc)

    def _exit_request(self, send, timeout_s: float) -> str:
        """Send an exit request, resending it until acknowledged or ``timeout_s`` has passed."""
        deadline = time.monotonic() + timeout_s
        last = ""
        while True:
            try:
                seq = send()
                # wait longer than a control command's ACK timeout before resending: a slow
                # acknowledgement is still one, and each resend restarts the robot's ramp
                wait = max(EXIT_ACK_WAIT_S, self.config.robot.ack_timeout_s)
                self.robot.wait_ack(seq, min(wait, max(deadline - time.monotonic(), 0.01)))
                return ""
            except DriverError as exc:
                last = self._error(exc)
            except ValueError as exc:  # a value the frame cannot carry: resending changes nothing
                return self._error(exc)
            if time.monotonic() >= deadline:
                return last
            time.sleep(0.02)

    def retract(self, z_mm: float, rate_mm_s: float, timeout_s: float) -> str:
        return self._exit_request(lambda: self.robot.retract(z_mm, rate_mm_s), timeout_s)

    def spindle(self, rpm: float, rate_rpm_s: float, timeout_s: float) -> str:
        return self._exit_request(lambda: self.robot.spindle(rpm, rate_rpm_s), timeout_s)

    def extras(self) -> dict[str, float]:
        return {}
