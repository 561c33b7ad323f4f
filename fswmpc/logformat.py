"""The weld log format (CSV): one row per control period.

Public column names (any order, extra columns ignored by readers, the
shoulder column optional): ``t_s``, ``rpm_cmd``, ``z_cmd_mm``,
``T_probe_degC``, ``T_shoulder_degC``, ``F_N``. fswmpc's own logs add the
set-points, the applied commands and the controller's status and terms.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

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
