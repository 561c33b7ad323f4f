"""The safety supervisor: decides every control period whether the weld may go on.

It never computes a command; it only lets the controller's command through,
holds the last safe command, or aborts. Reasons are strings a welding engineer
can act on, and every decision change is logged.

* ``abort`` -- the process left its safe window (probe temperature above the
  ceiling below the solidus, axial force above its ceiling), a sensor has been
  unusable for longer than ``hold_timeout_s``, or the robot link is lost.
* ``hold`` -- a sensor reading is unusable this period (open or frozen
  thermocouple, stale or saturated force, non-finite value): the commands stay
  where they are rather than follow a wrong feedback signal.
* ``continue`` -- everything is in order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from fswmpc.measurement import Measurement
from fswmpc.recipe import Recipe, SupervisorParams

ACTIONS = ("continue", "hold", "abort")


@dataclass(frozen=True)
class Verdict:
    action: str
    reasons: tuple[str, ...] = ()

    @property
    def text(self) -> str:
        return "; ".join(self.reasons)


@dataclass
class Supervisor:
    """Checks each measurement against the recipe's ``[supervisor]`` limits."""

    recipe: Recipe
    params: SupervisorParams = field(init=False)
    _unusable_since: float | None = field(init=False, default=None)
    _last: tuple[float, float, float] | None = field(init=False, default=None)
    _same_since: float | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.params = self.recipe.supervisor

    def check(self, meas: Measurement, link_ok: bool = True) -> Verdict:
        p = self.params
        t = meas.t_s
        if not link_ok:
            return Verdict("abort", ("robot link lost",))
        problems = []
        values = (meas.T_probe_degC, meas.T_shoulder_degC, meas.F_N)
        if not all(math.isfinite(v) for v in values):
            problems.append("non-finite sensor value")
        if not meas.tc_ok:
            problems.append("thermocouple unusable (open, frozen or stale)")
        if not meas.force_ok:
            problems.append("force sensor unusable (stale, saturated or frozen)")
        if self._frozen(t, values):
            problems.append(f"sensor values unchanged for {p.frozen_s:g} s")
        if problems:
            if self._unusable_since is None:
                self._unusable_since = t
            if t - self._unusable_since >= p.hold_timeout_s:
                return Verdict("abort", (*problems, f"unusable for {p.hold_timeout_s:g} s"))
            return Verdict("hold", tuple(problems))
        self._unusable_since = None
        if meas.T_probe_degC > p.T_max_degC:
            return Verdict("abort", (f"probe temperature {meas.T_probe_degC:.1f} degC above {p.T_max_degC:g} degC",))
        if meas.F_N > p.F_max_N:
            return Verdict("abort", (f"axial force {meas.F_N:.0f} N above {p.F_max_N:g} N",))
        return Verdict("continue")

    def _frozen(self, t: float, values: tuple[float, float, float]) -> bool:
        """Real sensors always carry noise; bit-identical averages mean a frozen source."""
        if values != self._last:
            self._last = values
            self._same_since = t
            return False
        return self._same_since is not None and t - self._same_since >= self.params.frozen_s
