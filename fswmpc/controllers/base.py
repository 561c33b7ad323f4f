"""The small interface every controller implements, and the types it exchanges.

A controller is started once with the actuators' current values (bumpless
start), the set-point schedules (known ahead, for reference preview) and which
loops are closed; then ``step`` is called every control period with the latest
filtered measurement and returns a :class:`StepResult`: the command, a status
the caller checks, internal terms for logging and, for optimising
controllers, solver statistics. The offline simulator and the live runtime
drive controllers through exactly this interface (:mod:`fswmpc.runtime.control`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from fswmpc.limits import CommandLimiter, LimitFlags, toward
from fswmpc.measurement import Measurement
from fswmpc.recipe import FeedforwardParams, Recipe
from fswmpc.signals import Profile

FEEDBACK_CHANNELS = ("probe", "shoulder")


@dataclass(frozen=True)
class Plan:
    """What the weld asks of the controller: set-points, open-loop programs, closed loops.

    Set-points are absolute (degC, N); the programs give w* [rpm] and z* [mm] for
    a loop that is open. ``feedback`` selects the thermocouple the temperature
    loop regulates. ``feedforward`` (the recipe's ``[feedforward]``) gives command
    offsets by position along the seam for the closed loops; the position is the
    measurement's (the robot's report), or ``travel_mm_s`` times the time on the
    traverse where the cell reports none.
    """

    T_ref: Profile
    F_ref: Profile
    rpm_program: Profile
    z_program: Profile
    temperature_loop: bool = True
    force_loop: bool = True
    feedback: str = "probe"
    feedforward: FeedforwardParams | None = None
    travel_mm_s: float = 5.0

    def __post_init__(self) -> None:
        if self.feedback not in FEEDBACK_CHANNELS:
            raise ValueError(f"feedback must be one of {FEEDBACK_CHANNELS}, got {self.feedback!r}")

    def temperature(self, meas: Measurement) -> float:
        return meas.T_probe_degC if self.feedback == "probe" else meas.T_shoulder_degC

    def position(self, t_s: float, meas: Measurement) -> float:
        """Position along the seam [mm]: the robot's report, else from the travel speed."""
        return meas.position_mm if math.isfinite(meas.position_mm) else self.travel_mm_s * t_s

    def offsets(self, position_mm: float) -> tuple[float, float]:
        """Feedforward (rpm, mm) at a position; 0 for an open loop or without a table."""
        ff = self.feedforward
        if ff is None:
            return 0.0, 0.0
        rpm, z = ff.at(position_mm)
        return (rpm if self.temperature_loop else 0.0), (z if self.force_loop else 0.0)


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
        self.ff_last = (0.0, 0.0)  # the feedforward (rpm, mm) inside rpm_last, z_last

    def start(self, t_s: float, meas: Measurement, plan: Plan) -> None:
        """Begin closed-loop control from the actuators' current values (bumpless)."""
        self.plan = plan
        self.rpm_last, self.z_last = self.limiter.clamp_position(meas.rpm_applied, meas.z_applied_mm)
        # the applied command holds the feedforward of this position: the law starts from the rest
        self.ff_last = self.feedforward(t_s, meas)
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

    @property
    def own_last(self) -> tuple[float, float]:
        """The controller's own part (rpm, mm) of its last command: the command less its feedforward."""
        return self.rpm_last - self.ff_last[0], self.z_last - self.ff_last[1]

    def feedforward(self, t_s: float, meas: Measurement) -> tuple[float, float]:
        """The plan's feedforward (rpm, mm) at the position of this measurement."""
        return self.plan.offsets(self.plan.position(t_s, meas))

    def ramped(self, ff: tuple[float, float]) -> tuple[float, float]:
        """The feedforward moved from the last one by at most a rate limit's worth per period.

        A law whose integrators track the applied command less the feedforward would otherwise
        absorb whatever part of a feedforward jump the rate limit holds back, and lose it for good.
        """
        L = self.recipe.limits
        steps = (L.rpm_rate * self.Ts, L.z_rate * self.Ts)
        return tuple(toward(last, f, d) for f, last, d in zip(ff, self.ff_last, steps, strict=True))

    def _limit(self, rpm: float, z_mm: float, ff: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float, LimitFlags]:
        """Add the feedforward ``ff``, apply bounds and rate limits relative to the last command, remember it.

        The controller's own part of what was sent is the result minus ``ff`` (``ff_last``):
        its integrators and models track that, so they never absorb the feedforward.
        """
        rpm, z_mm, flags = self.limiter.clamp(rpm + ff[0], z_mm + ff[1], self.rpm_last, self.z_last)
        self.rpm_last, self.z_last = rpm, z_mm
        self.ff_last = ff
        return rpm, z_mm, flags

    @staticmethod
    def with_feedforward(result: StepResult, ff: tuple[float, float]) -> StepResult:
        """The step's result with the feedforward it contains among its terms (logged as columns)."""
        result.terms["rpm_ff"], result.terms["z_ff_mm"] = ff
        return result
