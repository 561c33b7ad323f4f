"""Conditioning a cell's log into the rows the fit uses: revolution averages, decimation.

A log whose rows already hold revolution averages (fswmpc's own logs: every
column on every row, one rate, fewer than ``RAW_SAMPLES_PER_REV`` samples per
spindle revolution) is used row by row. Any other log is conditioned here:

* **Rows** every 1 / ``FIT_RATE_HZ`` s on the log's clock, from the first
  instant every stream has a revolution of history to the last sample of the
  shorter measured stream (commands hold to the end of the log).
* **Measurements** sampled at ``RAW_SAMPLES_PER_REV`` or more per revolution
  are averaged over exactly one revolution ending at the newest sample at or
  before the row (:func:`fswmpc.signals.revolution_average`, the average the
  live controller uses), with the spindle speed ``rpm_actual`` when the log
  has it, else the logged ``rpm_cmd``: the ripple at spindle frequency cancels
  instead of counting as noise. Slower measured streams are taken as averages
  already and interpolated linearly to the rows.
* **Commands** (held from each sample to the next, as logged) become their
  mean over each row's period [t_k, t_k+1): a command change between rows
  keeps its timing on average, so the fitted delays are not biased by the
  row grid.

The model's revolution window is one revolution at the median speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fswmpc.identification.logs import COMMANDS, CellLog, Stream, read_cell_log
from fswmpc.identification.params import FLAT_S
from fswmpc.logformat import PERIOD_RTOL, LogFormatError, WeldLog
from fswmpc.signals import revolution_average

#: Rows per second of the fit for logs conditioned here (20 ms rows: the 40 ms tau_T is seen).
FIT_RATE_HZ = 50.0
#: A measured stream with at least this many samples per revolution is raw: averaged here.
RAW_SAMPLES_PER_REV = 4.0
#: A measured stream's gap longer than this many of its periods (and a revolution) is an error.
GAP_PERIODS = 5.0
MEASURED_ROWS = ("T_probe_degC", "T_shoulder_degC", "F_N")


@dataclass(frozen=True)
class FlatRun:
    """A measured stream holding one exact value (stuck or saturated sensor)."""

    column: str
    value: float
    t0_s: float
    t1_s: float
    lines: tuple[int, int] | None = None

    def where(self) -> str:
        return f" (lines {self.lines[0]}-{self.lines[1]})" if self.lines else ""


@dataclass(frozen=True, eq=False)
class ConditionedLog:
    """A log as the fit uses it: rows at one rate, revolution averages, and how they were made.

    ``averaged``: the columns fswmpc revolution-averaged (empty for a log of
    averages). ``skipped``: rows skipped on reading, by reason, and samples
    outside the conditioned span. ``sample_times``: each measured stream's own
    sample times (for the samples-per-step check).
    """

    log: WeldLog
    window_s: float
    averaged: tuple[str, ...] = ()
    rates_hz: dict[str, float] = field(default_factory=dict)
    rows_read: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    flat: tuple[FlatRun, ...] = ()
    sample_times: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def source(self) -> str:
        return self.log.source

    def as_dict(self) -> dict:
        return {
            "source": self.source,
            "rows_read": self.rows_read,
            "rows_fitted_from": len(self.log),
            "row_period_s": self.log.period_s,
            "revolution_averaged_here": list(self.averaged),
            "window_s": self.window_s,
            "stream_rates_hz": self.rates_hz,
            "skipped": self.skipped,
        }


def load_log(arg: str | Path) -> ConditionedLog:
    """Read and condition one log: a file, or ``A.csv+B.csv+...`` (one stream or more per file)."""
    path = Path(arg)
    parts = [path] if path.exists() or "+" not in str(arg) else [Path(p) for p in str(arg).split("+")]
    return condition(read_cell_log(parts))


def as_conditioned(log: WeldLog) -> ConditionedLog:
    """A log of revolution averages (fswmpc's own) used row by row."""
    rpm = float(np.median(log.rpm_cmd))
    measured = {"T_probe_degC": log.T_probe_degC, "F_N": log.F_N}
    if log.T_shoulder_degC is not None:
        measured["T_shoulder_degC"] = log.T_shoulder_degC
    flat = tuple(r for c, v in measured.items() for r in flat_runs(c, log.t_s, v))
    return ConditionedLog(
        log=log,
        window_s=60.0 / rpm,
        rates_hz={c: 1.0 / log.period_s for c in ("rpm_cmd", "z_cmd_mm", *measured)},
        rows_read=len(log),
        flat=flat,
        sample_times=dict.fromkeys(measured, log.t_s),
    )


def condition(cell: CellLog, fit_rate_hz: float = FIT_RATE_HZ) -> ConditionedLog:
    """The rows the fit uses, from every stream of ``cell`` (see the module docstring)."""
    s = cell.streams
    rpm_src = s.get("rpm_actual") or s["rpm_cmd"]
    rpm_med = float(np.median(rpm_src.values))
    if not rpm_med > 0:
        raise LogFormatError(cell.source, f"column {rpm_src.column}", "the spindle speed must be > 0 rpm")
    rev_hz = rpm_med / 60.0
    measured = {c: s[c] for c in MEASURED_ROWS if c in s}
    raw = {c: st.rate_hz >= RAW_SAMPLES_PER_REV * rev_hz for c, st in measured.items()}
    rates = {c: st.rate_hz for c, st in s.items()}
    flat = tuple(r for c, st in measured.items() for r in flat_runs(c, st.t_s, st.values, st.lines))
    times = {c: st.t_s for c, st in measured.items()}
    skipped = {k: v for k, v in cell.skipped.items() if v}
    if not any(raw.values()) and _row_form(cell):
        t = s["rpm_cmd"].t_s
        shoulder = s.get("T_shoulder_degC")
        log = WeldLog(
            cell.source,
            t,
            s["rpm_cmd"].values,
            s["z_cmd_mm"].values,
            s["T_probe_degC"].values,
            s["F_N"].values,
            None if shoulder is None else _on_rows(shoulder, t),
        )
        return ConditionedLog(log, 60.0 / rpm_med, (), rates, cell.rows, skipped, flat, times)
    h = 1.0 / fit_rate_hz
    w_max = 60.0 / float(np.min(rpm_src.values[rpm_src.values > 0], initial=rpm_med))
    required = [s[c] for c in ("rpm_cmd", "z_cmd_mm", "T_probe_degC", "F_N")]
    t0 = max(float(st.t_s[0]) for st in required) + w_max
    t1 = min(float(s[c].t_s[-1]) for c in ("T_probe_degC", "F_N"))  # commands hold to the end
    if "rpm_actual" in s:
        t0, t1 = max(t0, float(s["rpm_actual"].t_s[0])), min(t1, float(s["rpm_actual"].t_s[-1]))
    t0 = np.ceil(t0 / h - 1e-9) * h
    n = int(np.floor((t1 - t0) / h + 1e-9)) + 1 if t1 > t0 else 0
    if n < 10:
        raise LogFormatError(
            cell.source,
            "t_s",
            f"the streams overlap for {max(t1 - t0, 0.0):.3g} s only; a log needs every stream over the same time",
        )
    grid = t0 + h * np.arange(n)
    for st in measured.values():
        _check_gaps(st, grid[0], grid[-1], 60.0 / rpm_med)
    if "rpm_actual" in s:
        rpm_rows = np.interp(grid, rpm_src.t_s, rpm_src.values)
    else:
        rpm_rows = _held(rpm_src, grid)
    rows: dict[str, np.ndarray] = {}
    for c, st in measured.items():
        if raw[c]:
            rows[c] = np.array(
                [
                    revolution_average(st.t_s, st.values, float(tk), float(r))
                    for tk, r in zip(grid, rpm_rows, strict=True)
                ]
            )
        else:
            rows[c] = np.interp(grid, st.t_s, st.values)
    cmds = {c: _mean_over_rows(s[c], grid, h) for c in COMMANDS}
    span = (grid[0] - w_max, grid[-1])
    outside = sum(int(np.sum((st.t_s < span[0]) | (st.t_s > span[1]))) for st in s.values())
    if outside:
        skipped["samples_outside_rows"] = outside
    log = WeldLog(
        cell.source,
        grid,
        cmds["rpm_cmd"],
        cmds["z_cmd_mm"],
        rows["T_probe_degC"],
        rows["F_N"],
        rows.get("T_shoulder_degC"),
    )
    averaged = tuple(c for c in measured if raw[c])
    return ConditionedLog(log, 60.0 / rpm_med, averaged, rates, cell.rows, skipped, flat, times)


def _row_form(cell: CellLog) -> bool:
    """Every required stream on every row, at one rate: a log of averages used as it is."""
    s = cell.streams
    t = s["rpm_cmd"].t_s
    for c in ("z_cmd_mm", "T_probe_degC", "F_N"):
        if len(s[c]) != len(t) or not np.array_equal(s[c].t_s, t):
            return False
    dt = np.diff(t)
    return bool(len(t) > 2 and np.all(np.abs(dt - np.median(dt)) <= PERIOD_RTOL * np.median(dt)))


def _on_rows(st: Stream, t: np.ndarray) -> np.ndarray:
    """A stream's values on the rows ``t`` (NaN where the row left it empty)."""
    out = np.full(len(t), np.nan)
    idx = np.searchsorted(t, st.t_s)
    out[idx] = st.values
    return out


def _held(st: Stream, t: np.ndarray) -> np.ndarray:
    """The stream's value in force at each time ``t`` (the last sample at or before it)."""
    k = np.searchsorted(st.t_s, t, side="right") - 1
    return st.values[np.clip(k, 0, None)]


def _mean_over_rows(st: Stream, grid: np.ndarray, h: float) -> np.ndarray:
    """Mean of the held command over each [t_k, t_k + h) (its integral, exactly)."""
    ts, v = st.t_s, st.values

    def integral(t: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, None)
        cum = np.concatenate([[0.0], np.cumsum(v[:-1] * np.diff(ts))])
        return cum[k] + v[k] * (t - ts[k])

    return (integral(grid + h) - integral(grid)) / h


def _check_gaps(st: Stream, t0: float, t1: float, rev_s: float) -> None:
    dt = np.diff(st.t_s)
    limit = max(GAP_PERIODS / max(st.rate_hz, 1e-9), 2.0 * rev_s)
    inside = (st.t_s[1:] > t0) & (st.t_s[:-1] < t1)
    bad = np.flatnonzero((dt > limit) & inside)
    if len(bad):
        k = int(bad[0])
        raise LogFormatError(
            st.source,
            f"column {st.column}, lines {int(st.lines[k])}-{int(st.lines[k + 1])}",
            f"no sample from t = {st.t_s[k]:g} to {st.t_s[k + 1]:g} s (a gap of {dt[k]:.3g} s, the "
            f"stream's period is {1 / st.rate_hz:.3g} s); split the log at the gap",
        )


def flat_runs(column: str, t: np.ndarray, v: np.ndarray, lines: np.ndarray | None = None) -> list[FlatRun]:
    """Runs of exactly one repeated value lasting FLAT_S or longer (and 5 samples or more)."""
    change = np.flatnonzero(np.diff(v) != 0)
    starts = np.concatenate([[0], change + 1])
    stops = np.concatenate([change, [len(v) - 1]])
    out = []
    for a, b in zip(starts, stops, strict=True):
        if b - a + 1 >= 5 and t[b] - t[a] >= FLAT_S:
            where = (int(lines[a]), int(lines[b])) if lines is not None else None
            out.append(FlatRun(column, float(v[a]), float(t[a]), float(t[b]), where))
    return out
