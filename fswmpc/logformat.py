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
cells, several files) and a live weld's rows (:func:`read_weld_log`, checked,
for ``report`` and ``learn``; :func:`fswmpc.runtime.log.read_log_rows`). It
skips blank lines and ``#`` comments, takes the first row as the header,
leaves out the exit/end rows of a live weld, and reports unreadable CSV (a
cell over the CSV field limit, a quote that never closes), a duplicate or
missing column and a cell that is no number with the file, the line and the
column.

Every file a log reader opens -- a log, a live weld's log (:func:`read_weld_log`)
and the run manifest beside it (:func:`read_run_manifest`) -- is read by
:func:`read_file_bytes`: regular files only (a FIFO, a device, a socket or a
directory is refused before it is opened, and the file is opened non-blocking,
so nothing waits for a writer), at most a size limit, a leading byte-order mark
dropped, text that is not UTF-8 named by its offset. Every problem is a
:class:`LogFormatError` (a :class:`~fswmpc.schema.ConfigError`, which the
command line prints as one line with exit status 2) naming the file, where in
it, and what to give instead.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
from array import array
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fswmpc.schema import ConfigError, brief, read_regular_file

#: ``action`` values of the rows a live weld log adds after its control periods (fswmpc.runtime.log).
NON_PERIOD_ROWS = ("exit", "end")
#: What a period row's ``action`` may be (the supervisor's decision; blank in a log without one).
PERIOD_ACTIONS = ("", "continue", "hold", "degrade", "abort")
#: Free-text columns whose (quoted) cells may span lines: a weld log's events quote error messages.
MULTILINE_COLUMNS = ("event",)
REQUIRED_COLUMNS = ("t_s", "rpm_cmd", "z_cmd_mm", "T_probe_degC", "F_N")
OPTIONAL_COLUMNS = ("T_shoulder_degC",)
PUBLIC_COLUMNS = ("t_s", "rpm_cmd", "z_cmd_mm", "T_probe_degC", "T_shoulder_degC", "F_N")
EXTRA_COLUMNS = ("T_ref_degC", "F_ref_N", "rpm_applied", "z_applied_mm", "step_ms", "solve_ms")


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:.6g}"


class LogFormatError(ConfigError):
    """A log file (or the run manifest beside it) cannot be used; the message names the file,
    where, and the fix. A :class:`~fswmpc.schema.ConfigError`: the command line prints it as one
    line with exit status 2."""


#: Largest log read [bytes]: an hour at 20 Hz is about 10 MB, 64 MiB several hours.
MAX_LOG_BYTES = 64 * 2**20
#: Fewest rows a log must have to be of any use.
MIN_ROWS = 10
#: Largest relative deviation of a sample interval from the log's period.
PERIOD_RTOL = 0.2
#: Largest run manifest read [bytes]: it holds the recipe's and the cell file's text (tens of kB).
MAX_MANIFEST_BYTES = 4 * 2**20


def read_file_bytes(path: str | Path, kind: str, max_bytes: int, error: type[ConfigError] = LogFormatError) -> bytes:
    """:func:`fswmpc.schema.read_regular_file` with the log readers' error type."""
    return read_regular_file(path, kind, max_bytes, error)


def decode_text(
    data: bytes, source: str, kind: str, error: type[ConfigError] = LogFormatError, lenient: bool = False
) -> str:
    """``data`` as text: UTF-8, a leading byte-order mark dropped. Strictly, NUL bytes and bytes that
    are not UTF-8 are ``error(source, "file", problem)`` naming the offset; ``lenient`` (the log of
    a weld that crashed) replaces what is not UTF-8 instead."""
    if lenient:
        text = data.decode("utf-8", errors="replace")
    else:
        if b"\0" in data:
            raise error(source, "file", f"not a text file (UTF-8 {kind} expected): NUL byte at offset {data.index(0)}")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise error(
                source,
                "file",
                f"not a text file (UTF-8 {kind} expected): byte 0x{data[exc.start]:02x} at offset {exc.start} "
                "is not UTF-8",
            ) from None
    return text.removeprefix("\ufeff")


