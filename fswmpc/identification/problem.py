"""The least-squares problem: each log's data and the weighted, offset-free residuals.

Outputs are weighted by their residual RMS (iterated by the fit); each
segment's output offsets are projected out, so slow drift between steps
costs nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fswmpc.identification.conditioning import ConditionedLog
from fswmpc.identification.params import PARAM_NAMES, params_of
from fswmpc.identification.response import simulate_response
from fswmpc.identification.segments import Segment
from fswmpc.identification.timing import CellTiming

N_PARAMS = len(PARAM_NAMES)


@dataclass
class LogData:
    """One log as the fit uses it: deviations from the start of its first segment.

    ``timing`` and ``phase`` (the robot's tick phase, in rows) are refined by
    the fit; everything else is fixed.
    """

    cond: ConditionedLog
    timing: CellTiming
    k_start: int
    w: np.ndarray
    z: np.ndarray
    yT: np.ndarray
    yF: np.ndarray
    segs: list[tuple[int, int]]  # [a, b) relative to k_start
    phase: int = 0
    segments: tuple[Segment, ...] = ()  # the same windows, with the steps in each

    @property
    def log(self):
        return self.cond.log

    @property
    def n_used(self) -> int:
        return sum(b - a for a, b in self.segs)


def demeaned(e: np.ndarray, segs: list[tuple[int, int]]) -> np.ndarray:
    """``e`` over the segments, each segment's mean removed."""
    return np.concatenate([e[a:b] - np.mean(e[a:b]) for a, b in segs])


class Problem:
    """Weighted residuals of all logs, per-segment offsets projected out."""

    def __init__(self, datas: list[LogData], sigma_T: float, sigma_F: float, fit_latency: bool = False):
        self.datas = datas
        self.sigma = [sigma_T, sigma_F]
        self.nfev = 0
        #: theta holds one more entry after the ten [model] parameters: the command latency [s]
        self.fit_latency = fit_latency

    def timing_of(self, theta: np.ndarray, d: LogData) -> CellTiming:
        """``d``'s timing at ``theta`` (its fitted latency, if the problem fits one)."""
        if self.fit_latency:
            return d.timing.with_hold(d.timing.hold, float(theta[N_PARAMS]))
        return d.timing

    def log_residuals(
        self, theta: np.ndarray, d: LogData, phase: int, timing: CellTiming | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        T, F = simulate_response(params_of(theta[:N_PARAMS]), d.w, d.z, timing or self.timing_of(theta, d), phase)
        return (
            demeaned(d.yT - T, d.segs) / self.sigma[0],
            demeaned(d.yF - F, d.segs) / self.sigma[1],
        )

    def log_cost(self, theta: np.ndarray, d: LogData, phase: int, timing: CellTiming | None = None) -> float:
        return sum(float(r @ r) for r in self.log_residuals(theta, d, phase, timing))

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        self.nfev += 1
        parts: list[np.ndarray] = []
        for d in self.datas:
            parts.extend(self.log_residuals(theta, d, d.phase))
        return np.concatenate(parts)

    def split(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weighted residual vector -> (T part, F part)."""
        rT, rF, i = [], [], 0
        for d in self.datas:
            n = d.n_used
            rT.append(r[i : i + n])
            rF.append(r[i + n : i + 2 * n])
            i += 2 * n
        return np.concatenate(rT), np.concatenate(rF)

    def segment_slices(self) -> list[slice]:
        """Where each (log, output, segment) block lies in the residual vector."""
        out, i = [], 0
        for d in self.datas:
            for _ in range(2):
                for a, b in d.segs:
                    out.append(slice(i, i + b - a))
                    i += b - a
        return out
