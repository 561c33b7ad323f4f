"""The weld recipe: the one shared model and constraint description.

Every controller, the simulator, the virtual cell and the live runtime read the
process model (Table 1 of the paper), the operating point, the actuator limits
and their own tuning from one recipe file (TOML). ``load_recipe()`` validates
it completely before anything runs; a bad value is reported with the file, the
``[section] key`` and what is allowed (:class:`fswmpc.schema.ConfigError`).

Signals in the model are deviations from ``[operating_point]``; limits are
absolute values of the commands sent to the robot.

Beyond each field's bounds (see the ``doc`` of every field), the sections are
checked against each other: the operating point inside ``[limits]``; the
``[supervisor]`` limits against the operating point and the ``[weld]``
set-points (T below ``T_degrade_degC`` below ``T_max_degC`` below the
solidus, forces strictly between ``F_min_N`` and ``F_max_N``), ``z_clear_mm``
shallower than ``z_min_mm``, ``step_budget_s`` below the control period,
``watchdog_s`` at least two periods, ``unusable_window_s`` longer than
``hold_timeout_s``; the MPC horizon beyond the delays and at most
``MAX_HORIZON_PERIODS`` periods; the delays longer than the cell's latencies.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

from fswmpc.schema import MAX_TOML_BYTES, ConfigError, build, load_toml, read_user_file, spec

DEFAULT_RECIPE_NAME = "paper.toml"


#: Bounds of the absolute commands: no FSW spindle turns faster, no robot reaches farther [rpm, mm].
MAX_RPM = 30000.0
MAX_Z_MM = 1000.0
#: Longest weld (traverse) a recipe or a step-test program may describe [s]. Simulating it
#: allocates about 10 plant-rate arrays over the whole duration (3600 s at 1000 Hz: ~300 MB).
MAX_DURATION_S = 3600.0
#: Longest MPC prediction horizon in control periods: building the QP grows steeply with it
#: (200 periods with one move per period: ~15 s; 1000 periods: minutes).
MAX_HORIZON_PERIODS = 200


@dataclass(frozen=True)
class ModelParams:
    """Process model of equations (7)-(8), Table 1 of the paper.

    T = Kp_T/(tau_T s+1) e^{-Td_T s} [w* + Kp_W F]
    F = K_F wn^2 (tau_z s+1)^2/(s^2+2 zeta wn s+wn^2) e^{-Td_F s} [z* + Kp_Z T]
    """

    Kp_T: float = spec(unit="degC/rpm", doc="temperature gain", gt=0)
    tau_T: float = spec(unit="s", doc="temperature time constant", gt=0)
    Td_T: float = spec(unit="s", doc="temperature delay, whole cell (command to measurement)", gt=0, le=5)
    Kp_W: float = spec(unit="rpm/N", doc="coupling: force acts on temperature like this many rpm per N")
    Kp_Z: float = spec(unit="mm/degC", doc="coupling: temperature acts on force like this many mm per degC")
    K_F: float = spec(unit="N/mm", doc="force DC gain (Kp_F / wn^2), half the lumped stiffness k", gt=0)
    tau_z: float = spec(unit="s", doc="double-zero time constant of the force model", ge=0)
    zeta: float = spec(doc="damping ratio of the robot-workpiece resonance", gt=0, lt=10)
    fn_hz: float = spec(unit="Hz", doc="natural frequency of the resonance", gt=0)
    Td_F: float = spec(unit="s", doc="force delay, whole cell (command to measurement)", gt=0, le=5)

    @property
    def wn(self) -> float:
        """Natural frequency in rad/s."""
        return 2.0 * math.pi * self.fn_hz

    @property
    def Kp_F(self) -> float:
        """Numerator gain of equation (8) in N/mm*(rad/s)^2 (the paper's Kp_F)."""
        return self.K_F * self.wn**2

    def replace(self, **changes: float) -> ModelParams:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class OperatingPoint:
    """Absolute values around which the model's deviations are taken."""

    rpm: float = spec(unit="rpm", doc="spindle speed", gt=0)
    z_mm: float = spec(unit="mm", doc="commanded vertical tool position z* (larger = deeper)")
    T_degC: float = spec(
        unit="degC",
        doc="probe interface temperature; below [supervisor] T_degrade_degC and T_max_degC",
        ge=-273.15,
    )
    F_N: float = spec(unit="N", doc="axial force; strictly between [supervisor] F_min_N and F_max_N", gt=0)


@dataclass(frozen=True)
class Limits:
    """Hardware protection limits of the commands (absolute values).

    Rates: the paper gives no numbers. 1000 rpm/s is a modest slew for a servo
    spindle (fig21's 10 degC sinusoid at 0.2 Hz needs about 320 rpm/s at unit
    magnitude); 2 mm/s is a gentle vertical correction for a loaded robot arm
    (a 500 N force step is 1 mm of z*).
    """

    rpm_min: float = spec(unit="rpm", doc="lowest spindle speed command", gt=0, le=MAX_RPM)
    rpm_max: float = spec(unit="rpm", doc="highest spindle speed command", gt=0, le=MAX_RPM)
    z_min_mm: float = spec(unit="mm", doc="shallowest z* command", ge=-MAX_Z_MM, le=MAX_Z_MM)
    z_max_mm: float = spec(unit="mm", doc="deepest z* command", ge=-MAX_Z_MM, le=MAX_Z_MM)
    rpm_rate: float = spec(1000.0, unit="rpm/s", doc="largest spindle speed slew", gt=0, le=20000.0)
    z_rate: float = spec(2.0, unit="mm/s", doc="largest z* slew (a robot arm under load: a few mm/s)", gt=0, le=50.0)


@dataclass(frozen=True)
class IntegralParams:
    """The paper's decoupled integral controller (section 3.4)."""

    section: ClassVar[str] = "integral"

    Kc_T: float = spec(20.0, unit="rpm/(degC s)", doc="temperature integral gain", ge=0)
    Kc_F: float = spec(0.001, unit="mm/(N s)", doc="force integral gain", ge=0)
    Khat_W: float = spec(250.0, unit="rpm/mm", doc="static decoupling z* -> w* (Kp_W K_F)")
    Khat_Z: float = spec(0.0, unit="mm/rpm", doc="static decoupling w* -> z*")

    def check(self, recipe: Recipe, source: str) -> None:
        _require(
            abs(self.Khat_W * self.Khat_Z) < 1.0,
            source,
            f"[controller.{self.section}] Khat_Z",
            "|Khat_W * Khat_Z| must be < 1 for the decoupling to be invertible",
        )


@dataclass(frozen=True)
class CellParams:
    """The cell around the process: rates, sensors, latencies, nonlinear plant.

    Table 1's delays are the whole cell's. The simulated cell splits them into
    the serial link latency, the robot's wait for its next update tick (half a
    robot period on average), the revolution-average filter (half a revolution
    at the operating speed) and the remaining process transport delay, so that
    command-to-measurement delay equals Td_T / Td_F exactly (see
    :func:`fswmpc.models.cell.delay_budget`).
    """

    control_rate_hz: float = spec(20.0, unit="Hz", doc="controller rate (commands sent)", gt=0, le=1000)
    robot_rate_hz: float = spec(10.0, unit="Hz", doc="robot applies commands at this rate", gt=0, le=1000)
    plant_rate_hz: float = spec(
        1000.0,
        unit="Hz",
        doc="plant integration rate in simulation (memory and time of a simulation grow with it)",
        ge=500,
        le=2000,
    )
    tc_rate_hz: float = spec(333.0, unit="Hz", doc="thermocouple sample rate", gt=0, le=2000)
    force_rate_hz: float = spec(2500.0, unit="Hz", doc="dynamometer sample rate", gt=0, le=10000)
    link_latency_s: float = spec(0.01, unit="s", doc="serial link latency laptop -> robot", ge=0, le=1.0)
    T_ripple_probe_degC: float = spec(6.0, unit="degC", doc="probe ripple amplitude at spindle frequency", ge=0)
    T_ripple_shoulder_degC: float = spec(3.0, unit="degC", doc="shoulder ripple amplitude", ge=0)
    F_ripple_N: float = spec(750.0, unit="N", doc="axial force ripple amplitude at spindle frequency", ge=0)
    T_noise_degC: float = spec(0.5, unit="degC", doc="thermocouple noise (std)", ge=0)
    F_noise_N: float = spec(40.0, unit="N", doc="dynamometer noise (std)", ge=0)
    shoulder_offset_degC: float = spec(-25.0, unit="degC", doc="shoulder minus probe temperature")
    solidus_degC: float = spec(582.0, unit="degC", doc="6061 solidus", gt=0)
    soften_onset_degC: float = spec(570.0, unit="degC", doc="above this the flow stress (force) falls", gt=0)
    soften_depth: float = spec(0.6, doc="fraction of force lost at the solidus", ge=0, lt=1)
    seed: int = spec(1, doc="random seed for sensor noise (an integer >= 0)", ge=0)


@dataclass(frozen=True)
class WeldParams:
    """The recipe's own weld, run by ``--scenario recipe`` (and by the live runtime).

    Set-points are schedules of ``[t_s, value]`` steps in absolute units.
    """

    duration_s: float = spec(40.0, unit="s", doc="traverse duration", gt=0, le=MAX_DURATION_S)
    settle_s: float = spec(5.0, unit="s", doc="metrics start after this (shorter than duration_s)", ge=0)
    loops: str = spec("both", doc="closed loops", choices=("none", "temperature", "force", "both"))
    travel_mm_min: float = spec(300.0, unit="mm/min", doc="travel speed", gt=0)
    T_ref_degC: list[list[float]] = spec(
        [[0.0, 550.0]],
        unit="degC",
        doc="probe temperature set-point steps; every value below [supervisor] T_degrade_degC",
    )
    F_ref_N: list[list[float]] = spec(
        [[0.0, 4000.0]],
        unit="N",
        doc="axial force set-point steps; every value strictly between [supervisor] F_min_N and F_max_N",
    )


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


@dataclass(frozen=True)
class SmithParams(IntegralParams):
    """Smith predictor around the paper's decoupled integral law.

    The law acts on the error corrected by the recipe's model,
    e = r - (y_meas - y_model_delayed + y_model_delay_free), so the loop sees
    (nominally) no transport delay and the gains can rise above the paper's,
    up to what the resonance and the model mismatch tolerate: the defaults
    keep >= 6 dB gain margin on the delay-free loops and stay stable for the
    plant at +-30 % gains, +-25 % delays and +-30 % natural frequency.
    """

    section: ClassVar[str] = "smith"

    Kc_T: float = spec(75.0, unit="rpm/(degC s)", doc="temperature integral gain (delay-free loop)", ge=0)
    Kc_F: float = spec(0.0016, unit="mm/(N s)", doc="force integral gain (delay-free loop)", ge=0)


@dataclass(frozen=True)
class MPCParams:
    """Delay-aware model-predictive controller (see :mod:`fswmpc.controllers.mpc`).

    Every cost term is normalised by a physical scale, so weights are
    dimensionless and comparable: per step of the horizon
    weight_T ((T - T*)/T_scale)^2 + weight_F ((F - F*)/F_scale)^2
    + weight_move_rpm (dw*/(rpm_rate Ts))^2 + weight_move_z (dz*/(z_rate Ts))^2,
    i.e. an error of one scale costs as much as a move at the full rate limit
    when the weights are equal. Moves are counted relative to reference moves:
    those a static inverse of the model makes to follow the previewed
    set-points (spread over ``ref_smoothing_s``) plus the drift the estimated
    disturbance slope asks for. Following the preview and ramps thus costs
    little, and the move weights damp only feedback corrections, which is what
    keeps the loop stable under model mismatch (gains +-30 %, delays +-25 %,
    natural frequency +-30 %).
    Output ceilings are soft (one slack per output in units of its scale,
    quadratic penalty: a linear one would dominate the QP's scaling and slow
    OSQP down tenfold); bounds and rate limits of the commands are hard.
    """

    horizon_s: float = spec(
        2.0,
        unit="s",
        doc=f"prediction horizon (must exceed the longer delay; at most {MAX_HORIZON_PERIODS} control periods)",
        gt=0,
        le=10,
    )
    move_blocks: int = spec(
        10,
        doc="distinct moves (blocks of growing length) over the horizon minus the longer delay;"
        " 0 = one per period",
        ge=0,
    )
    T_scale_degC: float = spec(
        10.0, unit="degC", doc="temperature error scale (the paper's +-10 degC band)", gt=0
    )
    F_scale_N: float = spec(
        250.0, unit="N", doc="force error scale (the force band of the metrics)", gt=0
    )
    weight_T: float = spec(1.0, doc="weight of the temperature error", ge=0)
    weight_F: float = spec(1.0, doc="weight of the force error", ge=0)
    weight_move_rpm: float = spec(
        10.0, doc="weight of spindle speed moves (per full-rate move)", ge=0
    )
    weight_move_z: float = spec(30.0, doc="weight of z* moves (per full-rate move)", ge=0)
    ref_smoothing_s: float = spec(
        0.5,
        unit="s",
        doc="window over which a set-point step's reference moves are spread",
        ge=0,
        le=5,
    )
    T_ceiling_degC: float = spec(
        570.0,
        unit="degC",
        doc="soft probe temperature ceiling: where 6061 starts to soften, 12 degC below the solidus",
        gt=0,
    )
    F_ceiling_N: float = spec(6500.0, unit="N", doc="soft ceiling of the axial force", gt=0)
    weight_slack: float = spec(
        1.0e3, doc="penalty of a ceiling violation of one scale (quadratic)", gt=0
    )
    obs_T_std_degC: float = spec(
        0.3, unit="degC", doc="observer: noise of the revolution-averaged temperature", gt=0
    )
    obs_F_std_N: float = spec(
        20.0, unit="N", doc="observer: noise of the revolution-averaged force", gt=0
    )
    obs_heat_level_rpm: float = spec(
        2.0,
        unit="rpm/sqrt(s)",
        doc="observer: random walk of the heat-input disturbance level",
        gt=0,
    )
    obs_heat_slope_rpm: float = spec(
        50.0,
        unit="rpm/s/sqrt(s)",
        doc="observer: random walk of the heat-input disturbance slope",
        gt=0,
    )
    obs_surface_level_mm: float = spec(
        0.001,
        unit="mm/sqrt(s)",
        doc="observer: random walk of the surface (plunge) disturbance level",
        gt=0,
    )
    obs_surface_slope_mm: float = spec(
        0.01,
        unit="mm/s/sqrt(s)",
        doc="observer: random walk of the surface disturbance slope",
        gt=0,
    )
    formulation: str = spec(
        "condensed", doc="QP form given to OSQP", choices=("condensed", "sparse")
    )
    eps_abs: float = spec(
        1e-5, doc="OSQP absolute tolerance (scaled moves, rate limit = 1)", gt=0, le=1e-2
    )
    eps_rel: float = spec(1e-5, doc="OSQP relative tolerance", gt=0, le=1e-2)
    max_iter: int = spec(400, doc="OSQP iteration limit per step", ge=10, le=100000)
    time_budget_ms: float = spec(
        20.0,
        unit="ms",
        doc="solve-time budget per step; beyond it the step falls back to the integral law",
        gt=0,
        le=1000,
    )

    def check(self, recipe: Recipe, source: str) -> None:
        Ts = recipe.control_period_s
        longest = max(recipe.model.Td_T, recipe.model.Td_F)
        if self.horizon_s < longest + 10 * Ts:
            raise ConfigError(
                source,
                "[controller.mpc] horizon_s",
                f"{self.horizon_s} s leaves too little beyond the longer delay ({longest} s); "
                f"give at least {longest + 10 * Ts:.2f} s",
            )
        steps = int(round(self.horizon_s / Ts))
        if steps > MAX_HORIZON_PERIODS:
            raise ConfigError(
                source,
                "[controller.mpc] horizon_s",
                f"{self.horizon_s:g} s is {steps} control periods at [cell] control_rate_hz = "
                f"{recipe.cell.control_rate_hz:g}; allowed: at most {MAX_HORIZON_PERIODS} periods "
                f"({MAX_HORIZON_PERIODS * Ts:g} s)",
            )
        if self.move_blocks > steps:
            raise ConfigError(
                source, "[controller.mpc] move_blocks", f"at most the horizon's {steps} periods"
            )
        op = recipe.operating_point
        if self.T_ceiling_degC <= op.T_degC:
            raise ConfigError(
                source,
                "[controller.mpc] T_ceiling_degC",
                f"must lie above the operating point ({op.T_degC} degC)",
            )
        if self.F_ceiling_N <= op.F_N:
            raise ConfigError(
                source,
                "[controller.mpc] F_ceiling_N",
                f"must lie above the operating point ({op.F_N} N)",
            )


CONTROLLER_PARAMS: dict[str, type] = {
    "integral": IntegralParams,
    "smith": SmithParams,
    "mpc": MPCParams,
}


@dataclass(frozen=True)
class Recipe:
    """A validated recipe. ``plant`` is the simulated plant's model (mismatch studies)."""

    model: ModelParams
    operating_point: OperatingPoint
    limits: Limits
    controllers: dict[str, Any]
    plant: ModelParams
    cell: CellParams
    weld: WeldParams
    supervisor: SupervisorParams
    source: str
    raw: dict[str, Any] = dataclasses.field(repr=False, compare=False)

    def controller(self, name: str) -> Any:
        """Tuning of controller ``name`` (defaults where the recipe is silent)."""
        try:
            return self.controllers[name]
        except KeyError:
            raise KeyError(f"no controller section {name!r}; known: {', '.join(self.controllers)}") from None

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.cell.control_rate_hz


def _require(ok: bool, source: str, where: str, problem: str) -> None:
    if not ok:
        raise ConfigError(source, where, problem)


def _check_schedule(points: list[list[float]], source: str, where: str) -> None:
    if not points:
        raise ConfigError(source, where, "empty schedule; give at least one [t_s, value] pair")
    last = -math.inf
    for i, p in enumerate(points):
        if len(p) != 2:
            raise ConfigError(source, f"{where}[{i}]", f"expected [t_s, value], got {p!r}")
        if p[0] < last:
            raise ConfigError(source, f"{where}[{i}]", "times must not decrease")
        last = p[0]


def _check_supervisor(
    sup: SupervisorParams, op: OperatingPoint, limits: Limits, cell: CellParams, weld: WeldParams, source: str
) -> None:
    """Cross-checks of [supervisor] against the operating point, the [weld] set-points and the cell."""
    T_set = max(p[1] for p in weld.T_ref_degC)
    F_lo = min(p[1] for p in weld.F_ref_N)
    F_hi = max(p[1] for p in weld.F_ref_N)
    # the highest temperature the weld asks for, and where it comes from
    T_top, T_top_is = max(
        (op.T_degC, f"the operating point ([operating_point] T_degC = {op.T_degC:g} degC)"),
        (T_set, f"the highest temperature set-point ([weld] T_ref_degC: {T_set:g} degC)"),
        key=lambda x: x[0],
    )
    where = "[supervisor] T_max_degC"
    _require(
        sup.T_max_degC > T_top,
        source,
        where,
        f"{sup.T_max_degC:g} degC is not above {T_top_is}; allowed: {T_top:g} < T_max_degC < "
        f"{cell.solidus_degC:g} degC (the solidus)",
    )
    _require(
        T_top < sup.T_degrade_degC < sup.T_max_degC,
        source,
        "[supervisor] T_degrade_degC",
        f"{sup.T_degrade_degC:g} degC is not between {T_top_is} and T_max_degC ({sup.T_max_degC:g} degC); "
        f"allowed: {T_top:g} < T_degrade_degC < {sup.T_max_degC:g} degC",
    )
    _require(
        sup.F_min_N < sup.F_max_N,
        source,
        "[supervisor] F_min_N",
        f"{sup.F_min_N:g} N is not below F_max_N ({sup.F_max_N:g} N); allowed: F_min_N < F_max_N",
    )
    allowed = (
        f"allowed: F_min_N < force set-points and operating point < F_max_N ({sup.F_min_N:g}..{sup.F_max_N:g} N)"
    )
    for value, what in ((op.F_N, "[operating_point] F_N"), (F_lo, "[weld] F_ref_N"), (F_hi, "[weld] F_ref_N")):
        _require(
            value < sup.F_max_N,
            source,
            "[supervisor] F_max_N",
            f"{sup.F_max_N:g} N is not above {what} = {value:g} N; {allowed}",
        )
        _require(
            value > sup.F_min_N,
            source,
            "[supervisor] F_min_N",
            f"{sup.F_min_N:g} N is not below {what} = {value:g} N; {allowed}",
        )
    _require(
        sup.z_clear_mm < limits.z_min_mm,
        source,
        "[supervisor] z_clear_mm",
        f"{sup.z_clear_mm:g} mm is not shallower than [limits] z_min_mm ({limits.z_min_mm:g} mm); "
        f"allowed: z_clear_mm < {limits.z_min_mm:g} mm",
    )
    Ts = 1.0 / cell.control_rate_hz
    _require(
        sup.step_budget_s < Ts,
        source,
        "[supervisor] step_budget_s",
        f"{sup.step_budget_s:g} s is not below the control period ({Ts:g} s at [cell] control_rate_hz = "
        f"{cell.control_rate_hz:g}); allowed: 0 < step_budget_s < {Ts:g} s",
    )
    _require(
        sup.watchdog_s >= 2 * Ts,
        source,
        "[supervisor] watchdog_s",
        f"{sup.watchdog_s:g} s is shorter than 2 control periods ({2 * Ts:g} s at [cell] control_rate_hz = "
        f"{cell.control_rate_hz:g}); allowed: {2 * Ts:g} <= watchdog_s <= 5 s",
    )
    _require(
        sup.unusable_window_s > sup.hold_timeout_s,
        source,
        "[supervisor] unusable_window_s",
        f"{sup.unusable_window_s:g} s is not longer than hold_timeout_s ({sup.hold_timeout_s:g} s); "
        f"allowed: {sup.hold_timeout_s:g} < unusable_window_s <= 60 s",
    )


def recipe_from_dict(data: dict[str, Any], source: str = "<recipe>") -> Recipe:
    """Validate a parsed recipe table (see module docstring)."""
    known = {"model", "operating_point", "limits", "controller", "plant", "cell", "weld", "supervisor"}
    for key in data:
        if key not in known:
            raise ConfigError(source, f"[{key}]", f"unknown section; allowed: {', '.join(sorted(known))}")
    for required in ("model", "operating_point", "limits"):
        if required not in data:
            raise ConfigError(source, f"[{required}]", "missing required section")
    model = build(ModelParams, data["model"], source, "model")
    op = build(OperatingPoint, data["operating_point"], source, "operating_point")
    limits = build(Limits, data["limits"], source, "limits")
    L = limits
    _require(L.rpm_min < L.rpm_max, source, "[limits] rpm_min", f"must be below rpm_max ({L.rpm_min} >= {L.rpm_max})")
    z_problem = f"must be below z_max_mm ({L.z_min_mm} >= {L.z_max_mm})"
    _require(L.z_min_mm < L.z_max_mm, source, "[limits] z_min_mm", z_problem)
    _require(
        L.rpm_min <= op.rpm <= L.rpm_max,
        source,
        "[operating_point] rpm",
        f"{op.rpm} outside [limits] rpm_min..rpm_max ({L.rpm_min}..{L.rpm_max})",
    )
    _require(
        L.z_min_mm <= op.z_mm <= L.z_max_mm,
        source,
        "[operating_point] z_mm",
        f"{op.z_mm} outside [limits] z_min_mm..z_max_mm ({L.z_min_mm}..{L.z_max_mm})",
    )
    ctrl_tables = data.get("controller", {})
    if not isinstance(ctrl_tables, dict):
        raise ConfigError(source, "[controller]", "expected tables such as [controller.integral]")
    for name in ctrl_tables:
        if name not in CONTROLLER_PARAMS:
            allowed = ", ".join(CONTROLLER_PARAMS)
            raise ConfigError(source, f"[controller.{name}]", f"unknown controller; allowed: {allowed}")
    controllers = {
        name: build(cls, ctrl_tables.get(name, {}), source, f"controller.{name}")
        for name, cls in CONTROLLER_PARAMS.items()
    }
    plant_table = data.get("plant", {})
    if not isinstance(plant_table, dict):
        raise ConfigError(source, "[plant]", "expected a table of [model] keys")
    fields = {f.name: f for f in dataclasses.fields(ModelParams)}
    for key in plant_table:
        if key not in fields:
            raise ConfigError(source, f"[plant] {key}", f"unknown key; [plant] takes [model] keys: {', '.join(fields)}")
    plant = build(ModelParams, {**data["model"], **plant_table}, source, "plant")
    cell = build(CellParams, data.get("cell", {}), source, "cell")
    soft_ok = cell.soften_onset_degC < cell.solidus_degC
    _require(soft_ok, source, "[cell] soften_onset_degC", "must be below solidus_degC")
    _require(
        cell.robot_rate_hz <= cell.control_rate_hz,
        source,
        "[cell] robot_rate_hz",
        "the robot cannot apply commands faster than they are sent (control_rate_hz)",
    )
    weld = build(WeldParams, data.get("weld", {}), source, "weld")
    _check_schedule(weld.T_ref_degC, source, "[weld] T_ref_degC")
    _check_schedule(weld.F_ref_N, source, "[weld] F_ref_N")
    if weld.settle_s >= weld.duration_s:
        raise ConfigError(source, "[weld] settle_s", "must be shorter than duration_s")
    supervisor = build(SupervisorParams, data.get("supervisor", {}), source, "supervisor")
    _require(
        supervisor.T_max_degC < cell.solidus_degC,
        source,
        "[supervisor] T_max_degC",
        f"must be below the solidus ([cell] solidus_degC = {cell.solidus_degC:g})",
    )
    _check_supervisor(supervisor, op, limits, cell, weld, source)
    recipe = Recipe(model, op, limits, controllers, plant, cell, weld, supervisor, source, data)
    for params in controllers.values():  # cross-field checks of controller sections
        if hasattr(params, "check"):
            params.check(recipe, source)
    # Imported here: the delay budget lives with the simulated cell, one place.
    from fswmpc.models.cell import delay_budget

    for loop in ("T", "F"):
        budget = delay_budget(recipe, loop, which="plant")
        if budget.transport_s <= 0:
            raise ConfigError(
                source,
                f"[plant] Td_{loop}" if f"Td_{loop}" in plant_table else f"[model] Td_{loop}",
                f"{getattr(plant, 'Td_' + loop)} s is shorter than the cell's fixed latencies "
                f"({budget.fixed_s:.3f} s: link, robot update, filter); increase it or reduce [cell] latencies",
            )
    return recipe


def default_recipe_path() -> Path:
    return Path(str(resources.files("fswmpc") / "data" / DEFAULT_RECIPE_NAME))


def load_recipe(path: str | Path | None = None) -> Recipe:
    """Load and validate a recipe; ``None`` gives the paper's recipe shipped with fswmpc."""
    path = default_recipe_path() if path is None else Path(path)
    return recipe_from_dict(load_toml(path), str(path))


def recipe_text(path: str | Path | None = None) -> str:
    path = default_recipe_path() if path is None else Path(path)
    return read_user_file(path, "TOML", MAX_TOML_BYTES)
