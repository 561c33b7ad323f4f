"""Actuator bounds and rate limits: the one limiter every controller and loop uses.

Controllers limit their own output (so that their anti-windup knows what was
applied); the closed loop applies the same limiter again as the last line of
defence before anything reaches the robot, and records when it had to act.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fswmpc.recipe import Limits

#: Relative and absolute slack for float round-off when checking a trace.
RATE_RTOL = 1e-9
ABS_TOL = 1e-9
#: Resolution of a trace read back from a weld log: times [s] and command values.
LOG_TIME_TOL_S = 2e-6
LOG_VALUE_TOL = 1e-4


@dataclass(frozen=True)
class LimitFlags:
    """Which limit shaped a command (True = that limit was active)."""

    rpm_bound: bool = False
    rpm_rate: bool = False
    z_bound: bool = False
    z_rate: bool = False

    @property
    def any(self) -> bool:
        return self.rpm_bound or self.rpm_rate or self.z_bound or self.z_rate


def toward(last: float, target: float, step: float) -> float:
    """``target``, or ``last`` moved towards it by at most ``step`` (a rate limit's worth).

    Written as a clamp of ``target`` to [last - step, last + step], not as ``last`` plus a
    clipped difference: a target within reach comes back exactly, as the limiter must give it.
    """
    return min(max(target, last - step), last + step)


def bounded(value: float, lo: float, hi: float) -> float:
    """``value`` clamped to [lo, hi] (a command's bounds)."""
    return min(max(value, lo), hi)


class CommandLimiter:
    """Clamp (rpm, z*) to the bounds and to rate * Ts from the previous command."""

    def __init__(self, limits: Limits, Ts: float):
        self.limits = limits
        self.Ts = Ts
        self.d_rpm = limits.rpm_rate * Ts
        self.d_z = limits.z_rate * Ts

    def clamp(
        self, rpm: float, z_mm: float, prev_rpm: float, prev_z_mm: float, dt_s: float | None = None
    ) -> tuple[float, float, LimitFlags]:
        """Bounds, and rates over ``min(Ts, dt_s)``: ``dt_s`` is the wall time since the previous
        command, so commands sent closer together than a period move proportionally less and the
        rate holds per wall second (never a burst)."""
        L = self.limits
        d_rpm, d_z = self.d_rpm, self.d_z
        if dt_s is not None and dt_s < self.Ts * (1.0 - 1e-9):  # (a period's round-off is a period)
            frac = max(dt_s, 0.0) / self.Ts
            d_rpm, d_z = d_rpm * frac, d_z * frac
        r_rate = toward(prev_rpm, rpm, d_rpm)
        z_rate = toward(prev_z_mm, z_mm, d_z)
        r = bounded(r_rate, L.rpm_min, L.rpm_max)
        z = bounded(z_rate, L.z_min_mm, L.z_max_mm)
        flags = LimitFlags(
            rpm_bound=r != r_rate,
            rpm_rate=r_rate != rpm,
            z_bound=z != z_rate,
            z_rate=z_rate != z_mm,
        )
        return r, z, flags

    def clamp_batch(
        self, rpm: np.ndarray, z_mm: np.ndarray, prev_rpm: np.ndarray, prev_z_mm: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`clamp` over a period for arrays of commands (the batched simulator's draws, one each):
        the same rate limit towards the target, then the same bounds, element by element."""
        L = self.limits
        r = np.clip(np.clip(rpm, prev_rpm - self.d_rpm, prev_rpm + self.d_rpm), L.rpm_min, L.rpm_max)
        z = np.clip(np.clip(z_mm, prev_z_mm - self.d_z, prev_z_mm + self.d_z), L.z_min_mm, L.z_max_mm)
        return r, z

    def clamp_position(self, rpm: float, z_mm: float) -> tuple[float, float]:
        """Bounds only (for a start value that has no predecessor)."""
        L = self.limits
        return bounded(rpm, L.rpm_min, L.rpm_max), bounded(z_mm, L.z_min_mm, L.z_max_mm)


def count_violations(
    rpm: np.ndarray, z_mm: np.ndarray, limits: Limits, Ts: float, t_s: np.ndarray | None = None
) -> int:
    """Commands outside the bounds, or steps faster than the rates, in a recorded trace.

    With ``t_s`` (the times the commands were sent, e.g. a live weld's wall times) a step
    may not exceed the rate times the real time between the two commands, nor a period's worth.
    """
    rpm = np.asarray(rpm, float)
    z = np.asarray(z_mm, float)
    bad = (rpm < limits.rpm_min - ABS_TOL) | (rpm > limits.rpm_max + ABS_TOL)
    bad |= (z < limits.z_min_mm - ABS_TOL) | (z > limits.z_max_mm + ABS_TOL)
    n = int(np.count_nonzero(bad))
    if len(rpm) > 1:
        dr = np.abs(np.diff(rpm))
        dz = np.abs(np.diff(z))
        if t_s is None:
            dt, tol = np.full(len(dr), Ts), ABS_TOL
        else:  # a logged trace: times to 1 us, commands to 1e-4 rpm / 1e-6 mm (fswmpc.runtime.log)
            dt, tol = np.minimum(np.diff(np.asarray(t_s, float)) + LOG_TIME_TOL_S, Ts), LOG_VALUE_TOL
        fast = dr > limits.rpm_rate * dt * (1 + RATE_RTOL) + tol
        fast |= dz > limits.z_rate * dt * (1 + RATE_RTOL) + tol
        n += int(np.count_nonzero(fast))
    return n


def count_limit_hits(rpm: np.ndarray, z_mm: np.ndarray, limits: Limits, Ts: float, rtol: float = 1e-6) -> int:
    """Control cycles whose command sat on a bound or moved at a rate limit."""
    rpm = np.asarray(rpm, float)
    z = np.asarray(z_mm, float)
    span_r = limits.rpm_max - limits.rpm_min
    span_z = limits.z_max_mm - limits.z_min_mm
    hit = (np.abs(rpm - limits.rpm_min) <= rtol * span_r) | (np.abs(rpm - limits.rpm_max) <= rtol * span_r)
    hit |= (np.abs(z - limits.z_min_mm) <= rtol * span_z) | (np.abs(z - limits.z_max_mm) <= rtol * span_z)
    if len(rpm) > 1:
        dr = np.abs(np.diff(rpm, prepend=rpm[0]))
        dz = np.abs(np.diff(z, prepend=z[0]))
        hit |= dr >= limits.rpm_rate * Ts * (1 - 1e-6)
        hit |= dz >= limits.z_rate * Ts * (1 - 1e-6)
    return int(np.count_nonzero(hit))


@dataclass(frozen=True)
class Ramp:
    """A value moving from ``start`` to ``target`` at ``rate`` per second from ``t0_s``.

    The one description of the exit sequence's motions (retract, spindle
    ramp-down), used by the robot program of the virtual cell and by the
    simulated cell alike, so both move exactly as the protocol says.
    """

    t0_s: float
    start: float
    target: float
    rate: float  # per second, > 0

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"ramp rate must be > 0, got {self.rate!r}")

    @property
    def duration_s(self) -> float:
        return abs(self.target - self.start) / self.rate

    def value(self, t_s: float) -> float:
        step = self.rate * max(t_s - self.t0_s, 0.0)
        if self.target >= self.start:
            return min(self.start + step, self.target)
        return max(self.start - step, self.target)

    def done(self, t_s: float) -> bool:
        return t_s >= self.t0_s + self.duration_s
