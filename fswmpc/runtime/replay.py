"""A weld log read back as the loop saw it, and a controller replayed on it offline.

Shadow mode logs what a controller would have sent; :func:`replay` computes
what the same controller sends when it is given the logged measurements
again, so a lab can check that the shadow it watched is the controller it
will weld with (and compare any controller on a weld it did not run).
A log cut short by a crash (a last row without its newline) is read up to
its last whole row.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fswmpc.controllers import Controller, Plan
from fswmpc.logformat import is_period, log_number, read_log_rows
from fswmpc.measurement import Measurement


def read_runtime_rows(path: str | Path) -> list[dict[str, str]]:
    """The control-period rows of a live weld log (exit and end rows left out; a cut last row too)."""
    rows, _ = read_log_rows(path)
    return [r for r in rows if is_period(r)]


def measurement_of(row: dict[str, str]) -> Measurement:
    """The measurement the loop acted on in one logged period."""
    return Measurement(
        log_number(row["t_s"]),
        log_number(row["T_probe_degC"]),
        log_number(row["T_shoulder_degC"]),
        log_number(row["F_N"]),
        log_number(row["rpm_applied"]),
        log_number(row["z_applied_mm"]),
        tc_ok=row.get("tc_ok", "1") != "0",
        force_ok=row.get("force_ok", "1") != "0",
    )


@dataclass(frozen=True)
class Replay:
    t_s: np.ndarray
    rpm_cmd: np.ndarray
    z_cmd_mm: np.ndarray
    status: list[str]


def replay(controller: Controller, rows: list[dict[str, str]], plan: Plan, follow: bool = True) -> Replay:
    """Start ``controller`` on the first logged period and step it on every one after.

    With ``follow`` (shadow mode's way) the controller follows the logged commands after each
    step, as if it had been watching the weld; without, it is fed only the measurements.
    """
    meas = [measurement_of(r) for r in rows]
    controller.start(meas[0].t_s, meas[0], plan)
    rpm, z, status = [], [], []
    for m, row in zip(meas, rows, strict=True):
        res = controller.step(m.t_s, m)
        if follow:
            controller.follow(log_number(row["rpm_cmd"]), log_number(row["z_cmd_mm"]))
        rpm.append(res.rpm_cmd)
        z.append(res.z_cmd_mm)
        status.append(res.status)
    return Replay(np.array([m.t_s for m in meas]), np.array(rpm), np.array(z), status)
