"""A live weld's log (:mod:`fswmpc.runtime.log`) read back, checked: :func:`read_weld_log`."""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from fswmpc.logformat.files import MAX_LOG_BYTES, LogFormatError, decode_text, read_file_bytes
from fswmpc.logformat.table import NON_PERIOD_ROWS, PERIOD_ACTIONS, LogTable
from fswmpc.record import NUMBER_COLUMNS

#: Columns of a live weld log (:mod:`fswmpc.runtime.log`) whose cells are numbers or empty;
#: :func:`read_weld_log` refuses other text there.
WELD_NUMBER_COLUMNS = NUMBER_COLUMNS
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
