"""Driver of the dynamometer's streaming ADC (serial, 13-byte frames at 2500 Hz, 3 axes).

Calibration from the cell file: ``F = (V - zero_V) * N_per_V`` per axis, with
``zero_V`` the configured amplifier offset until :meth:`ForceSensor.tare`
measures it (tool out of contact, before the plunge).

The decimation to the control rate happens here and only here, with
:func:`fswmpc.signals.revolution_average`: the mean over the last spindle
revolution. The axial force carries a +-750 N ripple at the spindle frequency
(the tool's run-out and pin geometry); a mean over exactly one revolution
nulls it and its harmonics, where a low-pass filter of the same delay would
only attenuate it, and it costs half a revolution of delay (15 ms at 2000
rpm), which the recipe's delay budget already holds. Before averaging,
axial samples farther than ``spike_N`` from the window's median are taken as
spikes (counted on the reading) and bridged by linear interpolation between
their good neighbours, so the average still spans one whole revolution; a
saturated ADC channel or an amplifier overload flags the reading.
"""

from __future__ import annotations

import math
import time

import numpy as np

from fswmpc.drivers.config import ForceConfig
from fswmpc.drivers.force_protocol import ADC_FULL_COUNTS, ForceFrame, force_stream_decoder
from fswmpc.drivers.interfaces import ChannelState, DeviceTimeout, ForceReading, ForceSensor
from fswmpc.drivers.stream import StreamDriver
from fswmpc.signals import revolution_average

# buffer columns: volts x, y, z; raw axial counts; saturated flag
_VX, _VY, _VZ, _RAW_AXIAL, _SAT = range(5)


class Dynamometer(StreamDriver, ForceSensor):
    """The 3-axis dynamometer on a streaming ADC (see module docstring)."""

    name = "force"

    def __init__(self, config: ForceConfig):
        super().__init__(config, n_columns=5)
        self.volts_per_count = config.full_scale_V / ADC_FULL_COUNTS
        self.zero_V = np.asarray(config.offset_V, dtype=float)
        self.N_per_V = np.asarray(config.N_per_V, dtype=float)
        self.axial = config.axial_index
        self._run_value: int | None = None
        self._run_since = math.nan

    def _make_decoder(self):
        return force_stream_decoder()

    def _ingest(self, frames: list[ForceFrame], t_recv: float) -> None:
        rows, ts = [], []
        k = self.volts_per_count
        for f in frames:
            t = self.clock.stamp(f.counter, t_recv)
            if t is None:
                continue
            c = f.counts
            ts.append(t)
            rows.append((c[0] * k, c[1] * k, c[2] * k, c[self.axial], float(f.saturated)))
            if c[self.axial] != self._run_value:
                self._run_value, self._run_since = c[self.axial], t
        if ts:
            self.buffer.extend(np.asarray(ts), np.asarray(rows, dtype=float))

    def forces_N(self, volts: np.ndarray) -> np.ndarray:
        """Calibrated forces (rows x, y, z in N) of ADC volts."""
        return (volts - self.zero_V) * self.N_per_V

    def tare(self, duration_s: float | None = None) -> tuple[float, float, float]:
        """Zero all axes on the mean of the next ``duration_s`` (default ``tare_s``) of samples.

        Call it with the tool out of contact (robot phase before contact in the
        plunge). Returns the force each axis read before the tare [N].
        """
        duration = self.config.tare_s if duration_s is None else duration_s
        self.check_link()
        t0 = time.monotonic()
        time.sleep(duration)
        self.check_link()
        _, x = self.buffer.window(t0, time.monotonic())
        need = max(4, int(0.5 * duration * self.config.rate_hz))
        if len(x) < need:
            raise DeviceTimeout(f"force: tare got {len(x)} samples in {duration} s, needs {need}")
        if x[:, _SAT].any():
            raise DeviceTimeout("force: ADC saturated during the tare; check the amplifier range")
        mean_V = x[:, :3].mean(axis=0)
        before = self.forces_N(mean_V)
        self.zero_V = mean_V
        return float(before[0]), float(before[1]), float(before[2])

    def read(self, rpm: float, t_s: float | None = None) -> ForceReading:
        """Revolution averages at host time ``t_s`` (default now) for spindle speed ``rpm``."""
        now = time.monotonic() if t_s is None else t_s  # when the reading is asked for
        # drains what arrived (stamped by the frame counter): what the device sent until now is in,
        # however late this thread got to look, and the reading's age is judged at `now`
        self.check_link()
        period = 60.0 / max(abs(rpm), 1e-6)
        t1 = max(now, self.buffer.latest_t()) if t_s is None else now
        t, x = self.buffer.window(now - 2.0 * period - self.config.stale_after_s, t1)
        latest = float(t[-1]) if len(t) else self.buffer.latest_t()
        if not len(t):
            state = ChannelState("stale" if math.isfinite(latest) else "no_data")
            return ForceReading(now, math.nan, (math.nan,) * 3, 0, 0, False, state)
        # average the last whole revolution that has arrived (not a partial one ending at now)
        # (half a sample past the newest one, so float rounding never adds a sample to the window)
        t_ref = min(now, latest) + 0.5 * self.clock.period
        F = self.forces_N(x[:, :3])
        axial = F[:, self.axial]
        in_rev = t > t_ref - period
        med = float(np.median(axial[in_rev])) if in_rev.any() else float(np.median(axial))
        good = np.abs(axial - med) <= self.config.spike_N
        n_spikes = int((~good & in_rev).sum())
        if good.any():
            if not good.all():  # bridge spikes linearly: the revolution stays whole, ripple-free
                F = np.column_stack([np.interp(t, t[good], F[good, a]) for a in range(3)])
            vals = [revolution_average(t, F[:, a], t_ref, rpm) for a in range(3)]
        else:
            vals = [math.nan] * 3
        if now - latest > self.config.stale_after_s:
            state = ChannelState("stale", latest)
        elif (
            self._run_value is not None
            and int(x[-1, _RAW_AXIAL]) == self._run_value
            and latest - self._run_since >= self.config.frozen_after_s
        ):
            state = ChannelState("frozen", self._run_since)
        else:
            state = ChannelState("ok")
        saturated = bool(x[in_rev, _SAT].any()) if in_rev.any() else bool(x[-1, _SAT])
        n = int(in_rev.sum())
        return ForceReading(
            t_ref - 0.5 * self.clock.period,
            vals[self.axial],
            (vals[0], vals[1], vals[2]),
            n,
            n_spikes,
            saturated,
            state,
        )

    def samples(self, t0: float, t1: float) -> dict[str, np.ndarray]:
        """Raw buffered samples with host time in (t0, t1], calibrated [N]."""
        t, x = self.buffer.window(t0, t1)
        F = self.forces_N(x[:, :3])
        return {
            "t_s": t,
            "Fx_N": F[:, 0],
            "Fy_N": F[:, 1],
            "Fz_N": F[:, 2],
            "saturated": x[:, _SAT] > 0,
        }
