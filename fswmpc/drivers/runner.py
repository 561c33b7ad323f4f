"""A small closed-loop runner: any controller against the cell drivers.

:class:`DriverCell` opens the four drivers of a cell and assembles the
controller's :class:`~fswmpc.measurement.Measurement` from them (revolution
averages of the thermocouple receiver and the dynamometer at the speed the
robot reports applied); :func:`run_controller` drives a controller through
:class:`fswmpc.loop.ControlLoop` -- the same loop and guard as the simulator
-- at the recipe's control rate, sending each command to the robot and
waiting for its acknowledgement. It is a runner, not a supervisor: the first
driver error ends the run and is raised.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from fswmpc.controllers import Controller, make_controller
from fswmpc.drivers.config import CellConfig
from fswmpc.drivers.dynamometer import Dynamometer
from fswmpc.drivers.interfaces import DeviceTimeout
from fswmpc.drivers.robot import SerialRobotLink
from fswmpc.drivers.spindle import ModbusSpindleDrive
from fswmpc.drivers.thermocouples import ThermocoupleReceiver
from fswmpc.loop import ControlLoop, plan_for
from fswmpc.measurement import Measurement
from fswmpc.recipe import Recipe
from fswmpc.scenarios import Scenario


class DriverCell:
    """The robot link, spindle drive, thermocouple receiver and dynamometer of one cell."""

    def __init__(self, config: CellConfig, feedback: str = "probe"):
        self.config = config
        self.feedback = feedback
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

    def measure(self, t_s: float) -> Measurement:
        """Revolution averages now, at the robot's applied speed; ``t_s`` is the loop's time."""
        state = self.robot.state()
        rpm = state.rpm_applied
        tc = self.thermocouples.read(rpm)
        f = self.force.read(rpm)
        return Measurement(
            t_s=t_s,
            T_probe_degC=tc.probe_degC,
            T_shoulder_degC=tc.shoulder_degC,
            F_N=f.F_N,
            rpm_applied=rpm,
            z_applied_mm=state.z_applied_mm,
            tc_ok=tc.channel(self.feedback).ok,
            force_ok=f.ok,
        )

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


@dataclass
class LiveRun:
    """Control-rate trace of a run against the drivers (absolute units)."""

    trace: dict[str, np.ndarray]
    statuses: list[str] = field(default_factory=list)
    late_ticks: int = 0  # control periods that started late by more than half a period


LIVE_FIELDS = (
    "t_s", "T_degC", "F_N", "rpm_cmd", "z_cmd_mm", "rpm_applied", "z_applied_mm",
    "ack_latency_s", "tc_ok", "force_ok", "torque_Nm",
)  # fmt: skip


def run_controller(
    recipe: Recipe,
    scenario: Scenario,
    cell: DriverCell,
    controller: str | Controller = "integral",
    duration_s: float | None = None,
) -> LiveRun:
    """Run ``controller`` on the open ``cell`` from the start of the traverse for ``duration_s``."""
    ctrl = make_controller(controller, recipe) if isinstance(controller, str) else controller
    loop = ControlLoop(ctrl, recipe)
    plan = plan_for(scenario, recipe, cell.feedback)
    Ts = recipe.control_period_s
    n = int(round((scenario.duration_s if duration_s is None else duration_s) / Ts))
    poll_every = max(1, int(round(recipe.cell.control_rate_hz / cell.config.spindle.poll_rate_hz)))
    cell.wait_for_phase("TRAVERSE", timeout_s=30.0)
    tr = {name: np.full(n, np.nan) for name in LIVE_FIELDS}
    run = LiveRun(tr)
    torque = np.nan
    t0 = time.monotonic()
    for k in range(n):
        t_tick = t0 + k * Ts
        lag = time.monotonic() - t_tick
        if lag < 0:
            time.sleep(-lag)
        elif lag > 0.5 * Ts:
            run.late_ticks += 1
        t = k * Ts
        meas = cell.measure(t)
        if k == 0:
            loop.start(t, meas, plan)
        tick = loop.tick(t, meas)
        ack = cell.robot.command(tick.rpm_cmd, tick.z_cmd_mm)
        if k % poll_every == 0:
            torque = cell.spindle.read().torque_Nm
        row = (
            t, plan.temperature(meas), meas.F_N, tick.rpm_cmd, tick.z_cmd_mm, meas.rpm_applied,
            meas.z_applied_mm, ack.latency_s, float(meas.tc_ok), float(meas.force_ok), torque,
        )  # fmt: skip
        for name, value in zip(LIVE_FIELDS, row, strict=True):
            tr[name][k] = value
        run.statuses.append(tick.result.status)
    return run
