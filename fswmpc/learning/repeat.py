"""The same part welded N times in the simulated cell, learning between welds.

Welds differ as they do on a cell: another sensor-noise seed each time, the part shifted along the
seam by up to +-``jitter_mm`` (a part never sits in its fixture to the millimetre), and a
slightly different plate temperature at the start (a heat-input offset worth up to +-``plate_degC``
that fades over the first ``PLATE_FADE_S`` of the seam).

A part shift moves what sits on the part -- the scenario's ``heat_rpm``, the backing plate, clamps,
a corner -- and nothing else: the surface ramps (``surface_mm``, fig29's -3 mm) are made by
offsetting the programmed end point of the weld (the paper's section 5.3), so they belong to the
robot's path and stay where the program puts them. (Moving them too would put 0.018 mm of z* per mm
of shift into the applied command long before the plate, from which a learner could read the shift.)
The feedforward is read by the position the cell reports, less the part's offset where the weld is
told it (:attr:`Variation.registered_mm`, registration); otherwise the jitter is what learning can
never know in advance.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from fswmpc.learning.floor import misalignment_floor_degC
from fswmpc.learning.ilc import LearningParams, learn
from fswmpc.learning.record import WeldRecord, record_from_trace, weld_error
from fswmpc.loop import simulate
from fswmpc.metrics import Metrics
from fswmpc.recipe import FeedforwardParams, Recipe
from fswmpc.scenarios import Scenario
from fswmpc.signals import Profile
from fswmpc.trace import Trace

#: Seam time over which a warmer or cooler plate's offset fades [s] (50 mm at 300 mm/min).
PLATE_FADE_S = 10.0


@dataclass(frozen=True)
class Variation:
    """What differs in one weld of the same part."""

    seed: int  # sensor noise
    jitter_mm: float  # the part's shift along the seam [mm] (+ = later)
    plate_degC: float  # plate temperature offset at the start (+ = hotter)
    registered_mm: float | None = None  # where the weld was told the part sits [mm] (None: not told)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def shifted(profile: Profile, dt_s: float, offset: float = 0.0) -> Profile:
    """``profile`` delayed by ``dt_s`` (negative: earlier) with ``offset`` added."""
    pts = tuple((t + dt_s, v + offset) for t, v in profile.points)
    sine = profile.sine
    if sine is not None:
        sine = dataclasses.replace(sine, start_s=sine.start_s + dt_s, stop_s=sine.stop_s + dt_s)
    return Profile(pts, profile.linear, sine)


def varied(scenario: Scenario, recipe: Recipe, v: Variation) -> Scenario:
    """The scenario as this weld meets it: what sits on the part (the heat input) shifted with it,
    the plate warmer or cooler; the surface ramps, the robot's path, stay (see the module)."""
    dt = v.jitter_mm / (scenario.travel_mm_min / 60.0)
    heat = shifted(scenario.heat_rpm, dt)
    if v.plate_degC:  # the warmer (cooler) plate's offset fades over the first PLATE_FADE_S
        warm = Profile.ramp((0.0, v.plate_degC / recipe.plant.Kp_T), (PLATE_FADE_S, 0.0))
        heat = Profile.ramp(*((t, heat(t) + warm(t)) for t in sorted({*heat._tl, *warm._tl})))
    return dataclasses.replace(scenario, heat_rpm=heat)


def at_part(ff: FeedforwardParams | None, offset_mm: float) -> FeedforwardParams | None:
    """The table read by part position on a part ``offset_mm`` further on: its grid moved with it
    (reading it at the robot's position is reading the original at the position less the offset)."""
    if ff is None or offset_mm == 0.0:
        return ff
    return dataclasses.replace(ff, position_mm=[p + offset_mm for p in ff.position_mm])


def registered(recipe: Recipe, offset_mm: float) -> Recipe:
    """The recipe welding a part told to sit ``offset_mm`` off: its table read by part position."""
    return with_feedforward(recipe, at_part(recipe.feedforward, offset_mm))


def in_part_frame(rec: WeldRecord, offset_mm: float) -> WeldRecord:
    """The record with its positions on the part (the robot's less the part's told offset)."""
    return dataclasses.replace(rec, position_mm=rec.position_mm - offset_mm) if offset_mm else rec


def draw_variations(n: int, seed: int, jitter_mm: float = 1.0, plate_degC: float = 1.0) -> list[Variation]:
    """``n`` welds' variations, reproducible from ``seed`` (noise seeds seed, seed + 1, ...)."""
    rng = np.random.default_rng(seed)
    return [
        Variation(seed + i, float(rng.uniform(-jitter_mm, jitter_mm)), float(rng.uniform(-plate_degC, plate_degC)))
        for i in range(n)
    ]


