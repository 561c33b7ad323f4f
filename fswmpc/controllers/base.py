"""The small interface every controller implements, and the types it exchanges.

A controller is started once with the actuators' current values (bumpless
start), the set-point schedules (known ahead, for reference preview) and which
loops are closed; then ``step`` is called every control period with the latest
filtered measurement and returns a :class:`StepResult`: the command, a status
the caller checks, internal terms for logging and, for optimising
controllers, solver statistics. The offline simulator and the live runtime
drive controllers through exactly this interface (:mod:`fswmpc.loop`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from fswmpc.limits import CommandLimiter, LimitFlags
from fswmpc.measurement import Measurement
from fswmpc.recipe import Recipe
from fswmpc.signals import Profile

FEEDBACK_CHANNELS = ("probe", "shoulder")


@dataclass(frozen=True)
class Plan:
    """What the weld asks of the controller: set-points, open-loop programs, closed loops.

    Set-points are absolute (degC, N); the programs give w* [rpm] and z* [mm] for
    a loop that is open. ``feedback`` selects the thermocouple the temperature
    loop regulates.
    """

    T_ref: Profile
    F_ref: Profile
    rpm_program: Profile
    z_program: Profile
    temperature_loop: bool = True
    force_loop: bool = True
    feedback: str = "probe"

    def __post_init__(self) -> None:
        if self.feedback not in FEEDBACK_CHANNELS:
            raise ValueError(f"feedback must be one of {FEEDBACK_CHANNELS}, got {self.feedback!r}")

    def temperature(self, meas: Measurement) -> float:
        return meas.T_probe_degC if self.feedback == "probe" else meas.T_shoulder_degC


#: Status values of a step. "ok" and "limited" are normal operation; "fallback"
#: means the controller's main law failed this step and a documented safe law
#: produced the command; "hold" means the last command was repeated.
STATUSES = ("ok", "limited", "fallback", "hold")


@dataclass(frozen=True)
class StepResult:
    """One control step's outcome."""

    rpm_cmd: float
    z_cmd_mm: float
    status: str = "ok"
    limit: LimitFlags = LimitFlags()
    terms: dict[str, float] = field(default_factory=dict)
    solve_ms: float | None = None
    iterations: int | None = None
    solver_status: str | None = None


class Controller(ABC):
    """Base class: holds the recipe, the limiter and the last command."""

    #: Name used on the command line and in recipes ([controller.NAME]).
    name: str = ""
    #: Limits measured in wall time (a solver's time budget) apply. The simulated cell sets it
    #: False before ``start``: a simulation then gives the same result on any machine and load.
    wall_time_limits: bool = True

    def __init__(self, recipe: Recipe):
        self.recipe = recipe
        self.Ts = recipe.control_period_s
        self.limiter = CommandLimiter(recipe.limits, self.Ts)
        self.plan: Plan | None = None
        self.rpm_last = recipe.operating_point.rpm
        self.z_last = recipe.operating_point.z_mm

    def start(self, t_s: float, meas: Measurement, plan: Plan) -> None:
        """Begin closed-loop control from the actuators' current values (bumpless)."""
        self.plan = plan
        self.rpm_last, self.z_last = self.limiter.clamp_position(meas.rpm_applied, meas.z_applied_mm)
        self._start(t_s, meas)

    @abstractmethod
    def _start(self, t_s: float, meas: Measurement) -> None: ...

    @abstractmethod
    def step(self, t_s: float, meas: Measurement) -> StepResult:
        """Compute the command for this control instant."""

    def follow(self, rpm: float, z_mm: float) -> None:
        """The command the cell actually got this period, if not this controller's own.

        Shadow mode and offline replays call it after each step: the controller's memory of its
        last command (its rate limits, its model's inputs, its integrators' anti-windup) becomes
        what was applied, so its next step answers "what would you send now" from the real state
        instead of drifting on commands that never reached the cell.
        """
        self.rpm_last, self.z_last = rpm, z_mm
        self._follow(rpm, z_mm)

    def _follow(self, rpm: float, z_mm: float) -> None:
        """Re-align internal state to an applied command (subclasses with state override it)."""
        return None

    def _limit(self, rpm: float, z_mm: float) -> tuple[float, float, LimitFlags]:
        """Apply bounds and rate limits relative to the last command and remember it."""
        rpm, z_mm, flags = self.limiter.clamp(rpm, z_mm, self.rpm_last, self.z_last)
        self.rpm_last, self.z_last = rpm, z_mm
        return rpm, z_mm, flags
