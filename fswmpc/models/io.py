"""The simulated cell behind the cell I/O contract (:mod:`fswmpc.cellio`): :class:`SimulatedIO`,
beside the simulated cell it drives (:mod:`fswmpc.models.simulated_cell`)."""

from __future__ import annotations

from fswmpc.cellio import Clock, StopRequest
from fswmpc.limits import Ramp
from fswmpc.measurement import CellStatus, Measurement
from fswmpc.models.simulated_cell import SimulatedCell
from fswmpc.phases import RobotPhase

__all__ = ["SimulatedIO"]


class SimulatedIO:
    """The simulated cell behind :class:`CellIO`, with the robot program's exit motions.

    Times are the loop clock's (the simulator's own time: the clock starts at 0
    on the traverse). The robot of this cell acknowledges everything at once,
    hears the host, stays in TRAVERSE, and its drive reads what it applies.
    """

    def __init__(self, cell: SimulatedCell, clock: Clock):
        self.cell = cell
        self.clock = clock
        self._z_ramp: Ramp | None = None
        self._rpm_ramp: Ramp | None = None
        self.exit_log: list[tuple[float, str, float, float]] = []  # (t, RET|SPN, target, rate)
        self.sent: list[tuple[float, float, float]] = []  # (t, rpm, z) of every command
        self._refused = 0

    @property
    def in_exit(self) -> bool:
        return self._z_ramp is not None or self._rpm_ramp is not None

    def prepare(self, stop: StopRequest, clock: Clock) -> None:
        pass

    def measure(self, t_s: float) -> Measurement:
        self.cell.advance_to(t_s)
        return self.cell.measure(t_s)

    def applied(self, t_s: float | None = None) -> tuple[float, float]:
        t = self.clock.now() if t_s is None else t_s
        rpm, z = self.cell.applied
        if self._rpm_ramp is not None:
            rpm = self._rpm_ramp.value(t)
        if self._z_ramp is not None:
            z = self._z_ramp.value(t)
        return rpm, z

    def status(self) -> CellStatus:
        t = self.clock.now()
        rpm, z = self.applied(t)
        phase = RobotPhase.TRAVERSE
        if self.in_exit:
            done = all(r is None or r.done(t) for r in (self._z_ramp, self._rpm_ramp))
            phase = RobotPhase.IDLE if done and rpm == 0.0 else RobotPhase.RETRACT
        problems = ()
        if self._refused:
            problems = (f"{self._refused} command(s) refused: PHASE",)
            self._refused = 0
        return CellStatus(
            phase=phase,
            rpm_applied=rpm,
            z_applied_mm=z,
            position_mm=self.cell.scenario.position_mm(max(t, 0.0)),
            acks_ok=1,
            ack_ms=0.0,
            ack_problems=problems,
            drive_age_s=0.0,
            drive_ready=True,
            drive_running=rpm > 0.0,
            drive_speed_rpm=rpm,
        )

    def send(self, t_s: float, rpm: float, z_mm: float) -> None:
        if self.in_exit:  # the robot program has left host control
            self._refused += 1
            return
        self.sent.append((t_s, rpm, z_mm))
        self.cell.command(t_s, rpm, z_mm)

    def retract(self, z_mm: float, rate_mm_s: float, timeout_s: float) -> str:
        t = self.clock.now()
        rpm, z = self.applied(t)
        if self._rpm_ramp is None:
            self._rpm_ramp = Ramp(t, rpm, rpm, 1.0)
        self._z_ramp = Ramp(t, z, min(z_mm, z), rate_mm_s)
        self.exit_log.append((t, "RET", z_mm, rate_mm_s))
        return ""

    def spindle(self, rpm: float, rate_rpm_s: float, timeout_s: float) -> str:
        t = self.clock.now()
        now_rpm, z = self.applied(t)
        if self._z_ramp is None:
            self._z_ramp = Ramp(t, z, z, 1.0)
        self._rpm_ramp = Ramp(t, now_rpm, rpm, rate_rpm_s)
        self.exit_log.append((t, "SPN", rpm, rate_rpm_s))
        return ""

    def extras(self) -> dict[str, float]:
        """What only a simulated cell knows: the true (noise-free, unfiltered) outputs now."""
        c = self.cell
        kk = c.k - 1
        return {"ack_ms": 0.0, "T_true_degC": c.op.T_degC + c.T_dev[kk], "F_true_N": c.op.F_N + c.F_dev[kk]}
