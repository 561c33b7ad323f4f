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

:class:`LogTable` is the one CSV reader of every log fswmpc reads: this
format, the cell logs of :mod:`fswmpc.identification.logs` (multi-rate, empty
cells, several files) and a live weld's rows (:func:`fswmpc.runtime.log.read_log_rows`).
It skips blank lines and ``#`` comments, takes the first row as the header,
leaves out the exit/end rows of a live weld, and reports unreadable CSV, a
duplicate or missing column and a cell that is no number with the file, the
line and the column.
"""

from __future__ import annotations

import csv
import io
import math
from array import array
from collections.abc import Iterator, Sequence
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


class LogTable:
    """One CSV log file's header and rows, read once, with errors that name the file, line and column.

    Blank lines and lines whose first cell starts with ``#`` are skipped; the first other row is
    the header (names stripped; ``header_line`` 0 and no names for a file without one). Rows are
    read lazily by :meth:`rows`; a CSV error (an over-long field, a broken quote) becomes a
    :class:`LogFormatError` naming its line. Line numbers are the file's physical lines.
    """

    def __init__(self, text: str, source: str):
        self.source = source
        self._rows = self._scan(text)
        self.header_line, header = next(self._rows, (0, []))
        self.names = [h.strip() for h in header]
        self._index: dict[str, int] = {}
        for i, name in enumerate(self.names):
            self._index.setdefault(name, i)
        #: Exit-sequence and end rows of a live weld left out by :meth:`rows` so far.
        self.end_rows = 0

    @classmethod
    def read(cls, path: str | Path, expected: str) -> LogTable:
        """The table of the log file at ``path``; LogFormatError for a file that cannot be read or is
        empty (``expected`` says which header was expected, e.g. the required columns)."""
        text = read_user_file(path, "CSV", MAX_LOG_BYTES, error=LogFormatError)
        table = cls(text, str(Path(path)))
        if not table.header_line:
            raise LogFormatError(table.source, "header", f"empty file; expected a CSV header with {expected}")
        return table

    def _scan(self, text: str) -> Iterator[tuple[int, list[str]]]:
        reader = csv.reader(io.StringIO(text, newline=""))
        try:
            for row in reader:
                if row and not row[0].lstrip().startswith("#"):
                    yield reader.line_num, row
        except csv.Error as exc:
            if "field larger" in str(exc):
                problem = (
                    f"a field is longer than {csv.field_size_limit() // 1024} kB (the CSV field limit); not a log?"
                )
            else:
                problem = f"not readable as CSV ({exc})"
            raise LogFormatError(self.source, f"line {max(reader.line_num, 1)}", problem) from None

    def rows(self, periods_only: bool = True) -> Iterator[tuple[int, list[str]]]:
        """(line, fields) of every data row after the header; with ``periods_only`` the rows whose
        ``action`` is exit or end (a live weld's exit sequence, not control periods) are left out
        and counted in :attr:`end_rows`."""
        action = self._index.get("action") if periods_only else None
        if action is None:
            yield from self._rows
            return
        for line, row in self._rows:
            if action < len(row) and row[action].strip() in NON_PERIOD_ROWS:
                self.end_rows += 1
                continue
            yield line, row

    def header_error(self, problem: str) -> LogFormatError:
        """A LogFormatError about the header, naming its line."""
        return LogFormatError(self.source, f"header (line {self.header_line})", problem)

    def check_unique(self, columns: Sequence[str]) -> None:
        """LogFormatError for the first of ``columns`` that the header names twice."""
        seen: set[str] = set()
        for name in self.names:
            if name in seen and name in columns:
                raise self.header_error(f"column {name} appears twice")
            seen.add(name)

    def check_required(self, required: Sequence[str], hint: str = "") -> None:
        """LogFormatError listing the ``required`` columns the header lacks and the names it has."""
        missing = [c for c in required if c not in self._index]
        if missing:
            names = self.names
            found = ", ".join(brief(n, 30) if len(n) > 30 else n for n in names[:20]) or "nothing"
            raise self.header_error(
                f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
                f"required: {', '.join(required)} (found: {found}{', ...' if len(names) > 20 else ''}){hint}"
            )

    def check_fields(self, fields: list[str], line: int, fewer_ok: bool = False) -> None:
        """LogFormatError for a row with more fields than the header (or fewer, unless ``fewer_ok``)."""
        n = len(self.names)
        if len(fields) > n or (len(fields) < n and not fewer_ok):
            fix = "" if fewer_ok else "; every row needs all columns"
            raise LogFormatError(self.source, f"line {line}", f"{len(fields)} fields but the header has {n}{fix}")

    def index(self, column: str) -> int | None:
        """The field index of ``column`` (its first place in the header), None if absent."""
        return self._index.get(column)

    def number(
        self, fields: list[str], line: int, column: str, fix: str, required: bool = False, finite: bool = True
    ) -> float | None:
        """The number in ``column`` of the row ``fields`` read at ``line``; None where the cell is empty
        (or missing at the row's end) unless ``required``. LogFormatError naming the file, line and
        column, ending in ``fix``, for text that is no number, and for NaN or inf if ``finite``."""
        i = self._index[column]
        text = fields[i].strip() if i < len(fields) else ""
        if not text and not required:
            return None
        try:
            value = float(text)
        except ValueError:
            value = None
        if value is None or (finite and not math.isfinite(value)):
            raise LogFormatError(
                self.source, f"line {line}, column {column}", f"{brief(text)} is not a finite number; {fix}"
            )
        return value


def check_row_count(source: str, rows: int) -> None:
    """LogFormatError for a log of fewer than ``MIN_ROWS`` data rows."""
    if rows < MIN_ROWS:
        raise LogFormatError(source, "rows", f"only {rows} data rows; a log needs at least {MIN_ROWS}")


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
    table = LogTable.read(path, ", ".join(PUBLIC_COLUMNS))
    source = table.source
    table.check_unique(PUBLIC_COLUMNS)
    table.check_required(REQUIRED_COLUMNS)
    wanted = [c for c in PUBLIC_COLUMNS if table.index(c) is not None]
    lines = array("q")  # line number of each data row
    data = {c: array("d") for c in wanted}
    first_error: LogFormatError | None = None  # reported after the row count, like a short log
    for line, row in table.rows():
        lines.append(line)
        if first_error is not None:
            continue
        try:
            table.check_fields(row, line)
            for c in wanted:
                required = c not in OPTIONAL_COLUMNS
                value = table.number(row, line, c, "every row needs a value here", required, finite=required)
                data[c].append(math.nan if value is None else value)
        except LogFormatError as exc:
            first_error = exc
    check_row_count(source, len(lines))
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


def write_log(log: WeldLog, path: str | Path) -> None:
    """Write the public columns of ``log`` (for logs made or edited outside a simulation)."""
    cols = [c for c in PUBLIC_COLUMNS if c != "T_shoulder_degC" or log.T_shoulder_degC is not None]
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for k in range(len(log)):
            w.writerow([_fmt(float(getattr(log, c)[k])) for c in cols])
