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
Each file is read by :class:`fswmpc.logformat.LogTable`, the one CSV reader
of every log (header, comments, cells, errors).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fswmpc.logformat import REQUIRED_COLUMNS, LogFormatError, LogTable, check_row_count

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
    check_row_count(source, rows)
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
    table = LogTable.read(path, "t_s and the log's columns")
    source = table.source
    cols = _header(table, single)
    times = {c: array("d") for c in cols}
    values = {c: array("d") for c in cols}
    lines = {c: array("q") for c in cols}
    skipped = dict.fromkeys(SKIP_REASONS, 0)
    rows = 0
    t_prev, line_prev = -math.inf, 0
    for line, row in table.rows():
        rows += 1
        table.check_fields(row, line, fewer_ok=True)
        t = table.number(row, line, "t_s", _CELL_FIX)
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
        for c in cols:
            v = table.number(row, line, c, _CELL_FIX)
            if v is None:
                continue
            any_value = True
            times[c].append(t)
            values[c].append(v)
            lines[c].append(line)
        if not any_value:
            skipped["no_sample"] += 1
    skipped["weld_log_end"] = table.end_rows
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


#: How to mend a cell that is no number in a multi-rate log.
_CELL_FIX = "leave the cell empty where the stream has no sample"


def _header(table: LogTable, single: bool) -> list[str]:
    """The known columns present; errors for a duplicate, no t_s, or nothing known."""
    table.check_unique((*KNOWN, "t_s"))
    if table.index("t_s") is None:
        table.check_required(("t_s",), hint="; t_s is the time in seconds, in every file of a log")
    if single:
        table.check_required(REQUIRED_COLUMNS, hint="; streams in separate files: give them as FILE+FILE")
    cols = [c for c in KNOWN if table.index(c) is not None]
    if not cols:
        raise table.header_error(f"no known column besides t_s (known: {', '.join(KNOWN)})")
    return cols
