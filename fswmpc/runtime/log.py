"""The weld log: one CSV row per control period, every exit step and an end row, flushed as written.

Nothing is lost: the file is opened for exclusive creation (an existing log is
never overwritten), every row goes out in one write and is flushed to the
operating system at once, synced to disk every ``sync_every`` rows and on
close. A write that fails part-way is cut back to the last whole row, so the
file never ends in half a row, and the failure is raised as
:class:`LogWriteError` (the loop then stops the weld: rule S04). A writer may
hold a reserve of disk space (``reserve_bytes``, an unlinked file beside the
log, so nothing is left behind however the process ends): when the disk
fills up, the reserve is given back at the first failed write, so that the
exit sequence's rows, the end row and the run manifest still find room.
Rows of the control periods have ``action`` continue, hold, degrade or abort;
the exit sequence's rows have ``action`` exit and the last row ``action`` end
with how the weld ended in ``event``. Columns are the
record of a run (:mod:`fswmpc.record`: the public log format first, then the
runtime's own), in its order; a row with a key that is no column of the record
is refused, so nothing the loop records is dropped on the way to the file.
"""

from __future__ import annotations

import csv
import errno
import io
import math
import os
import tempfile
import threading
from pathlib import Path

from fswmpc.record import COLUMNS, LOG_COLUMNS, MEMORY_ONLY

__all__ = ["LOG_COLUMNS", "LogExists", "LogWriteError", "WeldLogWriter"]

#: How each column's floats are written (:attr:`fswmpc.record.Column.fmt`): times to the microsecond,
#: commands to well below their resolution and everything else to 10 digits, so that a trace read back
#: from the log shows the rate limits as they were enforced (fswmpc.limits.count_violations) and a
#: controller replayed on the logged measurements computes what it computed live.
_PRECISION = {c.name: c.fmt for c in COLUMNS}
#: What a row may hold: the record's columns and the keys a row keeps in memory only.
_KNOWN = frozenset((*LOG_COLUMNS, *MEMORY_ONLY))


class LogExists(FileExistsError):
    """The log file already exists; fswmpc never overwrites a weld log."""


class LogWriteError(OSError):
    """A row (or a sync to disk) of the weld log failed: ``errno`` and ``strerror`` are the system's
    (e.g. ENOSPC, the disk is full), ``filename`` the log."""

    def __str__(self) -> str:
        return f"weld log {self.filename}: {self.strerror}"


#: Errors of a full disk (or quota): the ones the reserve can make room after.
_FULL = (errno.ENOSPC, errno.EDQUOT)


