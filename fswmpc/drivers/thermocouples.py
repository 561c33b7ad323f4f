"""Driver of the tool-thermocouple receiver (serial, 12-byte frames at 333 Hz).

The reader thread decodes every frame (CRC failures dropped and counted,
counter gaps counted), stamps it on the host's monotonic clock and buffers
it; :meth:`ThermocoupleReceiver.read` returns the revolution averages of the
probe and shoulder channels at a given time together with each channel's
health: ``open`` when the transmitter flags an open thermocouple, ``frozen``
when a channel has repeated the same raw value for ``frozen_after_s``
(a real thermocouple at 0.1 degC resolution with its ripple and noise never
does), ``stale`` when the newest sample is older than ``stale_after_s``.
Open samples are left out of the average.
"""

from __future__ import annotations

import math
import time

import numpy as np

from fswmpc.drivers.config import ThermocoupleConfig
from fswmpc.drivers.interfaces import ChannelState, TemperatureReading, TemperatureReceiver
from fswmpc.drivers.stream import StreamDriver
from fswmpc.drivers.thermocouple_protocol import TcFrame, tc_stream_decoder
from fswmpc.signals import revolution_average

# buffer columns
_PROBE, _SHOULDER, _PROBE_RAW, _SHOULDER_RAW, _FLAGS, _ANGLE = range(6)


class _RunTracker:
    """Start time of the current run of identical raw values of one channel."""

    def __init__(self) -> None:
        self.value: int | None = None
        self.since = math.nan

    def update(self, value: int, t: float) -> None:
        if value != self.value:
            self.value, self.since = value, t


class ThermocoupleReceiver(StreamDriver, TemperatureReceiver):
    """The wireless thermocouple receiver on a serial port (see module docstring)."""

    name = "thermocouples"

    def __init__(self, config: ThermocoupleConfig):
        super().__init__(config, n_columns=6)
        self.runs = {"probe": _RunTracker(), "shoulder": _RunTracker()}

    def _make_decoder(self):
        return tc_stream_decoder()

    def _ingest(self, frames: list[TcFrame], t_recv: float) -> None:
        rows, ts = [], []
        for f in frames:
            t = self.clock.stamp(f.counter, t_recv)
            if t is None:
                continue
            ts.append(t)
            rows.append((f.probe_degC, f.shoulder_degC, f.probe_raw, f.shoulder_raw, f.flags, f.angle_rad))
            if not f.probe_open:
                self.runs["probe"].update(f.probe_raw, t)
            if not f.shoulder_open:
                self.runs["shoulder"].update(f.shoulder_raw, t)
        if ts:
            self.buffer.extend(np.asarray(ts), np.asarray(rows, dtype=float))

    def read(self, rpm: float, t_s: float | None = None) -> TemperatureReading:
        """Revolution averages at host time ``t_s`` (default now) for spindle speed ``rpm``.

        Raises :class:`LinkLost` when the stream is silent or the port failed.
        """
        now = time.monotonic() if t_s is None else t_s  # when the reading is asked for
        # drains what arrived (stamped by the frame counter): what the device sent until now is in,
        # however late this thread got to look, and the reading's age is judged at `now`
        self.check_link()
        period = 60.0 / max(abs(rpm), 1e-6)
        t1 = max(now, self.buffer.latest_t()) if t_s is None else now
        t, x = self.buffer.window(now - 2.0 * period - self.config.stale_after_s, t1)
        latest = float(t[-1]) if len(t) else self.buffer.latest_t()
        stale = now - latest > self.config.stale_after_s
        # average the last whole revolution that has arrived (not a partial one ending at now)
        # (half a sample past the newest one, so float rounding never adds a sample to the window)
        t_ref = min(now, latest) + 0.5 * self.clock.period if math.isfinite(latest) else now
        out = {}
        for name, col, raw_col, flag in (
            ("probe", _PROBE, _PROBE_RAW, 2),
            ("shoulder", _SHOULDER, _SHOULDER_RAW, 1),
        ):
            valid = ~np.isnan(x[:, col]) if len(t) else np.zeros(0, bool)
            value = revolution_average(t[valid], x[valid, col], t_ref, rpm) if valid.any() else math.nan
            if not len(t):
                state = ChannelState("stale" if math.isfinite(latest) else "no_data")
            elif stale:
                state = ChannelState("stale", latest)
            elif int(x[-1, _FLAGS]) & flag:
                state = ChannelState("open")
            else:
                run = self.runs[name]
                frozen = (
                    run.value is not None
                    and int(x[-1, raw_col]) == run.value
                    and latest - run.since >= self.config.frozen_after_s
                )
                state = ChannelState("frozen", run.since) if frozen else ChannelState("ok")
            out[name] = (value, state)
        return TemperatureReading(
            t_ref - 0.5 * self.clock.period,
            out["probe"][0],
            out["shoulder"][0],
            out["probe"][1],
            out["shoulder"][1],
            int(np.count_nonzero(t > t_ref - period)),
        )

    def samples(self, t0: float, t1: float) -> dict[str, np.ndarray]:
        """Raw buffered samples with host time in (t0, t1] (probe/shoulder NaN where open)."""
        t, x = self.buffer.window(t0, t1)
        return {
            "t_s": t,
            "probe_degC": x[:, _PROBE],
            "shoulder_degC": x[:, _SHOULDER],
            "flags": x[:, _FLAGS].astype(int),
            "angle_rad": x[:, _ANGLE],
        }
