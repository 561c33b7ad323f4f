"""Reading step-test logs as cells write them (see docs/logs.md).

Three forms are accepted, all CSV with a ``t_s`` column (seconds, one clock
for every file of a log):

* **one file, every column on every row**, at any rate (20 Hz revolution
  averages as fswmpc writes them, or the sensors' own rate, uniform or not);
* **one file with empty cells** where a stream has no sample at that row
  (each stream at its own rate: thermocouples 333 Hz, dynamometer 2500 Hz,
  commands only when they change);
* **several files joined on time**, one (or more) streams per file.

A column's samples form a :class:`Stream` (its times, values and the file
line of each sample). Nothing is dropped silently: rows without any sample
and the exit/end rows of fswmpc's own weld logs are skipped and counted in
:attr:`CellLog.skipped`; a time that does not increase, NaN or inf, and a
value that is no number are errors that name the file, line and column.
"""

from __future__ import annotations

import csv
import io
import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fswmpc.logformat import (
    MAX_LOG_BYTES,
    MIN_ROWS,
    NON_PERIOD_ROWS,
    REQUIRED_COLUMNS,
    LogFormatError,
)
from fswmpc.schema import brief, read_user_file

#: Measured streams a log may hold (``rpm_actual``, ``torque_Nm`` optional, as is the shoulder).
MEASURED = ("T_probe_degC", "T_shoulder_degC", "F_N", "rpm_actual", "torque_Nm")
#: Logged commands: the value holds until the next sample of the stream.
COMMANDS = ("rpm_cmd", "z_cmd_mm")
KNOWN = (*COMMANDS, *MEASURED)
#: Rows skipped on reading, by reason (the counts are reported by ``identify``).
SKIP_REASONS = {
    "no_sample": "rows with a time but no value in any known column",
    "weld_log_end": "exit / end rows of a fswmpc weld log (not control periods)",
}


@dataclass(frozen=True, eq=False)
class Stream:
    """One column's samples: times [s], values (the column's unit), file lines."""

    column: str
    source: str
    t_s: np.ndarray
    values: np.ndarray
    lines: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def rate_hz(self) -> float:
        """Median sample rate [Hz]."""
        return 1.0 / float(np.median(np.diff(self.t_s))) if len(self) > 1 else 0.0

    def where(self, k: int) -> str:
        """``file line N, column C`` of sample ``k``."""
        return f"{self.source} line {int(self.lines[k])}, column {self.column}"


@dataclass(frozen=True, eq=False)
class CellLog:
    """Every stream of one step-test log, read from one or several files."""

    source: str
    streams: dict[str, Stream]
    rows: int
    skipped: dict[str, int]

    def stream(self, column: str) -> Stream | None:
        return self.streams.get(column)


def read_cell_log(paths: str | Path | Sequence[str | Path]) -> CellLog:
    """Read one log from one file or several (joined on ``t_s``); see the module docstring."""
    if isinstance(paths, str | Path):
        paths = [paths]
    paths = [Path(p) for p in paths]
    streams: dict[str, Stream] = {}
    skipped = dict.fromkeys(SKIP_REASONS, 0)
    rows = 0
    for path in paths:
        file_streams, file_rows, file_skipped = _read_file(path, single=len(paths) == 1)
        rows += file_rows
        for reason, n in file_skipped.items():
            skipped[reason] += n
        for col, s in file_streams.items():
            if col in streams:
                raise LogFormatError(
                    str(path),
                    f"column {col}",
                    f"also in {streams[col].source}; each stream belongs in one file",
                )
            streams[col] = s
    source = " + ".join(str(p) for p in paths)
    if rows < MIN_ROWS:
        raise LogFormatError(source, "rows", f"only {rows} data rows; a log needs at least {MIN_ROWS}")
    missing = [c for c in REQUIRED_COLUMNS if c != "t_s" and c not in streams]
    if missing:
        raise LogFormatError(
            source,
            "columns",
            f"no sample of {', '.join(missing)}; required: {', '.join(REQUIRED_COLUMNS)} "
            "(in one file, or spread over several files that each have t_s)",
        )
    return CellLog(source, streams, rows, skipped)