class WeldLogWriter:
    """Writes a weld log (thread-safe: the watchdog's exit sequence may write too).

    ``reserve_bytes`` of disk space are held beside the log (in the same directory, so on the same
    file system) and given back when a write finds the disk full; if the disk cannot hold them when
    the log is created, the log is removed again and :class:`LogWriteError` raised (a weld that
    cannot log does not start). Where the space cannot be reserved for another reason (a file
    system without preallocation, a file-size limit), the log goes on without a reserve.
    """

    def __init__(self, path: str | Path, sync_every: int = 20, reserve_bytes: int = 0):
        self.path = Path(path)
        try:
            self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            raise LogExists(
                None, "exists; weld logs are never overwritten, choose a new path", str(self.path)
            ) from None
        self._lock = threading.Lock()
        self._size = 0  # bytes of whole rows in the file
        self.sync_every = sync_every
        self.rows = 0
        self._unsynced = 0
        self._reserve: int | None = None
        try:
            if reserve_bytes > 0:
                self._reserve = _reserve(self.path, reserve_bytes)
            self._write_line(LOG_COLUMNS)
        except BaseException:
            self._release_reserve()
            os.close(self._fd)
            self._fd = None
            self.path.unlink(missing_ok=True)  # the log this call created, with at most its header
            raise

    @property
    def closed(self) -> bool:
        return self._fd is None

    @property
    def reserved(self) -> bool:
        """Whether the reserve is still held (it is given back when the disk fills up, and on close)."""
        return self._reserve is not None

    def _release_reserve(self) -> None:
        fd, self._reserve = self._reserve, None
        if fd is not None:
            try:
                os.close(fd)  # unlinked already: closing gives its blocks back
            except OSError:
                pass

    def _failed(self, exc: OSError) -> LogWriteError:
        if exc.errno in _FULL:
            self._release_reserve()  # room for the exit rows, the end row and the manifest
        return LogWriteError(exc.errno, exc.strerror or str(exc), str(self.path))

    def _write_line(self, values) -> None:
        if self._fd is None:
            raise ValueError(f"weld log {self.path} is closed")
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(values)
        data = buf.getvalue().encode("utf-8")
        done = 0
        try:
            while done < len(data):  # unbuffered: each row reaches the OS in this call
                done += os.write(self._fd, data[done:])
        except BaseException as exc:
            try:  # never leave half a row behind
                os.ftruncate(self._fd, self._size)
                os.lseek(self._fd, self._size, os.SEEK_SET)
            except OSError:
                pass
            if isinstance(exc, OSError):
                raise self._failed(exc) from None
            raise
        self._size += len(data)

    def write(self, row: dict[str, object], sync: bool = True) -> None:
        """Write one row (missing columns stay empty); it is in the OS when this returns.

        A key that is no column of :mod:`fswmpc.record` (nor one of its memory-only keys) is a
        ValueError: a column the log would otherwise drop.

        Every ``sync_every`` rows the file is synced to disk, here or, with ``sync=False`` (a caller
        that holds a lock a sync must not block), at its next :meth:`sync_due`.
        """
        unknown = row.keys() - _KNOWN
        if unknown:
            raise ValueError(f"weld log {self.path}: {', '.join(sorted(unknown))} is no column of fswmpc.record")
        with self._lock:
            self._write_line([_fmt(c, row.get(c, "")) for c in LOG_COLUMNS])
            self.rows += 1
            self._unsynced += 1
        if sync:
            self.sync_due()

    def sync_due(self) -> None:
        """Sync the file to disk if ``sync_every`` rows were written since the last sync (outside
        the writer's lock: a slow disk does not hold up another thread's row)."""
        with self._lock:
            fd = self._fd
            if fd is None or self._unsynced < self.sync_every:
                return
            self._unsynced = 0
        try:
            os.fsync(fd)
        except OSError as exc:  # a full disk may show only here (delayed allocation, network file systems)
            with self._lock:
                err = self._failed(exc)
            raise err from None

    def close(self) -> None:
        with self._lock:
            if self._fd is not None:
                fd, self._fd = self._fd, None
                try:
                    os.fsync(fd)
                except OSError as exc:
                    raise self._failed(exc) from None
                finally:
                    os.close(fd)
                    self._release_reserve()

    def discard(self) -> None:
        """Close and remove a log that has no row yet (a weld that did not start): the path stays free."""
        with self._lock:
            if self.rows:
                raise ValueError(f"weld log {self.path} has {self.rows} rows; weld logs are never removed")
            if self._fd is not None:
                fd, self._fd = self._fd, None
                os.close(fd)
            self._release_reserve()
        self.path.unlink(missing_ok=True)

    def __enter__(self) -> WeldLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _reserve(log: Path, size: int) -> int | None:
    """An unlinked file of ``size`` bytes allocated beside ``log``: its descriptor (closing it gives
    the space back), or None where the space cannot be preallocated for a reason other than a full disk."""
    fd, name = tempfile.mkstemp(prefix=".fswmpc-reserve-", dir=log.parent)
    os.unlink(name)
    try:
        os.posix_fallocate(fd, 0, size)
    except OSError as exc:
        os.close(fd)
        if exc.errno in _FULL:
            why = f"{exc.strerror}: no room for the log's reserve of {size} bytes"
            raise LogWriteError(exc.errno, why, str(log)) from None
        return None
    return fd


def _fmt(column: str, v: object) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        if not math.isfinite(v):
            return ""
        return f"{v:{_PRECISION[column]}}"
    return str(v)
