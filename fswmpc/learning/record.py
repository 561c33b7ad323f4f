"""What one weld leaves for learning, and the one error measure of a weld.

A :class:`WeldRecord` holds, per control period, the time, the position along the seam, the
errors (set-point minus measurement) and the whole commands sent (feedforward included), with the
loops that were closed and the settling window. It is made from a simulation's or a weld log's
:class:`~fswmpc.trace.Trace`; a log without a ``position_mm`` column (written before positions
were logged) gets them from the scenario's travel speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fswmpc.metrics import F_BAND_N, T_BAND_DEGC
from fswmpc.trace import Trace

#: Error scales of the learning (the paper's tolerance bands): an error of one band weighs 1.
BANDS = np.array([T_BAND_DEGC, F_BAND_N])


@dataclass(frozen=True, eq=False)
class WeldRecord:
    """One weld's control periods: (2, N) arrays ordered (temperature / w*, force / z*)."""

    t_s: np.ndarray
    position_mm: np.ndarray
    error: np.ndarray  # (T* - T degC, F* - F N)
    command: np.ndarray  # (w* rpm, z* mm) sent, feedforward included
    closed: tuple[bool, bool]  # temperature loop, force loop
    settle_s: float
    source: str = ""

    @property
    def n(self) -> int:
        return len(self.t_s)

    def weights(self) -> np.ndarray:
        """Per-output weight: 1 / band for a closed loop, 0 for an open one."""
        return np.where(self.closed, 1.0 / BANDS, 0.0)


def record_from_trace(trace: Trace, source: str = "") -> WeldRecord:
    """The learning's view of a run (its scenario says which loops were closed)."""
    sc = trace.scenario
    t = np.asarray(trace["t_s"], float)
    pos = np.asarray(trace["position_mm"], float) if "position_mm" in trace else np.full(len(t), np.nan)
    nominal = sc.travel_mm_min / 60.0 * t
    pos = np.where(np.isfinite(pos), pos, nominal)
    err = np.vstack([trace["T_ref_degC"] - trace["T_degC"], trace["F_ref_N"] - trace["F_N"]])
    cmd = np.vstack([trace["rpm_cmd"], trace["z_cmd_mm"]])
    ok = np.all(np.isfinite(err), axis=0) & np.all(np.isfinite(cmd), axis=0)
    if not ok.all():  # periods without a usable reading (held): the learning skips them
        err = np.where(np.isfinite(err), err, 0.0)
    return WeldRecord(t, pos, err, cmd, (sc.temperature_loop, sc.force_loop), sc.settle_s, source)


def weld_error(rec: WeldRecord) -> float:
    """Normalised RMS error over the settled weld: sqrt(mean((e_T/10 degC)^2 + (e_F/250 N)^2)),
    closed loops only. The one number the stopping rule compares from weld to weld."""
    win = rec.t_s >= rec.settle_s
    e = rec.error[:, win] * rec.weights()[:, None]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=0))))