def read_text_file(path: str | Path, kind: str, max_bytes: int, error: type[ConfigError] = LogFormatError) -> str:
    """The UTF-8 text of the regular file at ``path`` (:func:`read_file_bytes`, :func:`decode_text`)."""
    return decode_text(read_file_bytes(path, kind, max_bytes, error), str(Path(path)), kind, error)


class LogTable:
    """One CSV log file's header and rows, read once, with errors that name the file, line and column.

    Blank lines and lines whose first cell starts with ``#`` are skipped; the first other row is
    the header (names stripped; ``header_line`` 0 and no names for a file without one). Rows are
    read lazily by :meth:`rows`; a CSV error (an over-long field, a quote that never closes)
    becomes a :class:`LogFormatError` naming its line, and so does, with ``single_line``, a quoted
    cell that runs over several lines (a stray quote) in any column but the free text of
    :data:`MULTILINE_COLUMNS`. Line numbers are the file's physical lines.
    """

    def __init__(self, text: str, source: str, single_line: bool = False):
        self.source = source
        self.single_line = single_line
        self._free_text: set[int] = set()  # columns whose quoted cells may span lines
        self._rows = self._scan(text)
        self.header_line, header = next(self._rows, (0, []))
        self.names = [h.strip() for h in header]
        self._free_text = {i for i, name in enumerate(self.names) if name in MULTILINE_COLUMNS}
        self._index: dict[str, int] = {}
        for i, name in enumerate(self.names):
            self._index.setdefault(name, i)
        #: Exit-sequence and end rows of a live weld left out by :meth:`rows` so far.
        self.end_rows = 0

    @classmethod
    def read(cls, path: str | Path, expected: str) -> LogTable:
        """The table of the log file at ``path``; LogFormatError for a file that cannot be read or is
        empty (``expected`` says which header was expected, e.g. the required columns)."""
        text = read_text_file(path, "CSV", MAX_LOG_BYTES)
        table = cls(text, str(Path(path)), single_line=True)
        if not table.header_line:
            raise LogFormatError(table.source, "header", f"empty file; expected a CSV header with {expected}")
        return table

    def _scan(self, text: str) -> Iterator[tuple[int, list[str]]]:
        reader = csv.reader(io.StringIO(text, newline=""), strict=True)
        last = 0  # the last physical line of the previous row
        try:
            for row in reader:
                first, last = last + 1, reader.line_num
                if (
                    self.single_line
                    and last > first
                    and any(("\n" in c or "\r" in c) and i not in self._free_text for i, c in enumerate(row))
                ):
                    raise LogFormatError(
                        self.source,
                        f"line {first}",
                        f"a quoted cell runs on to line {last}; a log's cells are one line each "
                        "(a stray quote? remove it)",
                    )
                if row and not row[0].lstrip().startswith("#"):
                    yield last, row
        except csv.Error as exc:
            where = f"line {max(reader.line_num, 1)}"
            limit = f"{csv.field_size_limit() // 1024} kB (the CSV field limit)"
            if "field larger" in str(exc) and reader.line_num > last + 1:
                where = f"line {last + 1}"
                problem = (
                    f"a quote opens a cell that runs on to line {reader.line_num} and past {limit}; "
                    "remove the stray quote"
                )
            elif "field larger" in str(exc):
                problem = f"a field is longer than {limit}; not a log?"
            elif "unexpected end of data" in str(exc):
                where = f"line {last + 1}"
                problem = "a quote opens a cell that never closes (the file ends inside it); remove the stray quote"
            else:
                problem = f"not readable as CSV ({exc}); a stray quote? remove it"
            raise LogFormatError(self.source, where, problem) from None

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
            what = "a finite number" if finite else "a number"
            raise LogFormatError(self.source, f"line {line}, column {column}", f"{brief(text)} is not {what}; {fix}")
        return value


