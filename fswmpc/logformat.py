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
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REQUIRED_COLUMNS = ("t_s", "rpm_cmd", "z_cmd_mm", "T_probe_degC", "F_N")
OPTIONAL_COLUMNS = ("T_shoulder_degC",)
PUBLIC_COLUMNS = ("t_s", "rpm_cmd", "z_cmd_mm", "T_probe_degC", "T_shoulder_degC", "F_N")
EXTRA_COLUMNS = ("T_ref_degC", "F_ref_N", "rpm_applied", "z_applied_mm", "step_ms", "solve_ms")


def write_sim_log(result, path: str | Path) -> None:
    """Write a simulated run's control-rate trace in the weld log format."""
    tr = result.trace
    cols = PUBLIC_COLUMNS + EXTRA_COLUMNS
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow((*cols, "status"))
        for k in range(len(tr["t_s"])):
            row = [_fmt(tr[c][k]) for c in cols]
            w.writerow((*row, result.statuses[k]))


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:.6g}"


class LogFormatError(ValueError):
    """A log file cannot be used; the message names the file, where, and the fix."""

    def __init__(self, source: str, where: str, problem: str):
        self.source = source
        self.where = where
        self.problem = problem
        super().__init__(f"{source}: {where}: {problem}")


#: Fewest rows a log must have to be of any use.
MIN_ROWS = 10
#: Largest relative deviation of a sample interval from the log's period.
PERIOD_RTOL = 0.2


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
            raise LogFormatError(
                self.source, "column T_shoulder_degC", "missing; use the probe temperature instead"
            )
        bad = np.flatnonzero(~np.isfinite(self.T_shoulder_degC))
        if len(bad):
            raise LogFormatError(
                self.source,
                f"column T_shoulder_degC at t_s = {self.t_s[bad[0]]:g}",
                f"{len(bad)} blank or non-numeric values; use the probe temperature or fill them",
            )
        return self.T_shoulder_degC


def read_log(path: str | Path) -> WeldLog:
    """Read and validate a weld / step-test log (see the module docstring)."""
    path = Path(path)
    source = str(path)
    try:
        fh = path.open(newline="")
    except FileNotFoundError:
        raise LogFormatError(
            source, "file", "not found; give the path of an existing CSV log"
        ) from None
    with fh:
        lines = [(i + 1, row) for i, row in enumerate(csv.reader(fh))]
    lines = [(n, row) for n, row in lines if row and not row[0].lstrip().startswith("#")]
    if not lines:
        raise LogFormatError(
            source, "header", f"empty file; expected a CSV header with {', '.join(PUBLIC_COLUMNS)}"
        )
    header_line, header = lines[0]
    names = [h.strip() for h in header]
    seen: set[str] = set()
    for name in names:
        if name in seen and name in PUBLIC_COLUMNS:
            raise LogFormatError(
                source, f"header (line {header_line})", f"column {name} appears twice"
            )
        seen.add(name)
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise LogFormatError(
            source,
            f"header (line {header_line})",
            f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
            f"required: {', '.join(REQUIRED_COLUMNS)} (found: {', '.join(names) or 'nothing'})",
        )
    wanted = [c for c in PUBLIC_COLUMNS if c in names]
    index = {c: names.index(c) for c in wanted}
    rows = lines[1:]
    if len(rows) < MIN_ROWS:
        raise LogFormatError(
            source, "rows", f"only {len(rows)} data rows; a log needs at least {MIN_ROWS}"
        )
    data = {c: np.empty(len(rows)) for c in wanted}
    for j, (line, row) in enumerate(rows):
        if len(row) != len(names):
            raise LogFormatError(
                source,
                f"line {line}",
                f"{len(row)} fields but the header has {len(names)}; every row needs all columns",
            )
        for c in wanted:
            text = row[index[c]].strip()
            optional = c in OPTIONAL_COLUMNS
            try:
                value = float(text) if text or not optional else math.nan
            except ValueError:
                value = None
            if value is None or (not optional and not math.isfinite(value)):
                raise LogFormatError(
                    source,
                    f"line {line}, column {c}",
                    f"{text!r} is not a finite number; every row needs a value here",
                )
            data[c][j] = value
    t = data["t_s"]
    dt = np.diff(t)
    if np.any(dt <= 0):
        j = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise LogFormatError(
            source,
            f"line {rows[j][0]}, column t_s",
            f"{t[j]:g} does not increase (previous {t[j - 1]:g}); sort the log by time",
        )
    period = float(np.median(dt))
    off = np.flatnonzero(np.abs(dt - period) > PERIOD_RTOL * period)
    if len(off):
        j = int(off[0]) + 1
        raise LogFormatError(
            source,
            f"line {rows[j][0]}, column t_s",
            f"interval {dt[j - 1]:g} s from the previous row, but the period is {period:g} s; "
            "logs must be sampled at one rate without gaps (split the log at the gap)",
        )
    return WeldLog(
        source=source,
        t_s=t,
        rpm_cmd=data["rpm_cmd"],
        z_cmd_mm=data["z_cmd_mm"],
        T_probe_degC=data["T_probe_degC"],
        F_N=data["F_N"],
        T_shoulder_degC=data.get("T_shoulder_degC"),
    )


def write_log(log: WeldLog, path: str | Path) -> None:
    """Write the public columns of ``log`` (for logs made or edited outside a simulation)."""
    cols = [c for c in PUBLIC_COLUMNS if c != "T_shoulder_degC" or log.T_shoulder_degC is not None]
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for k in range(len(log)):
            w.writerow([_fmt(float(getattr(log, c)[k])) for c in cols])
