"""The weld log format (CSV): one row per control period.

Public column names (any order, extra columns ignored by readers, the
shoulder column optional): ``t_s``, ``rpm_cmd``, ``z_cmd_mm``,
``T_probe_degC``, ``T_shoulder_degC``, ``F_N``. fswmpc's own logs add the
set-points, the applied commands and the controller's status and terms.

A row holds the measurement taken at ``t_s`` (revolution averages: probe and
shoulder temperature in degC, axial force in N) and the command sent right
after it (spindle speed in rpm, vertical tool position z* in mm, absolute
values). Rows are sampled at one constant rate without gaps; lines starting
with ``#`` are comments. :func:`read_log` checks all of this and names the
file, the line and the column of anything it cannot use.
"""

from __future__ import annotations

import csv
import io
import math
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fswmpc.schema import brief, one_line, read_user_file

#: ``action`` values of the rows a live weld log adds after its control periods (fswmpc.runtime.log).
NON_PERIOD_ROWS = ("exit", "end")
REQUIRED_COLUMNS = ("t_s", "rpm_cmd", "z_cmd_mm", "T_probe_degC", "F_N")
OPTIONAL_COLUMNS = ("T_shoulder_degC",)
PUBLIC_COLUMNS = ("t_s", "rpm_cmd", "z_cmd_mm", "T_probe_degC", "T_shoulder_degC", "F_N")
EXTRA_COLUMNS = ("T_ref_degC", "F_ref_N", "rpm_applied", "z_applied_mm", "step_ms", "solve_ms")


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:.6g}"


class LogFormatError(ValueError):
    """A log file cannot be used; the message names the file, where, and the fix."""

    def __init__(self, source: str, where: str, problem: str):
        self.source = one_line(source)
        self.where = one_line(where)
        self.problem = one_line(problem)
        super().__init__(f"{self.source}: {self.where}: {self.problem}")


#: Largest log read [bytes]: an hour at 20 Hz is about 10 MB, 64 MiB several hours.
MAX_LOG_BYTES = 64 * 2**20
#: Fewest rows a log must have to be of any use.
MIN_ROWS = 10
#: Largest relative deviation of a sample interval from the log's period.
PERIOD_RTOL = 0.2


@dataclass(frozen=True, eq=False)
class WeldLog:
    """The public columns of one log, as float arrays (absolute units).

    ``T_shoulder_degC`` is None when the log has no shoulder column; it may
    hold NaN where a row left it blank.
    """

    source: str
    t_s: np.ndarray
    rpm_cmd: np.ndarray
    z_cmd_mm: np.ndarray
    T_probe_degC: np.ndarray
    F_N: np.ndarray
    T_shoulder_degC: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def period_s(self) -> float:
        """Sample period [s] (median interval)."""
        return float(np.median(np.diff(self.t_s)))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def temperature(self, channel: str = "probe") -> np.ndarray:
        """The probe or shoulder temperature column [degC]."""
        if channel == "probe":
            return self.T_probe_degC
        if channel != "shoulder":
            raise ValueError(f"temperature channel must be 'probe' or 'shoulder', got {channel!r}")
        if self.T_shoulder_degC is None:
            raise LogFormatError(self.source, "column T_shoulder_degC", "missing; use the probe temperature instead")
        bad = np.flatnonzero(~np.isfinite(self.T_shoulder_degC))
        if len(bad):
            raise LogFormatError(
                self.source,
                f"column T_shoulder_degC at t_s = {self.t_s[bad[0]]:g}",
                f"{len(bad)} blank or non-numeric values; use the probe temperature or fill them",
            )
        return self.T_shoulder_degC


