"""The weld log: one CSV row per control period, flushed as it is written.

Nothing is lost: the file is opened for exclusive creation (an existing log is
never overwritten), every row is flushed to the operating system when it is
written and synced to disk every ``sync_every`` rows and on close, and the
log is closed (and synced) however the weld ends. Columns are the weld log
format of :mod:`fswmpc.logformat`, so a live weld's log can be identified or
plotted like a simulated one.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

from fswmpc.logformat import EXTRA_COLUMNS, PUBLIC_COLUMNS

LOG_COLUMNS = (*PUBLIC_COLUMNS, *EXTRA_COLUMNS, "ack_ms", "torque_Nm", "status", "action", "event")


class LogExists(FileExistsError):
    """The log file already exists; fswmpc never overwrites a weld log."""


class WeldLog:
    def __init__(self, path: str | Path, sync_every: int = 20):
        self.path = Path(path)
        try:
            self._fh = self.path.open("x", newline="", buffering=1)
        except FileExistsError:
            raise LogExists(
                None, "exists; weld logs are never overwritten, choose a new path", str(self.path)
            ) from None
        self._csv = csv.writer(self._fh)
        self._csv.writerow(LOG_COLUMNS)
        self.sync_every = sync_every
        self.rows = 0

    def write(self, row: dict[str, object]) -> None:
        """Write one row (missing columns stay empty) and flush it."""
        self._csv.writerow([_fmt(row.get(c, "")) for c in LOG_COLUMNS])
        self._fh.flush()
        self.rows += 1
        if self.rows % self.sync_every == 0:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()

    def __enter__(self) -> WeldLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.6g}"
    return str(v)