def with_feedforward(recipe: Recipe, ff: FeedforwardParams | None) -> Recipe:
    """The recipe welding with table ``ff`` (its raw TOML table follows, for writing it out)."""
    raw = {k: v for k, v in recipe.raw.items() if k != "feedforward"}
    if ff is not None:
        raw["feedforward"] = ff.table()
    return dataclasses.replace(recipe, feedforward=ff, raw=raw)


def recipe_toml(recipe: Recipe, ff: FeedforwardParams | None) -> str:
    """The recipe's TOML with ``ff`` as its [feedforward] (what ``fswmpc learn`` writes)."""
    import tomli_w

    return tomli_w.dumps(with_feedforward(recipe, ff).raw)


@dataclass
class Iteration:
    """One weld of the series."""

    index: int
    variation: Variation
    metrics: Metrics
    error: float  # normalised RMS error (the stopping rule's measure)
    feedforward: FeedforwardParams | None  # the table this weld was made with
    floor_degC: float = 0.0  # least max |T* - T| a table learned in place leaves for this weld's
    # jitter (less its told offset, with registration)
    learned: bool = False  # the table was updated after this weld
    stopped: bool = False  # learning had stopped after this weld
    message: str = ""
    trace: Trace | None = field(default=None, repr=False)

    def as_dict(self) -> dict:
        return {
            "iteration": self.index,
            "variation": self.variation.as_dict(),
            "metrics": self.metrics.as_dict(),
            "error": self.error,
            "floor_degC": self.floor_degC,
            "learned": self.learned,
            "stopped": self.stopped,
            "message": self.message,
        }


@dataclass
class RepeatResult:
    """N welds of one scenario with one controller, and the table after the last."""

    scenario: Scenario
    controller: str
    recipe: Recipe
    iterations: list[Iteration]
    feedforward: FeedforwardParams | None
    learning: bool

    def to_json(self) -> dict:
        last = self.iterations[-1]
        return {
            "scenario": self.scenario.name,
            "controller": self.controller,
            "learning": self.learning,
            "iterations": [it.as_dict() for it in self.iterations],
            "stopped": next((it.message for it in self.iterations if it.stopped), ""),
            "shift_mm": last.variation.jitter_mm,  # the last weld's
            "dip_degC": last.metrics.max_abs_err_T,
            "floor_degC": last.floor_degC,
        }


def repeat_welds(
    recipe: Recipe,
    scenario: Scenario,
    controller: str = "integral",
    n: int = 6,
    *,
    learning: bool = True,
    seed: int | None = None,
    params: LearningParams | None = None,
    jitter_mm: float = 1.0,
    plate_degC: float = 1.0,
    feedback: str = "probe",
    keep_traces: bool = True,
    memory: int = 3,
    last_shift_mm: float | None = None,
    registration_mm: float | None = None,
) -> RepeatResult:
    """Weld ``scenario`` ``n`` times, learning between welds (``learning``), from the recipe's table.

    Each update learns from the last ``memory`` welds (their disturbances' positions average out);
    the stopping rule compares the newest weld's error. ``last_shift_mm``: the welds before the
    last with the part in place, the last with the part that far off (the fair test's weld).
    ``registration_mm``: each weld is told where its part sits to within +-that (uniform), reads the
    table by part position and is learned from in part positions.
    """
    params = params or LearningParams()
    base = recipe.cell.seed if seed is None else seed
    ff = recipe.feedforward
    iterations: list[Iteration] = []
    records: list[WeldRecord] = []
    variations = draw_variations(n, base, jitter_mm, plate_degC)
    if last_shift_mm is not None:
        variations = [dataclasses.replace(v, jitter_mm=0.0) for v in variations]
        variations[-1] = dataclasses.replace(variations[-1], jitter_mm=last_shift_mm)
    if registration_mm is not None:  # its own stream: the same parts and noise with or without it
        rng = np.random.default_rng([base, 1])
        variations = [
            dataclasses.replace(v, registered_mm=v.jitter_mm + float(rng.uniform(-registration_mm, registration_mm)))
            for v in variations
        ]
    for i, v in enumerate(variations):
        told = v.registered_mm or 0.0
        res = simulate(
            with_feedforward(recipe, at_part(ff, told)),
            varied(scenario, recipe, v),
            controller,
            seed=v.seed,
            feedback=feedback,
        )
        rec: WeldRecord = in_part_frame(record_from_trace(res.trace, f"weld {i}"), told)
        floor = misalignment_floor_degC(scenario, recipe, v.jitter_mm - told)
        it = Iteration(i, v, res.metrics, weld_error(rec), ff, floor, trace=res.trace if keep_traces else None)
        records = [*records[-(memory - 1) :], rec] if memory > 1 else [rec]
        if learning:
            step = learn(ff, records, recipe, params)
            it.learned, it.stopped, it.message = step.learned, step.stopped, step.message
            ff = step.feedforward
        iterations.append(it)
    return RepeatResult(scenario, controller, recipe, iterations, ff, learning)
