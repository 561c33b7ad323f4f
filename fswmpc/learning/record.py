"""What one weld leaves for learning, and the one error measure of a weld.

A :class:`WeldRecord` holds, per control period, the time, the position along the seam, the
errors (set-point minus measurement) and the whole commands sent (feedforward included), with the
loops that were closed and the settling window. It is made from a simulation's or a weld log's
:class:`~fswmpc.trace.Trace`; a log without a ``position_mm`` column (written before positions
were logged) gets them from the scenario's travel speed.

:func:`records_from_logs` is what ``fswmpc learn`` learns from, and refuses (:class:`LearningError`,
naming the log, why, and what to give instead) every log that would teach the table something
other than the part: a weld that did not complete (aborted, interrupted, or cut short with no end
row), a weld made with another recipe than the one learned (the recipe kept in its run manifest;
without a manifest, its set-points and, for the newest, its feedforward), a log given twice (the
same file, or the same content), a weld that ends within its settling window. Periods the
supervisor held (a reading unusable) add no error. See docs/learning.md.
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


#: Columns a live weld log needs for learning (besides ``T_degC`` or ``T_probe_degC``).
_READ_COLUMNS = (*LOG_COLUMNS, "action", "event")
#: Recipe sections a weld of the learned recipe must share with it (every one but [feedforward]).
_ANY_TABLE = ("feedforward",)
#: Allowance of :func:`setpoint_mismatch` (degC, N): the log's 10 significant digits.
SETPOINT_TOL = (0.01, 0.1)


def _refuse(path: Path, problem: str) -> LearningError:
    return LearningError(f"{path}: {problem}")


def _completed(path: Path, log) -> None:
    """LearningError unless the log's end row says the weld completed."""
    end = log.end
    again = "learning needs a completed weld: weld the part again and learn from that log"
    if end is None:
        cut = "; its last row is incomplete" if log.cut else ""
        raise _refuse(path, f"no end row: the weld was cut short (a crash or kill -9){cut}; {again}")
    event = (end.get("event") or "").strip()
    status, _, why = event.partition(":")
    if status != "completed":
        what = f"the weld {status or 'ended without a status'}" + (f" ({why.strip()})" if why.strip() else "")
        raise _refuse(
            path,
            f"{what}; its errors are those of what stopped it, not of the part, and the periods after it are "
            f"missing; {again} (an aborted or interrupted weld teaches the table nothing)",
        )


def recipe_differences(welded, recipe, with_table: bool) -> list[str]:
    """The sections (``[model]``, ...) in which the recipe a weld was made with differs from ``recipe``;
    [feedforward] only ``with_table`` (earlier welds of a series had earlier tables)."""
    a, b = welded.raw, recipe.raw
    skip = () if with_table else _ANY_TABLE
    return [f"[{k}]" for k in sorted({*a, *b} - set(skip)) if a.get(k) != b.get(k)]


def setpoint_mismatch(trace: Trace) -> tuple[str, float, float] | None:
    """The first set-point the log holds that its scenario does not: (column, t_s, logged), or None."""
    sc = trace.scenario
    t = np.asarray(trace["t_s"], float)
    for column, profile, tol in (("T_ref_degC", sc.T_ref, SETPOINT_TOL[0]), ("F_ref_N", sc.F_ref, SETPOINT_TOL[1])):
        logged = np.asarray(trace[column], float)
        expected = np.array([profile(x) for x in t])
        off = np.flatnonzero(np.isfinite(logged) & (np.abs(logged - expected) > tol + 1e-9 * np.abs(expected)))
        if len(off):
            k = int(off[0])
            return column, float(t[k]), float(logged[k])
    return None


def _manifest_scenario(path: Path, recipe, check_table: bool):
    """The scenario of the run manifest beside the log, refused unless it completed with ``recipe``."""
    from fswmpc.logformat import read_run_manifest

    run = read_run_manifest(path)
    if run.status not in (None, "completed"):
        raise _refuse(
            path,
            f"its run manifest says the weld {run.status} ({run.data.get('reason', '')}); "
            "learning needs a completed weld",
        )
    diff = recipe_differences(run.recipe, recipe, with_table=check_table)
    if diff:
        newest = " (the newest weld must have the very table learned)" if diff == ["[feedforward]"] else ""
        raise _refuse(
            path,
            f"welded with {run.data['recipe']['path']} (as its run manifest keeps it), whose "
            f"{', '.join(diff)} differ{'s' if len(diff) == 1 else ''} from {recipe.source}{newest}: "
            "the table would be learned against another recipe; pass --recipe the recipe it was welded "
            "with (the one the last fswmpc learn wrote), or weld again with this one",
        )
    return run.scenario