def read_log_rows(path: str | Path) -> tuple[list[dict[str, str | None]], bool]:
    """Every whole row of a weld log, as text by column, and whether a last row cut short by a crash was left out.

    Read leniently (bytes that are not UTF-8 are replaced, no size limit), since the log of a weld
    that crashed must still be reported; the header and the rows are read as every log is
    (:class:`LogTable`: ``#`` comments skipped). Cells a short row lacks are None.
    """
    text = Path(path).read_text(encoding="utf-8", errors="replace")
    cut = bool(text) and not text.endswith("\n")
    if cut:
        text = text[: text.rfind("\n") + 1]
    table = LogTable(text, str(path))
    names, n = table.names, len(table.names)
    rows: list[dict[str, str | None]] = []
    for _, fields in table.rows(periods_only=False):
        cells: list[str | None] = fields if len(fields) >= n else [*fields, *[None] * (n - len(fields))]
        rows.append(dict(zip(names, cells, strict=False)))  # fields past the header's are left out
    return rows, cut


def is_period(row: dict) -> bool:
    """A control-period row (not one of the exit sequence's rows, nor the end row)."""
    return row.get("action", "") not in NON_PERIOD_ROWS


def log_number(v: object) -> float:
    """A numeric cell of a row (logged text or the loop's own value); empty or not a number: NaN."""
    if v is None or v == "":
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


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


# ----------------------------------------------------------------------------- live weld logs and manifests

#: Columns of a live weld log (:mod:`fswmpc.runtime.log`) whose cells are numbers or empty;
#: :func:`read_weld_log` refuses other text there.
WELD_NUMBER_COLUMNS = (
    *PUBLIC_COLUMNS,
    *EXTRA_COLUMNS,
    *("T_degC", "t_cmd_s", "t_unix_s", "ack_ms", "torque_Nm", "drive_rpm", "position_mm", "rpm_ff", "z_ff_mm"),
    *("tc_ok", "force_ok", "rpm_shadow", "z_shadow_mm", "guard_acted", "fallback"),
)
#: Columns every live weld log has (``fswmpc weld`` and ``fswmpc simulate --log`` write them).
WELD_LOG_COLUMNS = ("t_s", "action", "event")
_WELD_LOG_FIX = "a weld log of fswmpc weld or fswmpc simulate --log has them; was this log edited?"


@dataclass(frozen=True, eq=False)
class WeldLogRows:
    """The whole rows of a live weld log, as text by column (None: a cell a short row lacks)."""

    source: str
    names: list[str]
    rows: list[dict[str, str | None]]
    cut: bool  # a last row cut short by a crash was left out
    sha256: str  # of the file's bytes, as read

    @property
    def periods(self) -> list[dict[str, str | None]]:
        """The control periods' rows (not the exit sequence's, nor the end row)."""
        return [r for r in self.rows if r.get("action") not in NON_PERIOD_ROWS]

    @property
    def end(self) -> dict[str, str | None] | None:
        """The end row (how the weld ended, in ``event``), None for a log cut short."""
        return next((r for r in reversed(self.rows) if r.get("action") == "end"), None)


