"""The public log format: ``t_s``, the commands and the measurements, read checked and written."""

from __future__ import annotations

import csv
import math
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fswmpc.logformat.files import LogFormatError
from fswmpc.logformat.table import LogTable
from fswmpc.record import PUBLIC_COLUMNS

REQUIRED_COLUMNS = tuple(c for c in PUBLIC_COLUMNS if c != "T_shoulder_degC")
OPTIONAL_COLUMNS = ("T_shoulder_degC",)
#: Fewest rows a log must have to be of any use.
MIN_ROWS = 10
#: Largest relative deviation of a sample interval from the log's period.
PERIOD_RTOL = 0.2


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:.6g}"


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