def _checked_trace(path: Path, log, scenario, recipe) -> Trace:
    """The log's periods as a trace, refused if a column is missing, it is too short or its set-points differ."""
    from fswmpc.logformat import has_run_manifest

    trace = Trace.from_rows(log.periods, scenario, recipe)
    missing = [c for c in LOG_COLUMNS if c not in trace or not np.isfinite(trace[c]).any()]
    if "T_degC" not in trace and "T_probe_degC" not in trace:
        missing.append("T_degC")
    if missing:
        raise _refuse(
            path,
            f"column {missing[0]} missing or empty; learning needs {', '.join(LOG_COLUMNS)} and T_degC "
            "(logs of fswmpc weld and fswmpc simulate --log have them)",
        )
    if trace.n < 10:
        raise _refuse(path, f"{trace.n} control periods; too short to learn from")
    if not np.any(np.asarray(trace["t_s"]) >= scenario.settle_s):
        raise _refuse(
            path,
            f"the weld ends within its settling window ({scenario.settle_s:g} s): no error to learn from; "
            "learn from a longer weld",
        )
    off = setpoint_mismatch(trace)
    if off is not None:
        column, t, logged = off
        src = "its run manifest's scenario" if has_run_manifest(path) else f"--scenario {scenario.name}"
        raise _refuse(
            path,
            f"its set-point {column} is {logged:g} at t_s = {t:g} s, not that of {src} with {recipe.source}: "
            "it was welded with another part program or recipe; give the --scenario and --recipe it was "
            "welded with",
        )
    return trace


def _check_table(path: Path, trace: Trace, recipe) -> None:
    """LearningError if the feedforward the weld logged is not the recipe's table (another table welded it)."""
    off = table_mismatch(trace, recipe)
    ff = recipe.feedforward
    span = np.ptp(ff.rpm) if ff is not None else 0.0, np.ptp(ff.z_mm) if ff is not None else 0.0
    if off is not None and (off[0] > TABLE_TOL[0] + 0.01 * span[0] or off[1] > TABLE_TOL[1] + 0.01 * span[1]):
        raise _refuse(
            path,
            f"its feedforward (rpm_ff, z_ff_mm) lies up to {off[0]:.1f} rpm / {off[1]:.3f} mm from "
            f"the [feedforward] of {recipe.source} at the logged positions: this weld was made with another "
            "table; pass --recipe the recipe it was welded with (the one the last fswmpc learn wrote)",
        )


def record_from_log(path: str | Path, recipe, scenario=None, check_table: bool = False, log=None) -> WeldRecord:
    """A weld log as a record, refused (LearningError) if it cannot teach the table the part.

    Its scenario (closed loops, settling window) comes from the run manifest beside it
    (``fswmpc weld``), else from ``scenario`` (a ``fswmpc simulate --log``). The weld must have
    completed; its manifest's recipe must be ``recipe`` but for the [feedforward], and with
    ``check_table`` (the newest weld of a series) its [feedforward] too; without a manifest its
    set-points must be the scenario's and, with ``check_table``, its logged feedforward the
    recipe's table (:func:`table_mismatch`). ``log``: the log already read (:func:`read_weld_log`).
    A log or manifest that is not one is a :class:`~fswmpc.logformat.LogFormatError`.
    """
    from fswmpc.logformat import has_run_manifest, read_weld_log

    path = Path(path)
    log = log if log is not None else read_weld_log(path, _READ_COLUMNS)
    _completed(path, log)
    if has_run_manifest(path):
        scenario = _manifest_scenario(path, recipe, check_table)
    elif scenario is None:
        raise _refuse(path, "no run manifest beside the log; say which scenario it welded (--scenario)")
    trace = _checked_trace(path, log, scenario, recipe)
    columns = dict(trace)
    if "T_degC" not in columns:
        columns["T_degC"] = columns["T_probe_degC"]
    held = np.array([r.get("action") == "hold" for r in log.periods])
    if held.any():  # the supervisor held the command: the reading was unusable, it adds no error
        columns["T_degC"] = np.where(held, np.nan, columns["T_degC"])
        columns["F_N"] = np.where(held, np.nan, columns["F_N"])
    trace = Trace(columns, scenario, recipe)
    if check_table:
        _check_table(path, trace, recipe)
    return record_from_trace(trace, str(path))


def records_from_logs(paths: list[str | Path], recipe, scenario=None) -> list[WeldRecord]:
    """The records of ``paths`` (oldest first; the newest welded with ``recipe``), each log once.

    A log given twice -- the same file by its resolved path, or another file with the same
    content -- is refused before anything is learned: each weld counts once. Every log is
    checked by :func:`record_from_log` (the newest with its table).
    """
    from fswmpc.logformat import read_weld_log

    seen: dict[Path, str] = {}
    for p in paths:
        real = Path(p).resolve()
        if real in seen:
            same = "the same file as" if seen[real] != str(p) else "given again after"
            raise _refuse(
                Path(p),
                f"{same} {seen[real]} ({sum(Path(q).resolve() == real for q in paths)} times in all); "
                "each weld counts once: give each log once",
            )
        seen[real] = str(p)
    logs, digests = [], {}
    for p in paths:
        log = read_weld_log(p, _READ_COLUMNS)
        if log.sha256 in digests:
            raise _refuse(
                Path(p),
                f"the same content as {digests[log.sha256]} (a copy of one log); each weld counts once: "
                "give each log once",
            )
        digests[log.sha256] = str(p)
        logs.append(log)
    last = len(paths) - 1
    return [
        record_from_log(p, recipe, scenario, check_table=i == last, log=lg)
        for i, (p, lg) in enumerate(zip(paths, logs, strict=True))
    ]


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
