"""The one CSV reader of every log (:class:`LogTable`) and a live weld's rows as text."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator, Sequence
from pathlib import Path

from fswmpc.logformat.files import MAX_LOG_BYTES, LogFormatError, read_text_file
from fswmpc.schema import brief

#: ``action`` values of the rows a live weld log adds after its control periods (fswmpc.runtime.log).
NON_PERIOD_ROWS = ("exit", "end")
#: What a period row's ``action`` may be (the supervisor's decision; blank in a log without one).
PERIOD_ACTIONS = ("", "continue", "hold", "degrade", "abort")
#: Free-text columns whose (quoted) cells may span lines: a weld log's events quote error messages.
MULTILINE_COLUMNS = ("event",)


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
