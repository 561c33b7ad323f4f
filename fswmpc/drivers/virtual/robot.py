"""The emulated robot-side program: the line protocol on a pseudo-terminal.

It behaves as docs/protocols/robot.md asks of the real program: every valid
``CMD`` is acknowledged when it reaches the robot (after the recipe's serial
link latency) with what the robot applies at that moment, the command itself
is applied by the simulator's robot at its next update tick, commands outside
the traverse or outside the recipe's limits are refused (``NAK PHASE`` /
``NAK RANGE``), a heartbeat goes out every ``robot_heartbeat_s`` and the
host link is flagged lost (the robot holds its last command) after
``robot_watchdog_s`` without a frame from the host.
"""

from __future__ import annotations

import bisect
import heapq
import select
import threading

from fswmpc.drivers.robot_protocol import (
    HostCommand,
    LineDecoder,
    RobotState,
    encode_nak,
    encode_state,
    parse_host_frame,
)
from fswmpc.drivers.virtual.cell import VirtualCell
from fswmpc.drivers.virtual.pty import PtyPort


class VirtualRobot:
    def __init__(self, cell: VirtualCell, port: PtyPort):
        self.cell = cell
        self.port = port
        self.decoder = LineDecoder(parse_host_frame)
        self.latency_s = cell.recipe.cell.link_latency_s
        self._out: list[tuple[float, int, object]] = []  # (due tau, order, frame builder) heap
        self._order = 0
        self._last_due = 0.0
        self._arrivals: list[tuple[float, int]] = []  # (scenario time the command arrives, seq)
        self.last_host_rx = 0.0
        self.robot_seq = 0
        self.commands = 0
        self.naks = 0

    # ------------------------------------------------------------------ state
    def _applied_seq(self) -> int:
        """Sequence number of the command applied at the robot's last tick (0: none yet)."""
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
            rpm, z = cell.sim.applied
            applied = self._applied_seq()
        link = tau - self.last_host_rx <= cell.options.robot_watchdog_s
        return RobotState(kind, seq, applied, rpm, z, cell.phase(tau), cell.position_mm(tau), link)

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

    # ------------------------------------------------------------------ input
    def _on_command(self, cmd: HostCommand, tau: float) -> None:
        cell = self.cell
        lim = cell.recipe.limits
        arrive = tau + self.latency_s
        self.commands += 1
        if cell.phase(arrive) != "TRAVERSE":
            code = "PHASE"
        elif not (
            lim.rpm_min <= cmd.rpm <= lim.rpm_max and lim.z_min_mm <= cmd.z_mm <= lim.z_max_mm
        ):
            code = "RANGE"
        else:
            code = ""
        if code:
            self.naks += 1
            self._schedule(arrive, lambda _t: encode_nak(cmd.seq, code))
            return
        t_sim = cell.sim_time(tau)
        with cell.lock:
            cell.advance(tau)
            cell.sim.command(t_sim, cmd.rpm, cmd.z_mm)  # arrives after the link latency
        self._arrivals.append((t_sim + self.latency_s, cmd.seq))
        self._schedule(arrive, lambda t: encode_state(self.state("ACK", cmd.seq, t)))

    def run(self, stop: threading.Event) -> None:
        cell = self.cell
        hb_period = cell.options.robot_heartbeat_s
        next_hb = cell.now_s() + hb_period
        self.last_host_rx = cell.now_s()
        fd = self.port.fileno()
        while not stop.is_set():
            tau = cell.now_s()
            wake = min(next_hb, self._out[0][0] if self._out else next_hb, tau + 0.05)
            r, _, _ = select.select([fd], [], [], max(0.0, wake - tau))
            tau = cell.now_s()
            if r:
                data = self.port.read()
                if data and not cell.faults.find("cut", "robot", tau):
                    for frame in self.decoder.feed(data):
                        self.last_host_rx = tau
                        if isinstance(frame, HostCommand):
                            self._on_command(frame, tau)
            if tau >= next_hb:
                self.robot_seq = (self.robot_seq + 1) % 65536
                seq = self.robot_seq
                self._schedule(tau, lambda t, seq=seq: encode_state(self.state("HB", seq, t)))
                next_hb += hb_period
                if next_hb < tau:
                    next_hb = tau + hb_period
            self._send_due(cell.now_s())
