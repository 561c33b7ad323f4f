"""The emulated thermocouple receiver (333 Hz) and dynamometer ADC (2500 Hz).

Each pacing step takes the sensor samples the simulator produced since the
last step (its own sample grid, so no sample is invented or skipped), adds
what the fault set asks for, encodes them in the documented frames and
writes them to the two pseudo-terminals. Out of contact (plunge, and from
:attr:`VirtualCell.contact_end_s` on: the tool has left the plate) the same
grid carries ambient temperatures and zero force plus sensor noise. Each step
also hands the spindle drive what the robot applies (:meth:`VirtualCell.applied`).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

import numpy as np

from fswmpc.drivers.force_protocol import encode_force_frame, volts_to_counts
from fswmpc.drivers.thermocouple_protocol import encode_tc_frame
from fswmpc.drivers.virtual.faults import ActiveFault
from fswmpc.drivers.virtual.pty import PtyPort
from fswmpc.drivers.virtual.state import CellState, stream_grid

#: A pacing gap longer than the step by this much is a stall of the emulated devices [s]: the host
#: did not run their process (a real device never stalls so). Recorded, so that a test can tell a
#: hold the cell caused (its sensors really fell silent) from one the weld software caused.
STALL_S = 0.01
#: How many stalls a cell keeps (the first ones; a count of all is kept too).
STALLS_KEPT = 1000


class _Output:
    """Frame-level faults of one stream (drop, corrupt, delay, cut) and an order-keeping FIFO."""

    def __init__(self, cell: CellState, target: str, port: PtyPort):
        self.cell, self.target, self.port = cell, target, port
        self.fifo: deque[tuple[float, bytes]] = deque()
        self.last_due = 0.0
        self.sent = 0

    def push(self, tau: float, frame: bytes) -> None:
        faults, target = self.cell.faults, self.target
        if faults:
            if faults.find("cut", target, tau) or faults.find("drop", target, tau):
                return
            if faults.find("corrupt", target, tau):
                rng = self.cell.rng
                b = bytearray(frame)
                b[int(rng.integers(len(b)))] ^= int(rng.integers(1, 256))
                frame = bytes(b)
            delayed = faults.find("delay", target, tau)
            due = tau + (delayed.fault.delay_s if delayed else 0.0)
        else:
            due = tau
        self.last_due = max(due, self.last_due)
        self.fifo.append((self.last_due, frame))

    def flush(self, tau: float) -> None:
        out = bytearray()
        while self.fifo and self.fifo[0][0] <= tau:
            out += self.fifo.popleft()[1]
            self.sent += 1
        if out:
            self.port.write(bytes(out))


class VirtualStreams:
    """Drives the plant and both sensor streams at the pacing step."""

    def __init__(self, cell: CellState, tc_port: PtyPort, force_port: PtyPort):
        self.cell = cell
        rc = cell.recipe.cell
        self.tc_rate = rc.tc_rate_hz
        self.f_rate = rc.force_rate_hz
        self.tc_out = _Output(cell, "thermocouples", tc_port)
        self.f_out = _Output(cell, "force", force_port)
        self.tc_counter = 0
        self.f_counter = 0
        start = cell.sim_time(0.0)
        self.tc_last = start  # scenario time of the last emitted sample
        self.f_last = start
        #: (cell time at which the stall began [s], its length [s]) of each pacing gap longer than
        #: the step by more than STALL_S, the first STALLS_KEPT of them; ``stall_count`` counts all
        self.stalls: list[tuple[float, float]] = []
        self.stall_count = 0
        fc = cell.config.force
        self.N_per_V = fc.N_per_V
        self.full_scale_V = fc.full_scale_V

    def run(self, stop: threading.Event) -> None:
        cell = self.cell
        step = cell.options.step_s
        next_t = last = cell.now_s()
        while not stop.is_set():
            next_t += step
            delay = next_t - cell.now_s()
            if delay > 0 and stop.wait(delay):
                break
            if delay < -0.5:  # far behind (machine stalled): skip ahead, do not burst
                next_t = cell.now_s()
            tau = cell.now_s()
            if tau - last > step + STALL_S:
                self.stall_count += 1
                if len(self.stalls) < STALLS_KEPT:
                    self.stalls.append((last, tau - last))
            last = tau
            self.step(tau)

    # ------------------------------------------------------------------ one step
    def step(self, tau: float) -> None:
        cell = self.cell
        t_now = cell.sim_time(tau)
        with cell.lock:
            cell.advance(tau)
            tc = self._segments(
                t_now,
                self.tc_last,
                self.tc_rate,
                cell.sim.thermocouple_samples,
                self._tc_out_of_contact,
            )
            fs = self._segments(t_now, self.f_last, self.f_rate, cell.sim.force_samples, self._force_out_of_contact)
            rpm = cell.applied(tau)[0]
            F_true = cell.true_force_N()
        cell.spindle.update(tau, rpm, F_true)
        if len(tc[0]):
            self.tc_last = float(tc[0][-1])
            self._emit_tc(tau, *tc)
        if len(fs[0]):
            self.f_last = float(fs[0][-1])
            self._emit_force(tau, *fs)
        self.tc_out.flush(tau)
        self.f_out.flush(tau)

    def _segments(
        self,
        t_now: float,
        t_last: float,
        rate: float,
        from_sim: Callable[[float, float], tuple[np.ndarray, ...]],
        out_of_contact: Callable[[np.ndarray], tuple[np.ndarray, ...]],
    ) -> tuple[np.ndarray, ...]:
        """Samples in (t_last, t_now]: simulated in contact, out of contact before and after."""
        T = self.cell.contact_end_s
        parts = []
        if t_last < min(t_now, 0.0):
            parts.append(out_of_contact(stream_grid(t_last, min(t_now, 0.0), rate)))
        b0, b1 = max(t_last, 0.0), min(t_now, T)
        last = t_last
        if b1 > b0:
            parts.append(from_sim(b0, b1))
            if len(parts[-1][0]):
                last = float(parts[-1][0][-1])
        if t_now > T:
            parts.append(out_of_contact(stream_grid(max(last, T), t_now, rate)))
        if not parts:
            return (np.zeros(0),)
        if len(parts) == 1:
            return parts[0]
        return tuple(np.concatenate(cols) for cols in zip(*parts, strict=True))

    def _tc_out_of_contact(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        cell = self.cell
        noise = cell.recipe.cell.T_noise_degC
        amb = cell.options.ambient_degC
        probe = amb + noise * cell.rng.standard_normal(len(t))
        shoulder = amb + noise * cell.rng.standard_normal(len(t))
        angle = np.mod(2 * np.pi * cell.sim.op.rpm / 60.0 * t, 2 * np.pi)
        return t, probe, shoulder, angle

    def _force_out_of_contact(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        cell = self.cell
        return t, cell.recipe.cell.F_noise_N * cell.rng.standard_normal(len(t))

    # ------------------------------------------------------------------ encode
    def _emit_tc(self, tau: float, t, probe, shoulder, angle) -> None:
        faults = self.cell.faults
        for i in range(len(t)):
            p, s = float(probe[i]), float(shoulder[i])
            p_open = s_open = False
            if faults:
                p_open = faults.find("tc_open", "probe", tau) is not None
                s_open = faults.find("tc_open", "shoulder", tau) is not None
                p = _drifted(faults.find("drift", "probe", tau), p, tau)
                s = _drifted(faults.find("drift", "shoulder", tau), s, tau)
                p = _frozen(faults.find("freeze", "probe", tau), p, self.cell.rng)
                s = _frozen(faults.find("freeze", "shoulder", tau), s, self.cell.rng)
            frame = encode_tc_frame(self.tc_counter, s, p, float(angle[i]), shoulder_open=s_open, probe_open=p_open)
            self.tc_counter = (self.tc_counter + 1) & 0xFFFF
            self.tc_out.push(tau, frame)

    def _emit_force(self, tau: float, t, F) -> None:
        faults = self.cell.faults
        rx, ry = self.cell.options.force_ratio_xy
        off = self.cell.options.amplifier_offset_V
        fs, k = self.full_scale_V, self.N_per_V
        for i in range(len(t)):
            Fz = float(F[i])
            if faults:
                spike = faults.find("spike", "force", tau)
                if spike is not None:
                    Fz += 20000.0 if spike.fault.value is None else spike.fault.value
                Fz = _drifted(faults.find("drift", "force", tau), Fz, tau)
                Fz = _frozen(faults.find("freeze", "force", tau), Fz, self.cell.rng)
            forces = (rx * Fz, ry * Fz, Fz)
            volts = [f / k[a] + off[a] for a, f in enumerate(forces)]
            status = sum(1 << a for a, v in enumerate(volts) if abs(v) >= fs)
            counts = tuple(volts_to_counts(v, fs) for v in volts)
            frame = encode_force_frame(self.f_counter, counts, status)
            self.f_counter = (self.f_counter + 1) & 0xFFFF
            self.f_out.push(tau, frame)


def _frozen(active: ActiveFault | None, value: float, rng: np.random.Generator | None = None) -> float:
    """A frozen channel repeats its captured value (given, or the first value it froze at), plus the
    fault's ``noise`` (a stuck reading can still look alive)."""
    if active is None:
        return value
    if active.captured is None:
        active.captured = value if active.fault.value is None else float(active.fault.value)
    if active.fault.noise > 0 and rng is not None:
        return active.captured + active.fault.noise * float(rng.standard_normal())
    return active.captured


def _drifted(active: ActiveFault | None, value: float, tau: float) -> float:
    """A drifting channel: the reading moves away from the truth at the fault's ``value`` per second."""
    if active is None:
        return value
    rate = -100.0 if active.fault.value is None else float(active.fault.value)
    return value + rate * (tau - active.fault.start_s)
