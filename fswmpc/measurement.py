"""The measurement a controller receives each control period.

Produced by the simulated cell and by the live drivers alike, after the
revolution average (:func:`fswmpc.signals.revolution_average`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fswmpc.phases import RobotPhase


@dataclass(frozen=True)
class Measurement:
    """What the controller sees at one control instant (revolution averages)."""

    t_s: float
    T_probe_degC: float
    T_shoulder_degC: float
    F_N: float
    rpm_applied: float
    z_applied_mm: float
    tc_ok: bool = True
    force_ok: bool = True
    position_mm: float = math.nan  # along the seam (the robot's report); NaN: unknown
    #: why a sensor was unusable, as its driver saw it ("force stale: newest sample 84 ms old", "force
    #: silent: ...", "probe open"): for the log's attribution only; no rule reads it
    tc_why: str = ""
    force_why: str = ""


@dataclass(frozen=True)
class CellStatus:
    """What the supervisor sees of the robot and the spindle drive at one control period.

    Gathered without blocking (the drive is polled by its own thread, the
    robot's frames by the link's reader): ``ack_problems`` lists the commands
    whose acknowledgement was lost, late or refused since the previous status,
    ``drive_age_s`` how old the newest drive reading is (inf: none yet).
    """

    robot_link_ok: bool = True
    robot_error: str = ""
    phase: RobotPhase = RobotPhase.TRAVERSE
    host_link_ok: bool = True
    rpm_applied: float = math.nan
    z_applied_mm: float = math.nan
    position_mm: float = math.nan
    acks_ok: int = 0
    ack_ms: float = math.nan
    ack_problems: tuple[str, ...] = ()
    drive_age_s: float = math.inf
    drive_ready: bool = False
    drive_tripped: bool = False
    drive_running: bool = False
    drive_speed_rpm: float = math.nan
    torque_Nm: float = math.nan
    trip_code: int = 0
    drive_error: str = ""
