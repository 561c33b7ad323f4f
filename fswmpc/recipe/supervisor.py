"""The ``[supervisor]`` section of a recipe: the live weld's safety limits (docs/safety.md)."""

from __future__ import annotations

from dataclasses import dataclass

from fswmpc.recipe.material import MAX_TEMPERATURE_DEGC
from fswmpc.recipe.sections import MAX_Z_MM
from fswmpc.schema import spec

#: Decimals the robot line protocol's safe-stop frames carry (docs/protocols/robot.md): ``RET``
#: z_mm and rate [mm/s], ``SPN`` rpm and rate [rpm/s]. They carry recipe values, which must arrive
#: exactly, so the fields below declare these resolutions as their steps and the protocol
#: (fswmpc.drivers.robot_protocol) reads them from here.
RET_Z_DECIMALS = 3
RET_RATE_DECIMALS = 2
SPN_RPM_DECIMALS = 1
SPN_RATE_DECIMALS = 1

#: Longest retract from the deepest z* ([limits] z_max_mm) to the clearance, and longest
#: spindle stop from [limits] rpm_max, a recipe may ask for [s]. With ``exit_margin_s`` at
#: most :data:`MAX_EXIT_MARGIN_S`, every exit sequence a recipe can describe ends within
#: ``fswmpc.runtime.exit.exit_bound_s`` <= 81.3 s: before systemd's default 90 s between the
#: SIGTERM that stops a service and its SIGKILL, and long enough for a slow arm and a heavy spindle.
MAX_RETRACT_S = 30.0
MAX_SPINDLE_STOP_S = 30.0
MAX_EXIT_MARGIN_S = 10.0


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
        gt=0,
        le=MAX_TEMPERATURE_DEGC,
    )
    T_degrade_degC: float = spec(
        568.0,
        unit="degC",
        doc="above this probe temperature the spindle speed may not rise (degraded); strictly between"
        " the highest temperature set-point (and the operating point) and T_max_degC",
        gt=0,
        le=MAX_TEMPERATURE_DEGC,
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
        doc="below this axial force the tool has lost contact: abort; below every force set-point. At least"
        " 100 N: out of contact a tared dynamometer reads 0 within its noise (tens of N), and a threshold at"
        " or near 0 never sees the tool leave the plate",
        ge=100.0,
        le=100000.0,
    )
    torque_max_Nm: float = spec(
        40.0,
        unit="N m",
        doc="abort above this spindle torque; at most 1000 N m, beyond the rated torque of any FSW spindle"
        " (a robot's carries tens of N m, a heavy gantry's a few hundred)",
        gt=0,
        le=1000.0,
    )
    # sensor plausibility
    F_jump_N: float = spec(
        1000.0,
        unit="N",
        doc="largest plausible force change between two periods; at most 20000 N (a jump beyond F_max_N -"
        " F_min_N leaves the process window and aborts, P01 / P02)",
        gt=0,
        le=20000.0,
    )
    T_jump_degC: float = spec(
        30.0,
        unit="degC",
        doc="largest plausible temperature change between two periods; at most 100 degC (a tool's probe does"
        " not move that much in a control period)",
        gt=0,
        le=100.0,
    )
    hold_timeout_s: float = spec(
        0.5, unit="s", doc="abort when sensors stay unusable this long (shorter than unusable_window_s)", gt=0, le=5.0
    )
    frozen_s: float = spec(
        0.5, unit="s", doc="bit-identical sensor averages this long mean a frozen sensor", gt=0, le=10.0
    )
    unusable_window_s: float = spec(
        2.0, unit="s", doc="window in which unusable periods are counted; longer than hold_timeout_s", gt=0, le=60.0
    )
    unusable_max: int = spec(
        12,
        doc="abort when more periods than this were unusable within the window; fewer than the window's"
        " periods (unusable_window_s x [cell] control_rate_hz), else the count can never exceed it",
        ge=1,
        le=10000,
    )
    # robot and spindle drive
    ack_abort_s: float = spec(
        0.3, unit="s", doc="abort when commands stay unacknowledged, late or refused this long", gt=0, le=5.0
    )
    z_follow_mm: float = spec(
        1.0,
        unit="mm",
        doc="largest |z* sent - z* applied| before a following error; at most 5 mm (half a plunge: a robot"
        " that far off is not following)",
        gt=0,
        le=5.0,
    )
    rpm_follow: float = spec(
        300.0,
        unit="rpm",
        doc="largest |w* sent - w* applied| before a following error; at most 500 rpm (a spindle that far"
        " off is not following)",
        gt=0,
        le=500.0,
    )
    drive_follow_rpm: float = spec(
        200.0,
        unit="rpm",
        doc="largest |robot's applied speed - drive's speed| before a following error; at most 500 rpm",
        gt=0,
        le=500.0,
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
    overrun_max: int = spec(
        3,
        doc="consecutive controller overruns before degrading to the paper's controller; at most 100",
        ge=1,
        le=100,
    )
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
        doc="clearance position the tool retracts to; shallower (smaller) than [limits] z_min_mm; sent in"
        " the robot's RET frame with 3 decimals",
        ge=-MAX_Z_MM,
        le=MAX_Z_MM,
        step=10.0**-RET_Z_DECIMALS,
    )
    retract_rate_mm_s: float = spec(
        5.0,
        unit="mm/s",
        doc="retract speed of the exit sequence; at least 0.5 mm/s (slower, the turning tool stays seconds"
        " longer in the plate, heating it), at most 50 mm/s (a loaded arm); the retract from [limits]"
        " z_max_mm takes at most 30 s; sent in the RET frame with 2 decimals",
        ge=0.5,
        le=50.0,
        step=10.0**-RET_RATE_DECIMALS,
    )
    spindle_stop_rate_rpm_s: float = spec(
        1000.0,
        unit="rpm/s",
        doc="spindle ramp-down rate when stopping; at least 100 rpm/s (a drive brakes a welding spindle in"
        " seconds), at most 20000 rpm/s; the stop from [limits] rpm_max takes at most 30 s; sent in the SPN"
        " frame with 1 decimal",
        ge=100.0,
        le=20000.0,
        step=10.0**-SPN_RATE_DECIMALS,
    )
    exit_margin_s: float = spec(
        2.0,
        unit="s",
        doc="added to each exit step's expected time before it is reported failed; at least 2 robot update"
        " ticks plus the link latency (the robot applies a ramp at its ticks), at most 10 s",
        ge=0.1,
        le=MAX_EXIT_MARGIN_S,
    )
    # analytical redundancy: the model of the applied commands checks the sensors and the robot
    residual_window_s: float = spec(
        2.0,
        unit="s",
        doc="window over which a residual's change is tested (rules P08-P10); longer than the delays",
        ge=0.5,
        le=10.0,
    )
    residual_gain_tol: float = spec(
        0.5,
        doc="relative gain mismatch a healthy plant may have (at least the [uncertainty] half-width)",
        ge=0.05,
        le=0.9,
    )
    residual_delay_tol: float = spec(
        0.25,
        doc="relative delay mismatch a healthy plant may have (at least the [uncertainty] half-width)",
        ge=0.0,
        le=0.9,
    )
    residual_heat_rpm: float = spec(
        670.0,
        unit="rpm",
        doc="disturbance allowance of the temperature residual within one window, as heat input in rpm"
        " (x Kp_T, x 1 + the gain tolerance: 40 degC on the paper's process; fig29's backing plate moves"
        " the residual up to 37.7 degC in 2 s on the robustness study's corner plants)",
        gt=0,
        le=5000.0,
    )
    residual_surface_mm: float = spec(
        0.4,
        unit="mm",
        doc="disturbance allowance of the force residual within one window, as surface height in mm"
        " (x K_F, x 1 + the gain tolerance: 300 N on the paper's process)",
        gt=0,
        le=10.0,
    )
    flat_T_degC: float = spec(
        2.0,
        unit="degC",
        doc="noise band of the stuck test: a probe reading whose range over one window stays within this"
        " (its noise) while the applied commands move a healthy plant at least stuck_T_degC is stuck",
        gt=0,
        le=100.0,
    )
    stuck_T_degC: float = spec(
        6.0,
        unit="degC",
        doc="the least move of a healthy plant's temperature that a stuck probe reading must miss (P08)",
        gt=0,
        le=100.0,
    )
    flat_F_N: float = spec(150.0, unit="N", doc="noise band of the stuck test of the force (P10)", gt=0, le=5000.0)
    stuck_F_N: float = spec(
        300.0,
        unit="N",
        doc="the least move of a healthy plant's force that a stuck force reading must miss (P10)",
        gt=0,
        le=5000.0,
    )
    residual_hold_s: float = spec(
        0.25, unit="s", doc="a residual or cross-check violation must last this long to abort", gt=0, le=2.0
    )
    shoulder_follow_degC: float = spec(
        6.0,
        unit="degC",
        doc="largest change of the probe-minus-shoulder temperature within one residual window",
        gt=0,
        le=100.0,
    )
