"""Step segments: the windows of each log that enter the criterion.

A segment is a window of one log. By default one segment per step (or group
of steps less than ``MIN_PLATEAU_S`` apart), starting ``PRE_S`` before it;
they can also be given as (t0, t1) windows. Each log is simulated
continuously from the start of its first segment, where the cell must be at
rest; per-segment output offsets are projected out of the criterion, so slow
drift between steps costs nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fswmpc.identification.params import MIN_PLATEAU_S, PRE_S, IdentificationError
from fswmpc.logformat import WeldLog


@dataclass(frozen=True)
class StepEvent:
    """A change of one logged command: samples [k0, k1) moved it by ``size`` (rpm or mm)."""

    log: int
    input: str
    k0: int
    k1: int
    t_s: float
    size: float


@dataclass(frozen=True)
class Segment:
    """Samples [k0, k1) of log ``log`` entering the fit, and what steps in it."""

    log: int
    k0: int
    k1: int
    t0_s: float
    t1_s: float
    steps: tuple[StepEvent, ...] = ()

    def as_dict(self) -> dict:
        return {
            "log": self.log,
            "t0_s": self.t0_s,
            "t1_s": self.t1_s,
            "steps": [{"input": e.input, "t_s": e.t_s, "size": e.size} for e in self.steps],
        }


def find_events(u: np.ndarray, t: np.ndarray, name: str, log: int = 0, gap: int = 2) -> list[StepEvent]:
    """Changes of command ``u``; changes at most ``gap`` samples apart form one event (a ramp)."""
    u = np.asarray(u, float)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(u))))
    moving = np.flatnonzero(np.abs(np.diff(u)) > tol) + 1
    events: list[StepEvent] = []
    if len(moving) == 0:
        return events
    start = prev = int(moving[0])
    for k in [*moving[1:].tolist(), None]:
        if k is not None and k - prev <= gap:
            prev = k
            continue
        events.append(StepEvent(log, name, start, prev + 1, float(t[start]), float(u[prev] - u[start - 1])))
        if k is not None:
            start = prev = k
    return events


def noise_std(y: np.ndarray) -> float:
    """Robust noise estimate of a sampled signal: MAD of first differences / sqrt 2."""
    d = np.diff(np.asarray(y, float))
    if len(d) == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def auto_segments(events: list[StepEvent], log: WeldLog, log_index: int) -> list[Segment]:
    """One segment per step, or group of steps closer than MIN_PLATEAU_S, from PRE_S before it."""
    Ts = log.period_s
    n = len(log)
    events = sorted(events, key=lambda e: e.k0)
    groups: list[list[StepEvent]] = []
    plateau = int(round(MIN_PLATEAU_S / Ts))
    for e in events:
        if groups and e.k0 - max(g.k1 for g in groups[-1]) < plateau:
            groups[-1].append(e)
        else:
            groups.append([e])
    pre = int(round(PRE_S / Ts))
    starts = []
    for i, g in enumerate(groups):
        k0 = g[0].k0 - pre
        if i:
            k0 = max(
                k0,
                max(e.k1 for e in groups[i - 1]) + (g[0].k0 - max(e.k1 for e in groups[i - 1])) // 2,
            )
        starts.append(max(k0, 0))
    segs = []
    for i, g in enumerate(groups):
        k0, k1 = starts[i], starts[i + 1] if i + 1 < len(groups) else n
        segs.append(Segment(log_index, k0, k1, float(log.t_s[k0]), float(log.t_s[k1 - 1]), tuple(g)))
    return segs


def given_segments(
    windows: list[tuple[float, float]], events: list[StepEvent], log: WeldLog, log_index: int
) -> list[Segment]:
    """Segments from (t0, t1) windows [s] of ``log``."""
    segs = []
    for t0, t1 in sorted(windows):
        if not t1 > t0:
            raise IdentificationError(f"{log.source}: segment {t0:g}:{t1:g}: the end must be after the start")
        if t1 < log.t_s[0] or t0 > log.t_s[-1]:
            raise IdentificationError(
                f"{log.source}: segment {t0:g}:{t1:g} lies outside the log ({log.t_s[0]:g} .. {log.t_s[-1]:g} s)"
            )
        k0 = int(np.searchsorted(log.t_s, t0, side="left"))
        k1 = int(np.searchsorted(log.t_s, t1, side="right"))
        if segs and k0 < segs[-1].k1:
            raise IdentificationError(f"{log.source}: segment {t0:g}:{t1:g} overlaps the previous one")
        if k1 - k0 < 3:
            raise IdentificationError(f"{log.source}: segment {t0:g}:{t1:g} holds fewer than 3 samples")
        steps = tuple(e for e in events if k0 <= e.k0 < k1)
        segs.append(Segment(log_index, k0, k1, float(log.t_s[k0]), float(log.t_s[k1 - 1]), steps))
    return segs
