"""The cell behind its drivers, as the live weld loop's cell I/O.

:class:`DriverCell` opens the four drivers of a cell and assembles the
controller's :class:`~fswmpc.measurement.Measurement` from them (revolution
averages of the thermocouple receiver and the dynamometer at the speed the
robot reports applied); :meth:`DriverCell.send` commands the robot and waits
for its acknowledgement. It implements :class:`fswmpc.runtime.loop.CellIO`,
so :func:`fswmpc.runtime.loop.run_weld` (controller, guard, supervisor and
log) runs on the real cell and on the virtual cell with this same code.

Driver errors are not retried and not raised past the loop: an unreadable
sensor gives a measurement flagged unusable (the supervisor holds, then
aborts), a lost robot link makes ``link_ok()`` false (the supervisor aborts),
and every error is kept in ``errors`` with its time.
"""

from __future__ import annotations

import math
import time

from fswmpc.drivers.config import CellConfig
from fswmpc.drivers.dynamometer import Dynamometer
from fswmpc.drivers.interfaces import DeviceTimeout, DriverError, LinkLost
from fswmpc.drivers.robot import SerialRobotLink
from fswmpc.drivers.spindle import ModbusSpindleDrive
from fswmpc.drivers.thermocouples import ThermocoupleReceiver
from fswmpc.measurement import Measurement


class DriverCell:
    """The robot link, spindle drive, thermocouple receiver and dynamometer of one cell."""

    def __init__(self, config: CellConfig, feedback: str = "probe", spindle_every: int = 4):
        self.config = config
        self.feedback = feedback
        self.spindle_every = spindle_every  # poll the drive every n-th measurement (~5 Hz at 20 Hz)
        self.errors: list[tuple[float, str]] = []
        self._link_ok = True
        self._n = 0
        self._extras: dict[str, float] = {"ack_ms": math.nan, "torque_Nm": math.nan}
        self.robot = SerialRobotLink(config.robot)
        self.spindle = ModbusSpindleDrive(config.spindle)
        self.thermocouples = ThermocoupleReceiver(config.thermocouples)
        self.force = Dynamometer(config.force)
        self._devices = (self.robot, self.spindle, self.thermocouples, self.force)

    def open(self) -> DriverCell:
        try:
            for dev in self._devices:
                dev.open()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        for dev in self._devices:
            dev.close()

    def __enter__(self) -> DriverCell:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _error(self, t_s: float, exc: DriverError) -> None:
        self.errors.append((t_s, f"{type(exc).__name__}: {exc}"))

    def measure(self, t_s: float) -> Measurement:
        """Revolution averages now, at the robot's applied speed; ``t_s`` is the loop's time."""
        nan = math.nan
        try:
            state = self.robot.state()
            self._link_ok = True
            rpm, z = state.rpm_applied, state.z_applied_mm
        except DriverError as exc:
            self._error(t_s, exc)
            self._link_ok = not isinstance(exc, LinkLost)
            return Measurement(t_s, nan, nan, nan, nan, nan, tc_ok=False, force_ok=False)
        try:
            tc = self.thermocouples.read(rpm)
            probe, shoulder, tc_ok = tc.probe_degC, tc.shoulder_degC, tc.channel(self.feedback).ok
        except DriverError as exc:
            self._error(t_s, exc)
            probe, shoulder, tc_ok = nan, nan, False
        try:
            f = self.force.read(rpm)
            F, force_ok = f.F_N, f.ok
        except DriverError as exc:
            self._error(t_s, exc)
            F, force_ok = nan, False
        if self._n % self.spindle_every == 0:
            try:
                self._extras["torque_Nm"] = self.spindle.read().torque_Nm
            except DriverError as exc:  # torque is logged, not controlled: note it and go on
                self._error(t_s, exc)
                self._extras["torque_Nm"] = nan
        self._n += 1
        return Measurement(t_s, probe, shoulder, F, rpm, z, tc_ok=tc_ok, force_ok=force_ok)

    def send(self, t_s: float, rpm: float, z_mm: float) -> None:
        """Command the robot and wait for its acknowledgement (a lost ACK is recorded, not resent)."""
        try:
            ack = self.robot.command(rpm, z_mm)
            self._extras["ack_ms"] = ack.latency_s * 1e3
            self._link_ok = True
        except DriverError as exc:
            self._error(t_s, exc)
            self._extras["ack_ms"] = math.nan
            if isinstance(exc, LinkLost):
                self._link_ok = False

    def link_ok(self) -> bool:
        return self._link_ok

    def extras(self) -> dict[str, float]:
        """Logged alongside each period: acknowledgement latency [ms], spindle torque [N m]."""
        return dict(self._extras)

    def wait_for_phase(self, phase: str, timeout_s: float) -> None:
        """Block until the robot reports ``phase`` (e.g. TRAVERSE before closing the loops)."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                if self.robot.state().phase == phase:
                    return
            except DeviceTimeout:
                pass  # no heartbeat yet
            if time.monotonic() > deadline:
                raise DeviceTimeout(f"robot did not reach phase {phase} within {timeout_s} s")
            time.sleep(0.01)
