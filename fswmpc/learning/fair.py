"""The fair test of learning: a table learned with the part in place, welded with the part shifted.

Judging learning by the dip of a jittered weld asks for less than physics allows: a part that sits
s mm off the place its table was learned for leaves a residual no causal controller can answer
within its first Td_T (:func:`fswmpc.learning.floor.misalignment_floor_degC`, 3.65 degC at 1 mm on
fig29). The fair test separates what learning and control can do from what the part's position
decides:

* learn ``LEARN_WELDS`` welds with the part in place (sensor noise and the +-1 degC plate variation
  on, no jitter);
* with that table, weld at each shift of :data:`SHIFTS_MM`, ``SEEDS`` noise seeds each (the plate
  varied too);
* pass if every dip (the largest |T* - T| after settling, measured temperature) is at most
  :func:`allowed_dip_degC`: 1.5 degC above a line of 3.65 degC/mm -- fig29's floor per mm of
  shift -- and at most 2.0 degC in place.

The allowance's numbers are the acceptance's, fixed here (not recomputed from the floor of another
scenario or recipe), so the test never moves with the model it judges.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fswmpc.learning.floor import misalignment_floor_degC
from fswmpc.learning.ilc import LearningParams
from fswmpc.learning.repeat import Variation, repeat_welds, varied, with_feedforward
from fswmpc.loop import simulate
from fswmpc.recipe import Recipe
from fswmpc.scenarios import Scenario

#: Margin above the floor line allowed for noise and what the table leaves [degC].
MARGIN_DEGC = 1.5
#: The floor line's slope [degC per mm of shift]: fig29's floor at 1 mm (the plate's first ramp).
FLOOR_SLOPE_DEGC_PER_MM = 3.65
#: Largest dip allowed with the part in place [degC].
IN_PLACE_DEGC = 2.0
#: Shifts of the part [mm] (+ = later along the seam than where the table was learned).
SHIFTS_MM = (0.0, 0.25, -0.25, 0.5, -0.5, 0.75, -0.75, 1.0, -1.0)
#: Welds learned with the part in place, and noise seeds per shift.
LEARN_WELDS, SEEDS = 5, 3


def allowed_dip_degC(shift_mm: float) -> float:
    """The largest dip [degC] the fair test allows with the part ``shift_mm`` off: 1.5 + 3.65 |s|,
    and at most 2.0 in place (both hold; in place the first is the stricter)."""
    allowed = MARGIN_DEGC + FLOOR_SLOPE_DEGC_PER_MM * abs(shift_mm)
    return min(allowed, IN_PLACE_DEGC) if shift_mm == 0.0 else allowed


@dataclass(frozen=True)
class ShiftResult:
    """The welds at one shift: their dips, the floor and the allowance [degC]."""

    shift_mm: float
    dips_degC: tuple[float, ...]
    floor_degC: float
    allowed_degC: float

    @property
    def dip_degC(self) -> float:
        return max(self.dips_degC)

    @property
    def passed(self) -> bool:
        return self.dip_degC <= self.allowed_degC

    def as_dict(self) -> dict:
        return {
            "shift_mm": self.shift_mm,
            "dips_degC": list(self.dips_degC),
            "dip_degC": self.dip_degC,
            "floor_degC": self.floor_degC,
            "allowed_degC": self.allowed_degC,
            "passed": self.passed,
        }


@dataclass(frozen=True)
class FairResult:
    """One controller's fair test: the dips of the learned welds, then one row per shift."""

    controller: str
    learned_dips_degC: tuple[float, ...]
    shifts: tuple[ShiftResult, ...]

    @property
    def passed(self) -> bool:
        return all(s.passed for s in self.shifts)

    @property
    def worst(self) -> ShiftResult:
        """The shift with the least room (dip less allowance)."""
        return max(self.shifts, key=lambda s: s.dip_degC - s.allowed_degC)

    def as_dict(self) -> dict:
        return {
            "controller": self.controller,
            "learned_dips_degC": list(self.learned_dips_degC),
            "shifts": [s.as_dict() for s in self.shifts],
            "passed": self.passed,
        }


def fair_test(
    recipe: Recipe,
    scenario: Scenario,
    controller: str,
    *,
    shifts_mm: tuple[float, ...] = SHIFTS_MM,
    seeds: int = SEEDS,
    learn_welds: int = LEARN_WELDS,
    seed: int = 7,
    plate_degC: float = 1.0,
    params: LearningParams | None = None,
) -> FairResult:
    """Learn ``learn_welds`` welds in place, then weld at every shift with ``seeds`` noise seeds."""
    res = repeat_welds(
        recipe,
        scenario,
        controller,
        learn_welds,
        jitter_mm=0.0,
        plate_degC=plate_degC,
        seed=seed,
        params=params,
        keep_traces=False,
    )
    table = with_feedforward(recipe, res.feedforward)
    rng = np.random.default_rng(seed + 1)
    rows = []
    for j, s in enumerate(shifts_mm):
        dips = []
        for k in range(seeds):
            noise = 100 * (seed + 1) + seeds * j + k
            v = Variation(noise, s, float(rng.uniform(-plate_degC, plate_degC)))
            run = simulate(table, varied(scenario, recipe, v), controller, seed=v.seed)
            dips.append(run.metrics.max_abs_err_T)
        rows.append(ShiftResult(s, tuple(dips), misalignment_floor_degC(scenario, recipe, s), allowed_dip_degC(s)))
    learned = tuple(it.metrics.max_abs_err_T for it in res.iterations)
    return FairResult(controller, learned, tuple(rows))
