"""The ``[supervisor]`` section of a recipe: the live weld's safety limits (docs/safety.md)."""

from __future__ import annotations

from dataclasses import dataclass

from fswmpc.recipe.sections import MAX_Z_MM
from fswmpc.schema import spec


@dataclass(frozen=True)
class SupervisorParams:
    """Safety limits of the live weld (:mod:`fswmpc.runtime.supervisor`, docs/safety.md).

    Every response of the supervisor is timed by one of these; the exit
    sequence (retract, then stop the spindle) reads the last group.
    """

    # process window
    T_max_degC: float = spec(
        575.0,
        unit="degC",
        doc="abort above this probe temperature; below the solidus, above T_degrade_degC, the operating point"
        " and every [weld] T_ref_degC set-point",
    )
    T_degrade_degC: float = spec(
        568.0,
        unit="degC",
        doc="above this probe temperature the spindle speed may not rise (degraded); strictly between"
        " the highest temperature set-point (and the operating point) and T_max_degC",
    )
    F_max_N: float = spec(
        9000.0,
        unit="N",
        doc="abort above this axial force (saturated reading or not); above every force set-point",
        gt=0,
        le=100000.0,
    )
    F_min_N: float = spec(
        1000.0,
        unit="N",
        doc="below this axial force the tool has lost contact: abort; below every force set-point",
        ge=0,
    )
    torque_max_Nm: float = spec(40.0, unit="N m", doc="abort above this spindle torque", gt=0)
    # sensor plausibility
    F_jump_N: float = spec(1000.0, unit="N", doc="largest plausible force change between two periods", gt=0)
    T_jump_degC: float = spec(30.0, unit="degC", doc="largest plausible temperature change between two periods", gt=0)
    hold_timeout_s: float = spec(
        0.5, unit="s", doc="abort when sensors stay unusable this long (shorter than unusable_window_s)", gt=0, le=5.0
    )
    frozen_s: float = spec(
        0.5, unit="s", doc="bit-identical sensor averages this long mean a frozen sensor", gt=0, le=10.0
    )
    unusable_window_s: float = spec(
        2.0, unit="s", doc="window in which unusable periods are counted; longer than hold_timeout_s", gt=0, le=60.0
    )
    unusable_max: int = spec(12, doc="abort when more periods than this were unusable within the window", ge=1)
    # robot and spindle drive
    ack_abort_s: float = spec(
        0.3, unit="s", doc="abort when commands stay unacknowledged, late or refused this long", gt=0, le=5.0
    )
    z_follow_mm: float = spec(1.0, unit="mm", doc="largest |z* sent - z* applied| before a following error", gt=0)
    rpm_follow: float = spec(300.0, unit="rpm", doc="largest |w* sent - w* applied| before a following error", gt=0)
    drive_follow_rpm: float = spec(
        200.0, unit="rpm", doc="largest |robot's applied speed - drive's speed| before a following error", gt=0
    )
    follow_s: float = spec(0.3, unit="s", doc="a following error must last this long to abort", gt=0, le=5.0)
    drive_stale_s: float = spec(
        1.0, unit="s", doc="abort when the newest spindle drive reading is older than this", gt=0, le=10.0
    )
    # control loop
    step_budget_s: float = spec(
        0.03,
        unit="s",
        doc="a controller step longer than this is an overrun; below the control period (1 / [cell] control_rate_hz)",
        gt=0,
        le=1.0,
    )
    overrun_max: int = spec(3, doc="consecutive controller overruns before degrading to the paper's controller", ge=1)
    watchdog_s: float = spec(
        0.5,
        unit="s",
        doc="the exit sequence runs if the control loop has not beaten this long; at least 2 control periods",
        gt=0,
        le=5.0,
    )
    # exit sequence
    z_clear_mm: float = spec(
        0.0,
        unit="mm",
        doc="clearance position the tool retracts to; shallower (smaller) than [limits] z_min_mm",
        ge=-MAX_Z_MM,
        le=MAX_Z_MM,
    )
    retract_rate_mm_s: float = spec(5.0, unit="mm/s", doc="retract speed of the exit sequence", gt=0, le=50.0)
    spindle_stop_rate_rpm_s: float = spec(
        1000.0, unit="rpm/s", doc="spindle ramp-down rate when stopping", gt=0, le=20000.0
    )
    exit_margin_s: float = spec(
        2.0, unit="s", doc="added to each exit step's expected time before it is reported failed", gt=0, le=30.0
    )
