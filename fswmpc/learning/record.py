"""What one weld leaves for learning, and the one error measure of a weld.

A :class:`WeldRecord` holds, per control period, the time, the position along the seam, the
errors (set-point minus measurement) and the whole commands sent (feedforward included), with the
loops that were closed and the settling window. It is made from a simulation's or a weld log's
:class:`~fswmpc.trace.Trace`; a log without a ``position_mm`` column (written before positions
were logged) gets them from the scenario's travel speed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fswmpc.metrics import F_BAND_N, T_BAND_DEGC
from fswmpc.trace import Trace


class LearningError(ValueError):
    """The welds given cannot be learned from (the message says why and what to do)."""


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
    err = np.where(np.isfinite(err), err, 0.0)  # a period without a usable reading adds no error
    for row in cmd:  # a period without a command (none logged) held the previous one
        bad = ~np.isfinite(row)
        if bad.any():
            idx = np.maximum.accumulate(np.where(bad, 0, np.arange(len(row))))
            row[:] = row[idx]
    return WeldRecord(t, pos, err, cmd, (sc.temperature_loop, sc.force_loop), sc.settle_s, source)


#: Columns a weld log needs for learning (``T_degC``, the regulated temperature, or ``T_probe_degC``).
LOG_COLUMNS = ("t_s", "rpm_cmd", "z_cmd_mm", "T_ref_degC", "F_ref_N", "F_N")


def record_from_log(path: str | Path, recipe, scenario=None) -> WeldRecord:
    """A weld log as a record. Its scenario (closed loops, settling window) comes from the run
    manifest beside it (``fswmpc weld``), else from ``scenario`` (a ``fswmpc simulate --log``)."""
    from fswmpc.logformat import LogFormatError
    from fswmpc.runtime.manifest import ManifestError, manifest_path, read_manifest, scenario_of

    path = Path(path)
    if manifest_path(path).is_file():
        try:
            scenario = scenario_of(read_manifest(path), recipe)
        except (ManifestError, KeyError, ValueError) as exc:
            raise LearningError(f"{path}: its run manifest cannot be used ({exc})") from None
    elif scenario is None:
        raise LearningError(f"{path}: no run manifest beside the log; say which scenario it welded (--scenario)")
    try:
        trace = Trace.from_log(path, scenario, recipe)
    except (OSError, UnicodeDecodeError, LogFormatError) as exc:
        raise LearningError(f"{path}: cannot be read as a weld log ({exc})") from None
    missing = [c for c in LOG_COLUMNS if c not in trace or not np.isfinite(trace[c]).any()]
    if "T_degC" not in trace and "T_probe_degC" not in trace:
        missing.append("T_degC")
    if missing:
        raise LearningError(
            f"{path}: column {missing[0]} missing or empty; learning needs {', '.join(LOG_COLUMNS)} and T_degC "
            "(logs of fswmpc weld and fswmpc simulate --log have them)"
        )
    if trace.n < 10:
        raise LearningError(f"{path}: {trace.n} control periods; too short to learn from")
    if "T_degC" not in trace:
        trace = Trace({**trace, "T_degC": trace["T_probe_degC"]}, scenario, recipe)
    return record_from_trace(trace, str(path))


def weld_error(rec: WeldRecord) -> float:
    """Normalised RMS error over the settled weld: sqrt(mean((e_T/10 degC)^2 + (e_F/250 N)^2)),
    closed loops only. The one number the stopping rule compares from weld to weld."""
    win = rec.t_s >= rec.settle_s
    e = rec.error[:, win] * rec.weights()[:, None]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=0))))
