"""Signals shared by scenarios, the simulator, the drivers and the metrics.

* :class:`Profile` -- a time function built from steps, linear segments and a
  sinusoid: set-point schedules, open-loop command programs and disturbances.
* :func:`revolution_average` -- the one decimation from sensor rate (333 Hz
  thermocouples, 2500 Hz force) to the control rate: the mean over exactly the
  last spindle revolution of the linearly joined samples. It cancels the
  ripple at the rotation frequency and its harmonics at the cost of half a
  revolution of delay, which the cell's delay budget accounts for.
* :func:`fit_sinusoid` -- amplitude and phase at a known frequency by least
  squares (with offset and drift), for phase-lag / magnitude-ratio metrics.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Sine:
    """amplitude * sin(2 pi f (t - start_s) + phase) on [start_s, stop_s)."""

    amplitude: float
    freq_hz: float
    phase_deg: float = 0.0
    start_s: float = 0.0
    stop_s: float = np.inf

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        on = (t >= self.start_s) & (t < self.stop_s)
        arg = 2 * np.pi * self.freq_hz * (t - self.start_s) + np.deg2rad(self.phase_deg)
        return np.where(on, self.amplitude * np.sin(arg), 0.0)


@dataclass(frozen=True)
class Profile:
    """A time function: ``points`` [(t_s, value)] held as steps or joined linearly, plus a sine.

    Before the first point the first value holds; after the last, the last.
    """

    points: tuple[tuple[float, float], ...] = ((0.0, 0.0),)
    linear: bool = False
    sine: Sine | None = None

    def __post_init__(self) -> None:
        if not self.points:
            raise ValueError("a profile needs at least one (t_s, value) point")
        tp = tuple(float(p[0]) for p in self.points)
        if any(b < a for a, b in zip(tp, tp[1:], strict=False)):
            raise ValueError(f"profile times must not decrease: {tp}")
        object.__setattr__(self, "_tp", np.array(tp))
        object.__setattr__(self, "_vp", np.array([float(p[1]) for p in self.points]))
        object.__setattr__(self, "_tl", tp)

    @classmethod
    def constant(cls, value: float) -> Profile:
        return cls(((0.0, float(value)),))

    @classmethod
    def steps(cls, *points: tuple[float, float]) -> Profile:
        return cls(tuple((float(t), float(v)) for t, v in points))

    @classmethod
    def ramp(cls, *points: tuple[float, float]) -> Profile:
        return cls(tuple((float(t), float(v)) for t, v in points), linear=True)

    def with_sine(self, sine: Sine) -> Profile:
        return Profile(self.points, self.linear, sine)

    def mapped(self, scale: float, about: float = 0.0, to: float = 0.0) -> Profile:
        """The profile with every value v as ``to + scale (v - about)`` (its sine's amplitude x scale).

        The identity map returns the profile itself, so a scenario mapped onto the process it was
        written for is the same object, value for value.
        """
        if scale == 1.0 and about == to:
            return self
        points = tuple((t, to + scale * (v - about)) for t, v in self.points)
        sine = None if self.sine is None else dataclasses.replace(self.sine, amplitude=scale * self.sine.amplitude)
        return Profile(points, self.linear, sine)

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, float)
        if self.linear:
            out = np.interp(t, self._tp, self._vp)
        else:
            idx = np.searchsorted(self._tp, t, side="right") - 1
            out = self._vp[np.maximum(idx, 0)]
        if self.sine is not None:
            out = out + self.sine(t)
        return out

    def value(self, t: float) -> float:
        """The profile at one instant (the controllers' per-step path, no arrays)."""
        tp = self._tl
        i = bisect.bisect_right(tp, t) - 1
        if i < 0:
            v = self.points[0][1]
        elif not self.linear or i == len(tp) - 1:
            v = self.points[i][1]
        else:
            (t0, v0), (t1, v1) = self.points[i], self.points[i + 1]
            v = v0 if t1 == t0 else v0 + (v1 - v0) * (t - t0) / (t1 - t0)
        if self.sine is not None:
            sn = self.sine
            if sn.start_s <= t < sn.stop_s:
                v += sn.amplitude * math.sin(2 * math.pi * sn.freq_hz * (t - sn.start_s) + math.radians(sn.phase_deg))
        return float(v)


def revolution_average(t: np.ndarray, x: np.ndarray, t_now: float, rpm: float) -> float:
    """Mean over exactly one spindle revolution (60/rpm s) ending at the newest sample at or before ``t_now``.

    The samples are joined linearly, so the window is one revolution long even
    when a revolution holds a fractional number of samples (333 Hz gives 7-12
    samples per revolution): the ripple at spindle frequency cancels to well
    below a thousandth of its amplitude instead of leaving up to one sample's
    share of it. The average lags by half a revolution plus the newest sample's
    age. Without a sample before the window the plain mean of the window's
    samples is used; with a single sample, that sample.
    """
    period = 60.0 / max(abs(rpm), 1e-6)
    hi = int(t.searchsorted(t_now, side="right"))
    if hi == 0:
        raise ValueError("no samples at or before t_now")
    t_end = float(t[hi - 1])
    t_lo = t_end - period
    lo = int(t.searchsorted(t_lo, side="right"))  # first sample inside the window
    if lo >= hi - 1:
        return float(x[hi - 1])
    if lo == 0:
        return float(np.add.reduce(x[lo:hi])) / (hi - lo)
    t0, t1 = t[lo - 1].item(), t[lo].item()
    x0, x1 = x[lo - 1].item(), x[lo].item()
    x_lo = x0 + (x1 - x0) * (t_lo - t0) / (t1 - t0)
    area = 0.5 * (x_lo + x1) * (t1 - t_lo)
    if hi - lo > 1:  # trapezoids between the samples inside the window
        ts, xs = t[lo:hi], x[lo:hi]
        area += 0.5 * float(np.dot(ts[1:] - ts[:-1], xs[1:] + xs[:-1]))
    return area / period


@dataclass(frozen=True)
class SineFit:
    amplitude: float
    phase_rad: float
    offset: float
    residual_rms: float


def fit_sinusoid(t: np.ndarray, x: np.ndarray, freq_hz: float) -> SineFit:
    """Least-squares a sin(wt) + b cos(wt) + c + d t; amplitude and phase of the sine."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    w = 2 * np.pi * freq_hz
    tc = t - t.mean()
    M = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t), tc])
    coef, *_ = np.linalg.lstsq(M, x, rcond=None)
    a, b, c, _ = coef
    resid = x - M @ coef
    return SineFit(float(np.hypot(a, b)), float(np.arctan2(b, a)), float(c), float(np.sqrt(np.mean(resid**2))))


def phase_lag_and_ratio(t: np.ndarray, ref: np.ndarray, out: np.ndarray, freq_hz: float) -> tuple[float, float]:
    """(phase lag in degrees, magnitude ratio) of ``out`` behind ``ref`` at ``freq_hz``."""
    fr = fit_sinusoid(t, ref, freq_hz)
    fo = fit_sinusoid(t, out, freq_hz)
    lag = np.rad2deg(fr.phase_rad - fo.phase_rad)
    lag = (lag + 180.0) % 360.0 - 180.0
    return float(lag), float(fo.amplitude / fr.amplitude)
