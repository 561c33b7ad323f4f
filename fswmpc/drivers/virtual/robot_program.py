"""The emulated robot-side program: the line protocol on a pseudo-terminal.

It behaves as docs/protocols/robot.md asks of the real program: every valid
``CMD`` is acknowledged when it reaches the robot (after the recipe's serial
link latency) with what the robot applies at that moment, the command itself
is applied by the simulator's robot at its next update tick, commands outside
the traverse or outside the recipe's limits are refused (``NAK PHASE`` /
``NAK RANGE``), a heartbeat goes out every ``robot_heartbeat_s`` and the
host link is flagged lost after ``robot_watchdog_s`` without a frame from the host.

The exit (safe stop): the first accepted ``RET`` or ``SPN`` takes the program
out of host control for good (later ``CMD`` get ``NAK PHASE``). From then on
the program itself moves z* and the spindle speed along
:class:`fswmpc.limits.Ramp` motions, starting from what it applied at receipt,
and applies them at its update ticks (the simulator's robot tick grid, so the
applied values step toward the targets as a staircase). While the tool is in
the plate the ramped values drive the plant, so the process sees the retract.
Without a host exit, the program runs its own safe stop (retract to
``clear_z_mm`` at ``retract_rate_mm_s``, then the spindle to 0 at
``spindle_stop_rate_rpm_s``) at the end of the traverse, and when its watchdog
fires during the traverse after the host has been heard. The phase is
``RETRACT`` while anything moves, ``IDLE`` once z* is at its target and the
spindle at 0 rpm.

For tests the program records every accepted ``CMD`` (``received``), every
accepted host ``RET`` / ``SPN`` (``exit_log``), its own safe stop
(``program_stop``) and when the retract reached its target and the spindle
stopped (``retracted_at``, ``spindle_stopped_at``), all in virtual-cell time.
Fault ``stall:robot``: commands are acknowledged but not applied (``RET`` and
``SPN`` still work); ``deaf:robot``: the program hears nothing from the host
(its heartbeats still go out). A hung-up port (``port.close()``) leaves the
program running, deaf and mute, so its watchdog still stops the cell.
"""

from __future__ import annotations

import bisect
import collections
import heapq
import math
import select
import threading
from dataclasses import dataclass

from fswmpc.drivers.robot_protocol import (
    HostCommand,
    HostRetract,
    HostSpindle,
    LineDecoder,
    RobotState,
    encode_nak,
    encode_state,
    parse_host_frame,
)
from fswmpc.drivers.virtual.pty import PtyPort
from fswmpc.drivers.virtual.state import CellState
from fswmpc.limits import Ramp
from fswmpc.phases import RobotPhase

_EPS = 1e-9
RECEIVED_KEEP = 100_000  # accepted commands remembered in VirtualRobot.received


def _hold(t0: float, value: float) -> Ramp:
    """A motion that stays where it is."""
    return Ramp(t0, value, value, 1.0)


def _at(ramp: Ramp, t: float) -> float:
    """The ramp's value at ``t``; exactly its target once within round-off of it."""
    v = ramp.value(t)
    return ramp.target if abs(v - ramp.target) <= 1e-6 else v


@dataclass
class ProgramExit:
    """The robot program out of host control: its two motions (scenario time)."""

    t0: float  # scenario time it left host control
    start: tuple[float, float]  # (rpm, z) applied then
    rpm: Ramp
    z: Ramp
    rpm_cmd: tuple[float, float] | None = None  # (target, rate) of the last SPN (or own stop)
    z_cmd: tuple[float, float] | None = None  # (target, rate) of the last RET (or own retract)
    retract_pending: bool = False  # a retract has not reached its target yet
    changed_s: float = -math.inf  # scenario time a motion was last (re)started
    then_stop_rate: float | None = None  # own safe stop: spindle ramp once the retract is done


