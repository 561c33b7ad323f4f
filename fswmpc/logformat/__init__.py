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

The package: :mod:`~fswmpc.logformat.files` (opening and decoding a file, the error type),
:mod:`~fswmpc.logformat.table` (:class:`LogTable`, a weld log's rows as text),
:mod:`~fswmpc.logformat.public` (the public format), :mod:`~fswmpc.logformat.weld` (a live
weld's log, checked) and :mod:`~fswmpc.logformat.manifest` (the run manifest). The columns
themselves are the run's record, :mod:`fswmpc.record`.
"""

from __future__ import annotations

from fswmpc.logformat.files import (
    MAX_LOG_BYTES,
    MAX_MANIFEST_BYTES,
    LogFormatError,
    decode_text,
    read_file_bytes,
    read_text_file,
)
from fswmpc.logformat.manifest import RunManifest, has_run_manifest, manifest_path, read_run_manifest
from fswmpc.logformat.public import (
    MIN_ROWS,
    OPTIONAL_COLUMNS,
    PERIOD_RTOL,
    REQUIRED_COLUMNS,
    WeldLog,
    check_row_count,
    read_log,
    write_log,
)
from fswmpc.logformat.table import (
    MULTILINE_COLUMNS,
    NON_PERIOD_ROWS,
    PERIOD_ACTIONS,
    LogTable,
    is_period,
    log_number,
    read_log_rows,
)
from fswmpc.logformat.weld import WELD_LOG_COLUMNS, WELD_NUMBER_COLUMNS, WeldLogRows, read_weld_log
from fswmpc.record import PUBLIC_COLUMNS

__all__ = [
    "MAX_LOG_BYTES",
    "MAX_MANIFEST_BYTES",
    "MIN_ROWS",
    "MULTILINE_COLUMNS",
    "NON_PERIOD_ROWS",
    "OPTIONAL_COLUMNS",
    "PERIOD_ACTIONS",
    "PERIOD_RTOL",
    "PUBLIC_COLUMNS",
    "REQUIRED_COLUMNS",
    "WELD_LOG_COLUMNS",
    "WELD_NUMBER_COLUMNS",
    "LogFormatError",
    "LogTable",
    "RunManifest",
    "WeldLog",
    "WeldLogRows",
    "check_row_count",
    "decode_text",
    "has_run_manifest",
    "is_period",
    "log_number",
    "manifest_path",
    "read_file_bytes",
    "read_log",
    "read_log_rows",
    "read_run_manifest",
    "read_text_file",
    "read_weld_log",
    "write_log",
]