def read_weld_log(path: str | Path, required: Sequence[str] = WELD_LOG_COLUMNS) -> WeldLogRows:
    """Every whole row of the live weld log at ``path`` (``fswmpc report``, ``fswmpc learn``).

    Read as the log of a weld that crashed must still be read: a last row cut short is left out
    (``cut``) and bytes that are not UTF-8 are replaced. Otherwise checked like every log: a regular
    file of at most ``MAX_LOG_BYTES`` (:func:`read_file_bytes`), readable CSV, a header with the
    ``required`` columns, each named once, a time on every row that increases from period to
    period, and a number (or nothing) in every cell of :data:`WELD_NUMBER_COLUMNS`; anything else
    is a :class:`LogFormatError` naming the file, the line and the column.
    """
    path = Path(path)
    source = str(path)
    data = read_file_bytes(path, "CSV", MAX_LOG_BYTES)
    text = decode_text(data, source, "CSV", lenient=True)
    cut = bool(text) and not text.endswith("\n")
    if cut:
        text = text[: text.rfind("\n") + 1]
    table = LogTable(text, source, single_line=True)
    if not table.header_line:
        raise LogFormatError(source, "header", f"empty file; expected a weld log's header ({_WELD_LOG_FIX})")
    table.check_unique((*WELD_NUMBER_COLUMNS, *required))
    table.check_required(required, hint=f"; {_WELD_LOG_FIX}")
    names, n = table.names, len(table.names)
    numbers = [c for c in WELD_NUMBER_COLUMNS if c != "t_s" and table.index(c) is not None]
    action = table.index("action")
    rows: list[dict[str, str | None]] = []
    t_prev, line_prev = -math.inf, 0
    for line, fields in table.rows(periods_only=False):
        t = table.number(fields, line, "t_s", f"every row of a weld log has its time; {_WELD_LOG_FIX}", required=True)
        period = action is None or action >= len(fields) or fields[action].strip() not in NON_PERIOD_ROWS
        if period and action is not None and action < len(fields) and fields[action].strip() not in PERIOD_ACTIONS:
            raise LogFormatError(
                source,
                f"line {line}, column action",
                f"{fields[action].strip()[:40]!r} is none of a weld log's actions "
                f"({', '.join((*PERIOD_ACTIONS[1:], *NON_PERIOD_ROWS))}); {_WELD_LOG_FIX}",
            )
        if period:
            if not t > t_prev:
                raise LogFormatError(
                    source,
                    f"line {line}, column t_s",
                    f"{t:g} does not increase from {t_prev:g} s of line {line_prev}; a weld log's periods "
                    f"are in time order ({_WELD_LOG_FIX})",
                )
            t_prev, line_prev = t, line
        for c in numbers:
            table.number(fields, line, c, f"this column holds numbers or nothing; {_WELD_LOG_FIX}", finite=False)
        cells: list[str | None] = list(fields) if len(fields) >= n else [*fields, *[None] * (n - len(fields))]
        rows.append(dict(zip(names, cells, strict=False)))  # fields past the header's are left out
    return WeldLogRows(source, names, rows, cut, hashlib.sha256(data).hexdigest())


@dataclass(frozen=True, eq=False)
class RunManifest:
    """The run manifest beside a weld log (:mod:`fswmpc.runtime.manifest`), checked."""

    path: Path
    data: dict[str, Any]
    recipe: Any  # the recipe the weld ran with (fswmpc.recipe.Recipe, from the text kept in the manifest)
    scenario: Any  # its scenario at the weld's duration (fswmpc.scenarios.Scenario)

    @property
    def status(self) -> str | None:
        """completed, aborted, interrupted, not started; None for a weld that never ended (a crash)."""
        return self.data.get("status")


def manifest_path(log_path: str | Path) -> Path:
    """Where a weld log's run manifest is: ``weld.csv`` -> ``weld.manifest.json`` beside it."""
    p = Path(log_path)
    return p.with_name(p.stem + ".manifest.json")


def has_run_manifest(log_path: str | Path) -> bool:
    """Whether anything (a file, a FIFO, a broken link) is where the log's manifest would be."""
    return os.path.lexists(manifest_path(log_path))


def _json_kind(value: object) -> str:
    """What a JSON value is, for a message: "a JSON list", "a JSON number", ..."""
    kinds = {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}
    return "a JSON " + kinds.get(type(value), "a number").split(" ", 1)[1] if value is not None else "null"


def _toml_not_finite(value: object, keys: list[str]) -> str | None:
    """The key of the first nan or inf in a parsed TOML document, None if every number is finite."""
    if isinstance(value, float) and not math.isfinite(value):
        return ".".join(keys)
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for k, v in items:
        found = _toml_not_finite(v, [*keys, str(k)])
        if found:
            return found
    return None