def _read_file(path: Path, single: bool) -> tuple[dict[str, Stream], int, dict[str, int]]:
    source = str(path)
    text = read_user_file(path, "CSV", MAX_LOG_BYTES, error=LogFormatError)
    reader = csv.reader(io.StringIO(text, newline=""))
    names: list[str] = []
    header_line = 0
    cols: dict[str, int] = {}
    action_col: int | None = None
    t_col = 0
    times: dict[str, array] = {}
    values: dict[str, array] = {}
    lines: dict[str, array] = {}
    skipped = dict.fromkeys(SKIP_REASONS, 0)
    rows = 0
    t_prev, line_prev = -math.inf, 0
    try:
        for row in reader:
            if not row or row[0].lstrip().startswith("#"):
                continue
            line = reader.line_num
            if not header_line:
                header_line, names = line, [h.strip() for h in row]
                cols = _header(source, line, names, single)
                t_col = names.index("t_s")
                action_col = names.index("action") if "action" in names else None
                for c in cols:
                    times[c], values[c], lines[c] = array("d"), array("d"), array("q")
                continue
            if action_col is not None and action_col < len(row) and row[action_col].strip() in NON_PERIOD_ROWS:
                skipped["weld_log_end"] += 1
                continue
            rows += 1
            if len(row) > len(names):
                raise LogFormatError(source, f"line {line}", f"{len(row)} fields but the header has {len(names)}")
            t = _number(row, t_col, source, line, "t_s")
            if t is None:
                raise LogFormatError(source, f"line {line}, column t_s", "empty; every row needs a time")
            if not t > t_prev:
                what = "repeats" if t == t_prev else "goes back from"
                raise LogFormatError(
                    source,
                    f"line {line}, column t_s",
                    f"{t:g} {what} {t_prev:g} s of line {line_prev}; time must increase row by row "
                    "(sort the log by time, or drop the repeated row)",
                )
            t_prev, line_prev = t, line
            any_value = False
            for c, i in cols.items():
                v = _number(row, i, source, line, c)
                if v is None:
                    continue
                any_value = True
                times[c].append(t)
                values[c].append(v)
                lines[c].append(line)
            if not any_value:
                skipped["no_sample"] += 1
    except csv.Error as exc:
        if "field larger" in str(exc):
            problem = f"a field is longer than {csv.field_size_limit() // 1024} kB (the CSV field limit); not a log?"
        else:
            problem = f"not readable as CSV ({exc})"
        raise LogFormatError(source, f"line {max(reader.line_num, 1)}", problem) from None
    if not header_line:
        raise LogFormatError(source, "header", "empty file; expected a CSV header with t_s and the log's columns")
    streams = {}
    for c in cols:
        if len(times[c]) == 0:
            continue
        streams[c] = Stream(
            c,
            source,
            np.frombuffer(times[c], dtype=float).copy(),
            np.frombuffer(values[c], dtype=float).copy(),
            np.frombuffer(lines[c], dtype=np.int64).copy(),
        )
    return streams, rows, skipped


def _header(source: str, line: int, names: list[str], single: bool) -> dict[str, int]:
    """Known columns and their indices; errors for a duplicate, no t_s, or nothing known."""
    for c in {*KNOWN, "t_s"}:
        if names.count(c) > 1:
            raise LogFormatError(source, f"header (line {line})", f"column {c} appears twice")
    if "t_s" not in names:
        raise LogFormatError(source, f"header (line {line})", "missing column t_s (time in seconds)")
    cols = {c: names.index(c) for c in KNOWN if c in names}
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if single and missing:
        found = ", ".join(brief(n, 30) if len(n) > 30 else n for n in names[:20])
        raise LogFormatError(
            source,
            f"header (line {line})",
            f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; required: "
            f"{', '.join(REQUIRED_COLUMNS)} (found: {found}); streams in separate files: give them "
            "as FILE+FILE",
        )
    if not cols:
        raise LogFormatError(
            source, f"header (line {line})", f"no known column besides t_s (known: {', '.join(KNOWN)})"
        )
    return cols


def _number(row: list[str], i: int, source: str, line: int, column: str) -> float | None:
    """The cell's value, None if empty; LogFormatError for text, NaN or inf."""
    text = row[i].strip() if i < len(row) else ""
    if not text:
        return None
    try:
        v = float(text)
    except ValueError:
        v = None
    if v is None or not math.isfinite(v):
        raise LogFormatError(
            source,
            f"line {line}, column {column}",
            f"{brief(text)} is not a finite number; leave the cell empty where the stream has no sample",
        )
    return v