class VirtualRobot:
    def __init__(self, cell: CellState, port: PtyPort):
        self.cell = cell
        self.port = port
        self.decoder = LineDecoder(parse_host_frame)
        self.latency_s = cell.recipe.cell.link_latency_s
        self._out: list[tuple[float, int, object]] = []  # (due tau, order, frame builder) heap
        self._order = 0
        self._last_due = 0.0
        self._arrivals: list[tuple[float, int]] = []  # (scenario time the command arrives, seq)
        self.last_host_rx = 0.0
        self.host_heard = False
        self.robot_seq = 0
        self.commands = 0
        self.naks = 0
        # the program's update ticks (scenario time sim.tick0 + j * sim.Tr) and its exit
        sim = cell.sim
        self._j = math.ceil((cell.sim_time(0.0) - sim.tick0) / sim.Tr - _EPS)  # next tick to run
        self._hist: collections.deque[tuple[float, float, float, bool]] = collections.deque(maxlen=32)
        self.exit: ProgramExit | None = None
        # records for tests (virtual-cell time tau)
        self.received: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=RECEIVED_KEEP)
        self.exit_log: list[tuple[float, str, tuple[float, float]]] = []
        self.program_stop: tuple[float, str] | None = None  # (tau, "end of traverse" | "watchdog")
        self.retracted_at: float | None = None
        self.spindle_stopped_at: float | None = None

    # ------------------------------------------------------------------ the program's ticks
    def _tick_time(self, j: int) -> float:
        sim = self.cell.sim
        return sim.tick0 + j * sim.Tr  # exactly the simulator's robot tick instants

    def run_ticks(self, t: float) -> None:
        """Run the program's update ticks up to scenario time ``t``. Hold ``cell.lock``."""
        cell = self.cell
        while True:
            tk = self._tick_time(self._j)
            if tk > t + 1e-12:
                return
            silent = (
                self.host_heard and cell.options.approach_s + tk - self.last_host_rx > cell.options.robot_watchdog_s
            )
            if self.exit is None:
                if tk > cell.traverse_s:
                    self._own_safe_stop(cell.traverse_s, "end of traverse")
                elif tk >= 0.0 and silent:
                    self._own_safe_stop(tk, "watchdog")
            elif silent and self.program_stop is None and tk >= self.exit.t0:
                self._finish_safe_stop(tk)  # the host began a stop, then fell silent: finish it
            if self.exit is not None:
                self._exit_tick(tk)
            self._j += 1

    def _exit_tick(self, tk: float) -> None:
        cell, e = self.cell, self.exit
        rpm, z = _at(e.rpm, tk), _at(e.z, tk)
        tau = cell.options.approach_s + tk
        if e.retract_pending and z == e.z.target:
            e.retract_pending = False
            self.retracted_at = tau
        if e.then_stop_rate is not None and not e.retract_pending:
            e.rpm = Ramp(tk, rpm, 0.0, e.then_stop_rate)  # then stop the spindle
            e.rpm_cmd = (0.0, e.then_stop_rate)
            e.then_stop_rate = None
        if rpm == 0.0 and e.rpm.target == 0.0 and self.spindle_stopped_at is None:
            self.spindle_stopped_at = tau
        idle = rpm == 0.0 and z == e.z.target and e.then_stop_rate is None
        self._hist.append((tk, rpm, z, idle))
        if 0.0 <= tk <= cell.contact_end_s:
            if z <= cell.surface_z_mm:
                cell.contact_end_s = tk  # the tool leaves the plate at this tick
            else:  # the plant follows the exit motions while the tool is in the plate
                cell.sim.command(tk - self.latency_s, rpm, z)

    def _start_exit(self, t0: float) -> ProgramExit:
        rpm, z = self._host_applied_at(t0)
        self.exit = ProgramExit(t0, (rpm, z), _hold(t0, rpm), _hold(t0, z))
        if t0 < 0.0:  # left before the traverse: the tool never enters the plate
            self.cell.contact_end_s = min(self.cell.contact_end_s, 0.0)
        return self.exit

    def _own_safe_stop(self, t0: float, why: str) -> None:
        """The program's own safe stop: retract to its clearance, then stop the spindle."""
        o = self.cell.options
        e = self._start_exit(t0)
        z = e.start[1]
        e.z = Ramp(t0, z, min(o.clear_z_mm, z), o.retract_rate_mm_s)
        e.z_cmd = (o.clear_z_mm, o.retract_rate_mm_s)
        e.retract_pending = True
        e.then_stop_rate = o.spindle_stop_rate_rpm_s
        e.changed_s = t0
        self.program_stop = (o.approach_s + t0, why)

    def _finish_safe_stop(self, tk: float) -> None:
        """Watchdog during a host-started exit: retract to the clearance (if not already there or on the
        way), then stop the spindle; motions the host already asked for that lead there are kept."""
        o, e = self.cell.options, self.exit
        rpm, z = _at(e.rpm, tk), _at(e.z, tk)
        if e.z.target > o.clear_z_mm:
            e.z = Ramp(tk, z, min(o.clear_z_mm, z), o.retract_rate_mm_s)
            e.z_cmd = (o.clear_z_mm, o.retract_rate_mm_s)
            e.retract_pending = True
        if e.rpm.target != 0.0:
            if e.retract_pending:
                e.rpm = _hold(tk, rpm)
                e.then_stop_rate = o.spindle_stop_rate_rpm_s
            else:
                e.rpm = Ramp(tk, rpm, 0.0, o.spindle_stop_rate_rpm_s)
                e.rpm_cmd = (0.0, o.spindle_stop_rate_rpm_s)
        e.changed_s = tk
        self.program_stop = (o.approach_s + tk, "watchdog")

    # ------------------------------------------------------------------ state
    def _host_applied_at(self, t: float) -> tuple[float, float]:
        """What the simulator's robot applies at ``t`` under host control (the plant may lag)."""
        sim = self.cell.sim
        j = math.floor((t - sim.tick0) / sim.Tr + 1e-9)  # last tick at or before t
        if j < sim.next_tick:
            return sim.applied
        t_tick = self._tick_time(j)
        arrived = [c for c in sim.pending if c[0] <= t_tick + 1e-12]
        return arrived[-1][1:] if arrived else sim.received

    def _entry(self, t: float) -> tuple[float, float, float, bool] | None:
        """The exit tick in force at ``t`` (None before the first one)."""
        for entry in reversed(self._hist):
            if entry[0] <= t + 1e-12:
                return entry
        return None

    def applied_at(self, t: float) -> tuple[float, float]:
        """(rpm, z) the robot applies at scenario time ``t``. Hold ``cell.lock``."""
        self.run_ticks(t)
        e = self.exit
        if e is None or t < e.t0:
            return self._host_applied_at(t)
        entry = self._entry(t)
        return e.start if entry is None else (entry[1], entry[2])

    def phase_at(self, t: float) -> RobotPhase:
        """The weld phase at scenario time ``t``. Hold ``cell.lock``."""
        self.run_ticks(t)
        e = self.exit
        if e is not None and t >= e.t0:
            entry = self._entry(t)
            # IDLE: nothing moved at the last tick, and no motion began since
            idle = entry is not None and entry[3] and not entry[0] < e.changed_s <= t
            return RobotPhase.IDLE if idle else RobotPhase.RETRACT
        if t < 0.0:
            return RobotPhase.PLUNGE
        return RobotPhase.TRAVERSE if t <= self.cell.traverse_s else RobotPhase.RETRACT

    def _applied_seq(self, t: float) -> int:
        """Sequence number of the command applied at the robot's last tick (0: none yet)."""
        e = self.exit
        entry = self._entry(t) if e is not None and t >= e.t0 else None
        if entry is not None:
            t_tick = entry[0]
        else:
            sim = self.cell.sim
            if sim.next_tick == 0:
                return 0
            t_tick = sim.tick0 + (sim.next_tick - 1) * sim.Tr
        i = bisect.bisect_right(self._arrivals, (t_tick + 1e-12, 1 << 30))
        if i > 256:  # forget what can no longer be the last applied
            del self._arrivals[: i - 1]
            i = 1
        return self._arrivals[i - 1][1] if i else 0

    def state(self, kind: str, seq: int, tau: float) -> RobotState:
        cell = self.cell
        with cell.lock:
            cell.advance(tau)
            t = cell.sim_time(tau)
            rpm, z = self.applied_at(t)
            applied = self._applied_seq(t)
            phase = self.phase_at(t)
            position = cell.position_mm(tau)
        link = tau - self.last_host_rx <= cell.options.robot_watchdog_s
        return RobotState(kind, seq, applied, rpm, z, phase, position, link)

    # ------------------------------------------------------------------ output with faults
    def _schedule(self, due: float, build) -> None:
        tau = due
        faults = self.cell.faults
        if faults:
            if faults.find("cut", "robot", tau) or faults.find("drop", "robot", tau):
                return
            delayed = faults.find("delay", "robot", tau)
            if delayed is not None:
                due += delayed.fault.delay_s
        due = max(due, self._last_due)  # a serial line keeps the order
        self._last_due = due
        self._order += 1
        heapq.heappush(self._out, (due, self._order, build))

    def _send_due(self, tau: float) -> None:
        while self._out and self._out[0][0] <= tau:
            _, _, build = heapq.heappop(self._out)
            frame = build(tau)  # the state as it is when the frame goes out
            if self.cell.faults.find("corrupt", "robot", tau):
                rng = self.cell.rng
                b = bytearray(frame)
                b[int(rng.integers(len(b)))] ^= int(rng.integers(1, 256))
                frame = bytes(b)
            self.port.write(frame)

    def _nak(self, seq: int, code: str, arrive: float) -> None:
        self.naks += 1
        self._schedule(arrive, lambda _t: encode_nak(seq, code))

    def _ack(self, seq: int, arrive: float) -> None:
        self._schedule(arrive, lambda t: encode_state(self.state("ACK", seq, t)))

    # ------------------------------------------------------------------ input
    def _on_command(self, cmd: HostCommand, tau: float) -> None:
        """A ``CMD`` read at ``tau``: it reaches the robot after the link latency. Hold ``cell.lock``."""
        cell = self.cell
        lim = cell.recipe.limits
        arrive = tau + self.latency_s
        self.commands += 1
        if self.phase_at(cell.sim_time(arrive)) != RobotPhase.TRAVERSE:
            return self._nak(cmd.seq, "PHASE", arrive)
        if not (lim.rpm_min <= cmd.rpm <= lim.rpm_max and lim.z_min_mm <= cmd.z_mm <= lim.z_max_mm):
            return self._nak(cmd.seq, "RANGE", arrive)
        if not cell.faults.find("stall", "robot", arrive):
            t_sim = cell.sim_time(tau)
            cell.advance(tau)
            cell.sim.command(t_sim, cmd.rpm, cmd.z_mm)  # arrives after the link latency
            self._arrivals.append((t_sim + self.latency_s, cmd.seq))
        self.received.append((arrive, cmd.rpm, cmd.z_mm))
        self._ack(cmd.seq, arrive)

    def _on_exit_frame(self, frame: HostRetract | HostSpindle, tau: float) -> None:
        """A ``RET`` or ``SPN`` read at ``tau``; accepted in every phase. Hold ``cell.lock``."""
        cell, o = self.cell, self.cell.options
        arrive = tau + self.latency_s
        t0 = cell.sim_time(arrive)
        rpm_now, z_now = self.applied_at(t0)  # what the robot applies at receipt
        if isinstance(frame, HostRetract):
            target, rate = frame.z_mm, frame.rate_mm_s
            ok = 0.0 < rate <= o.robot_max_retract_rate_mm_s and target <= z_now + _EPS  # never plunge
        else:
            target, rate = frame.rpm, frame.rate_rpm_s
            ok = 0.0 < rate <= o.robot_max_spindle_rate_rpm_s and 0.0 <= target <= cell.recipe.limits.rpm_max
        if not ok:
            return self._nak(frame.seq, "RANGE", arrive)
        e = self.exit if self.exit is not None else self._start_exit(t0)
        if isinstance(frame, HostRetract):
            if e.z_cmd != (target, rate):  # a repeated RET (same target and rate) changes nothing
                e.z = Ramp(t0, z_now, min(target, z_now), rate)
                e.z_cmd = (target, rate)
                e.changed_s = t0
                if e.z.target != z_now or self.retracted_at is None:  # a move (or none confirmed yet)
                    e.retract_pending = True
                    self.retracted_at = None
            self.exit_log.append((arrive, "RET", (target, rate)))
        else:
            if e.rpm_cmd != (target, rate):
                e.rpm = Ramp(t0, rpm_now, target, rate)
                e.rpm_cmd = (target, rate)
                e.changed_s = t0
                e.then_stop_rate = None  # the host took over the spindle
                if target != 0.0 or rpm_now != 0.0:
                    self.spindle_stopped_at = None
            self.exit_log.append((arrive, "SPN", (target, rate)))
        self._arrivals.append((t0, frame.seq))
        self._ack(frame.seq, arrive)

    def run(self, stop: threading.Event) -> None:
        cell = self.cell
        hb_period = cell.options.robot_heartbeat_s
        next_hb = cell.now_s() + hb_period
        self.last_host_rx = cell.now_s()
        fd = self.port.fileno()
        while not stop.is_set():
            if self.port.closed:  # hung up: the program goes on (its ticks, its watchdog), deaf and mute
                with cell.lock:
                    cell.advance(cell.now_s())
                stop.wait(0.05)
                continue
            tau = cell.now_s()
            wake = min(next_hb, self._out[0][0] if self._out else next_hb, tau + 0.05)
            try:
                r, _, _ = select.select([fd], [], [], max(0.0, wake - tau))
            except (OSError, ValueError):  # the port was closed meanwhile
                continue
            tau = cell.now_s()
            if r:
                data = self.port.read()
                faults = cell.faults
                if data and not (faults.find("cut", "robot", tau) or faults.find("deaf", "robot", tau)):
                    for frame in self.decoder.feed(data):
                        with cell.lock:
                            cell.advance(tau)  # ticks until now still see the previous silence
                            self.last_host_rx = tau
                            self.host_heard = True
                            if isinstance(frame, HostCommand):
                                self._on_command(frame, tau)
                            elif isinstance(frame, HostRetract | HostSpindle):
                                self._on_exit_frame(frame, tau)
            if tau >= next_hb:
                self.robot_seq = (self.robot_seq + 1) % 65536
                seq = self.robot_seq
                self._schedule(tau, lambda t, seq=seq: encode_state(self.state("HB", seq, t)))
                next_hb += hb_period
                if next_hb < tau:
                    next_hb = tau + hb_period
            self._send_due(cell.now_s())
