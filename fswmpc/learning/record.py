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

from fswmpc.limits import toward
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
    pos = trace.column("position_mm")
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


#: Allowance (rpm, mm) of :func:`table_mismatch` for a log made with the recipe's table: the log's
#: rounding, plus 1 % of the table's range (added where it is used).
TABLE_TOL = (1.0, 0.005)


def record_from_log(path: str | Path, recipe, scenario=None, check_table: bool = False) -> WeldRecord:
    """A weld log as a record. Its scenario (closed loops, settling window) comes from the run
    manifest beside it (``fswmpc weld``), else from ``scenario`` (a ``fswmpc simulate --log``).
    ``check_table``: refuse a log whose logged feedforward is not the recipe's table
    (:func:`table_mismatch`), i.e. one welded with another recipe than the one given."""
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
    if check_table:
        off = table_mismatch(trace, recipe)
        ff = recipe.feedforward
        span = np.ptp(ff.rpm) if ff is not None else 0.0, np.ptp(ff.z_mm) if ff is not None else 0.0
        if off is not None and (off[0] > TABLE_TOL[0] + 0.01 * span[0] or off[1] > TABLE_TOL[1] + 0.01 * span[1]):
            raise LearningError(
                f"{path}: its feedforward (rpm_ff, z_ff_mm) lies up to {off[0]:.1f} rpm / {off[1]:.3f} mm from "
                f"the [feedforward] of {recipe.source} at the logged positions: this weld was made with another "
                "table; pass --recipe the recipe it was welded with (the one the last fswmpc learn wrote)"
            )
    return record_from_trace(trace, str(path))


def table_mismatch(trace: Trace, recipe) -> tuple[float, float] | None:
    """How far (rpm, mm) the feedforward a weld logged (``rpm_ff``, ``z_ff_mm``) lies from the
    recipe's ``[feedforward]`` read at the logged positions: 0 where the recipe's table is the one
    the weld was made with. The controllers move the feedforward at most at the rate limits (the
    integral and Smith laws) or apply it as it is (the MPC), so each period is compared with the
    nearer of the two. None for a log without these columns (written before they were logged).
    """
    if not all(c in trace for c in ("rpm_ff", "z_ff_mm", "position_mm")):
        return None
    sc, L, Ts = trace.scenario, recipe.limits, recipe.control_period_s
    ff = recipe.feedforward
    pos = np.asarray(trace["position_mm"], float)
    logged = (np.asarray(trace["rpm_ff"], float), np.asarray(trace["z_ff_mm"], float))
    ok = np.isfinite(pos) & np.isfinite(logged[0]) & np.isfinite(logged[1])
    if not ok.any():
        return None
    pos_ok = pos[ok]
    table = ff.along(pos_ok) if ff is not None else (np.zeros(len(pos_ok)), np.zeros(len(pos_ok)))
    out = []
    for closed, raw, got, step in zip(
        (sc.temperature_loop, sc.force_loop), table, logged, (L.rpm_rate * Ts, L.z_rate * Ts), strict=True
    ):
        raw = np.asarray(raw, float) if closed else np.zeros(len(pos_ok))
        ramp = np.empty_like(raw)
        last = 0.0
        for i, v in enumerate(raw):  # as Controller.ramped moves it, period by period
            last = ramp[i] = toward(last, v, step)
        got = got[ok]
        out.append(float(np.max(np.minimum(np.abs(got - raw), np.abs(got - ramp)))))
    return out[0], out[1]


def weld_error(rec: WeldRecord) -> float:
    """Normalised RMS error over the settled weld: sqrt(mean((e_T/10 degC)^2 + (e_F/250 N)^2)),
    closed loops only. The one number the stopping rule compares from weld to weld."""
    win = rec.t_s >= rec.settle_s
    e = rec.error[:, win] * rec.weights()[:, None]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=0))))