def read_run_manifest(log_path: str | Path) -> RunManifest:
    """The run manifest beside the weld log ``log_path``, with the recipe and scenario it names.

    Read by :func:`read_file_bytes` (a regular file of at most ``MAX_MANIFEST_BYTES``) and checked:
    valid JSON, an object, the recipe's text (valid TOML, a valid recipe), a known scenario, a
    duration in seconds that a command accepts, a known controller, and the feedback and status
    fswmpc writes. Anything else is a :class:`LogFormatError` naming the manifest and the key.
    """
    import tomllib

    from fswmpc.controllers import controller_names
    from fswmpc.recipe import MAX_DURATION_S, recipe_from_dict
    from fswmpc.scenarios import get_scenario, scenario_names

    path = manifest_path(log_path)
    source = str(path)
    fix = "give the log beside the manifest fswmpc weld wrote for it, or weld again"
    if not os.path.lexists(path):
        raise LogFormatError(source, "file", "not found: no run manifest beside the log; fswmpc weld writes one")
    text = read_text_file(path, "JSON", MAX_MANIFEST_BYTES)

    def constant(name: str) -> float:
        raise ValueError(f"{name} is no JSON number")

    try:
        data = json.loads(text, parse_constant=constant)
    except json.JSONDecodeError as exc:
        raise LogFormatError(
            source, f"line {exc.lineno}, column {exc.colno}", f"not valid JSON ({exc.msg}); {fix}"
        ) from None
    except (ValueError, RecursionError) as exc:
        problem = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
        raise LogFormatError(source, "file", f"not valid JSON ({problem}); {fix}") from None
    if not isinstance(data, dict):
        raise LogFormatError(
            source,
            "file",
            f"{_json_kind(data)}, not an object; a run manifest is the object fswmpc weld writes "
            "(recipe, scenario, duration_s, ...)",
        )

    def key(name: str, problem: str) -> LogFormatError:
        return LogFormatError(source, f"key {name}", f"{problem}; {fix}")

    r = data.get("recipe")
    if r is None:
        raise key("recipe", "missing or null: no recipe the weld was made with (fswmpc weld keeps its path and text)")
    if not isinstance(r, dict):
        raise key("recipe", f"{_json_kind(r)}, not an object with the recipe's path and text")
    if not isinstance(r.get("text"), str):
        raise key("recipe.text", f"{_json_kind(r.get('text'))}: no recipe text, so no recipe the weld was made with")
    if not isinstance(r.get("path"), str):
        raise key("recipe.path", f"{_json_kind(r.get('path'))}, not the path of the recipe file")
    try:
        recipe_data = tomllib.loads(r["text"])
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise key("recipe.text", f"the recipe text is not valid TOML ({exc or 'nested too deeply'})") from None
    bad = _toml_not_finite(recipe_data, [])
    if bad:
        raise key("recipe.text", f"the recipe text has a number that is not finite at {bad}")
    try:
        recipe = recipe_from_dict(recipe_data, f"{source}: recipe.text ({r['path']}, as welded)")
    except ConfigError as exc:
        raise LogFormatError(exc.source, exc.where, f"{exc.problem}; {fix}") from None
    name = data.get("scenario")
    if not isinstance(name, str):
        raise key("scenario", f"{_json_kind(name)}, not a scenario name (one of {', '.join(scenario_names(recipe))})")
    try:
        scenario = get_scenario(name, recipe)
    except KeyError:
        known = ", ".join(scenario_names(recipe))
        raise key("scenario", f"unknown scenario {brief(name)}; fswmpc knows {known}") from None
    d = data.get("duration_s")
    if isinstance(d, bool) or not isinstance(d, int | float):
        raise key("duration_s", f"{brief(d)} is not a number of seconds")
    if not 0 < d <= MAX_DURATION_S:
        raise key("duration_s", f"{d:g} s is out of range; allowed: 0 < s <= {MAX_DURATION_S:g}")
    controller = data.get("controller")
    if controller not in controller_names():
        raise key("controller", f"{brief(controller)} is not a controller (one of {', '.join(controller_names())})")
    feedback = data.get("feedback", "probe")
    if feedback not in ("probe", "shoulder"):
        raise key("feedback", f"{brief(feedback)} is not a thermocouple (probe or shoulder)")
    status = data.get("status")
    if status is not None and not isinstance(status, str):
        raise key("status", f"{_json_kind(status)}, not how the weld ended (completed, aborted, ...)")
    scenario = scenario.with_duration(float(d)) if d > scenario.settle_s else scenario
    return RunManifest(path, data, recipe, scenario)