def read_log(path: str | Path) -> WeldLog:
    """Read and validate a weld / step-test log (see the module docstring).

    Binary, oversized (over ``MAX_LOG_BYTES``) or unreadable files, and fields
    over the CSV field limit, are reported with the file (and line) like any
    other problem of the log.
    """
    path = Path(path)
    source = str(path)
    reader = csv.reader(io.StringIO(read_user_file(path, "CSV", MAX_LOG_BYTES, error=LogFormatError), newline=""))
    header_line, names = 0, []
    action_col: int | None = None
    wanted: list[str] = []
    index: dict[str, int] = {}
    lines = array("q")  # line number of each data row
    data: dict[str, array] = {}
    first_error: LogFormatError | None = None  # reported after the row count, like a short log
    try:
        for row in reader:
            if not row or row[0].lstrip().startswith("#"):
                continue
            line = reader.line_num
            if not header_line:
                header_line, names = line, [h.strip() for h in row]
                wanted, index = _check_header(source, header_line, names)
                data = {c: array("d") for c in wanted}
                action_col = names.index("action") if "action" in names else None
                continue
            if action_col is not None and action_col < len(row) and row[action_col].strip() in NON_PERIOD_ROWS:
                continue  # a live weld's exit-sequence and end rows: not control periods
            lines.append(line)
            if first_error is not None:
                continue
            if len(row) != len(names):
                first_error = LogFormatError(
                    source,
                    f"line {line}",
                    f"{len(row)} fields but the header has {len(names)}; every row needs all columns",
                )
                continue
            for c in wanted:
                text = row[index[c]].strip()
                optional = c in OPTIONAL_COLUMNS
                try:
                    value = float(text) if text or not optional else math.nan
                except ValueError:
                    value = None
                if value is None or (not optional and not math.isfinite(value)):
                    first_error = LogFormatError(
                        source,
                        f"line {line}, column {c}",
                        f"{brief(text)} is not a finite number; every row needs a value here",
                    )
                    break
                data[c].append(value)
    except csv.Error as exc:
        if "field larger" in str(exc):
            limit_kb = csv.field_size_limit() // 1024
            problem = f"a field is longer than {limit_kb} kB (the CSV field limit); not a weld log?"
        else:
            problem = f"not readable as CSV ({exc})"
        raise LogFormatError(source, f"line {max(reader.line_num, 1)}", problem) from None
    if not header_line:
        raise LogFormatError(source, "header", f"empty file; expected a CSV header with {', '.join(PUBLIC_COLUMNS)}")
    if len(lines) < MIN_ROWS:
        raise LogFormatError(source, "rows", f"only {len(lines)} data rows; a log needs at least {MIN_ROWS}")
    if first_error is not None:
        raise first_error
    cols = {c: np.frombuffer(data[c], dtype=float).copy() for c in wanted}
    t = cols["t_s"]
    dt = np.diff(t)
    if np.any(dt <= 0):
        j = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise LogFormatError(
            source,
            f"line {lines[j]}, column t_s",
            f"{t[j]:g} does not increase (previous {t[j - 1]:g}); sort the log by time",
        )
    period = float(np.median(dt))
    off = np.flatnonzero(np.abs(dt - period) > PERIOD_RTOL * period)
    if len(off):
        j = int(off[0]) + 1
        raise LogFormatError(
            source,
            f"line {lines[j]}, column t_s",
            f"interval {dt[j - 1]:g} s from the previous row, but the period is {period:g} s; "
            "logs must be sampled at one rate without gaps (split the log at the gap)",
        )
    return WeldLog(
        source=source,
        t_s=t,
        rpm_cmd=cols["rpm_cmd"],
        z_cmd_mm=cols["z_cmd_mm"],
        T_probe_degC=cols["T_probe_degC"],
        F_N=cols["F_N"],
        T_shoulder_degC=cols.get("T_shoulder_degC"),
    )


def _check_header(source: str, line: int, names: list[str]) -> tuple[list[str], dict[str, int]]:
    """The public columns present and their indices; LogFormatError for a duplicate or missing one."""
    seen: set[str] = set()
    for name in names:
        if name in seen and name in PUBLIC_COLUMNS:
            raise LogFormatError(source, f"header (line {line})", f"column {name} appears twice")
        seen.add(name)
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        found = ", ".join(brief(n, 30) if len(n) > 30 else n for n in names[:20]) or "nothing"
        raise LogFormatError(
            source,
            f"header (line {line})",
            f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
            f"required: {', '.join(REQUIRED_COLUMNS)} (found: {found}{', ...' if len(names) > 20 else ''})",
        )
    wanted = [c for c in PUBLIC_COLUMNS if c in names]
    return wanted, {c: names.index(c) for c in wanted}


def write_log(log: WeldLog, path: str | Path) -> None:
    """Write the public columns of ``log`` (for logs made or edited outside a simulation)."""
    cols = [c for c in PUBLIC_COLUMNS if c != "T_shoulder_degC" or log.T_shoulder_degC is not None]
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for k in range(len(log)):
            w.writerow([_fmt(float(getattr(log, c)[k])) for c in cols])
