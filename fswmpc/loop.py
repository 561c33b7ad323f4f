"""The simulator: one scenario in the simulated cell, through the live weld's own run.

:func:`simulate` runs a controller on a scenario and returns a :class:`SimResult`
(the run's :class:`~fswmpc.trace.Trace`, its metrics and weld verdict);
:func:`compare` runs several controllers on one scenario. Both go through the
live weld's run (:func:`fswmpc.runtime.run.run_weld`) in virtual time on the
simulated cell, with the same control loop (:mod:`fswmpc.runtime.control`),
supervisor and log, so they sit above the runtime.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from fswmpc.cellio import VirtualClock
from fswmpc.controllers import Controller, make_controller
from fswmpc.metrics import Metrics, compute_metrics
from fswmpc.models.io import SimulatedIO
from fswmpc.models.simulated_cell import SimulatedCell
from fswmpc.recipe import Recipe, load_recipe
from fswmpc.record import SIGNALS
from fswmpc.runtime.control import plan_for
from fswmpc.runtime.log import WeldLogWriter
from fswmpc.runtime.run import run_weld
from fswmpc.scenarios import Scenario, get_scenario
from fswmpc.trace import Trace
from fswmpc.verdict import weld_verdict

__all__ = ["TRACE_FIELDS", "SimResult", "compare", "simulate"]


#: The signals a batched simulation records (:data:`fswmpc.record.SIGNALS`); a simulation's own
#: trace holds every numeric column of the record.
TRACE_FIELDS = SIGNALS


@dataclass
class SimResult:
    """A simulated weld: the control-rate trace, the cell (raw streams) and the metrics."""

    scenario: Scenario
    controller: str
    recipe: Recipe
    trace: Trace
    cell: SimulatedCell
    statuses: list[str]
    terms: list[dict[str, float]] = field(repr=False, default_factory=list)
    metrics: Metrics | None = None
    wall_s: float = 0.0
    observed: tuple[tuple[float, str, str], ...] = ()  # what the supervisor would have done on a cell

    @functools.cached_property
    def verdict(self):
        """What this run would have done to a weld (:func:`fswmpc.verdict.weld_verdict`)."""
        return weld_verdict(self.trace, self.observed)

    def to_json(self) -> dict:
        return {
            "scenario": self.scenario.name,
            "controller": self.controller,
            "metrics": self.metrics.as_dict(),
            "verdict": self.verdict.as_dict(),
            "supervisor_observed": [{"t_s": t, "action": a, "reason": why} for t, a, why in self.observed],
        }


def simulate(
    recipe: Recipe | str | Path | None = None,
    scenario: Scenario | str = "recipe",
    controller: str | Controller = "integral",
    *,
    seed: int | None = None,
    feedback: str = "probe",
    log: str | Path | None = None,
) -> SimResult:
    """Run ``controller`` on ``scenario`` in the simulated cell and compute the metrics.

    The run goes through the live weld's loop (:func:`fswmpc.runtime.run.run_weld`) on the
    simulated cell in virtual time, with the supervisor observing: the result's ``observed``
    says what it would have done on a cell, and the exit sequence runs at the end as it would.
    ``log``: write the run's log with the live weld's writer (the same format; never overwritten).
    ``recipe`` may be a file or a shipped recipe's name (``None``: the paper's), ``scenario`` a
    scenario's name (``"recipe"``: the recipe's own ``[weld]``).
    """
    recipe, scenario = _resolve(recipe, scenario)
    wall0 = time.perf_counter()
    ctrl = make_controller(controller, recipe) if isinstance(controller, str) else controller
    cell = SimulatedCell(recipe, scenario, seed=seed)
    clock = VirtualClock()
    plan = plan_for(scenario, recipe, feedback)
    writer = WeldLogWriter(log) if log is not None else None
    io = SimulatedIO(cell, clock)
    run = run_weld(recipe, ctrl, io, plan, scenario.duration_s, clock=clock, log=writer, supervise="observe")
    if run.status != "completed":
        raise RuntimeError(f"simulation of {scenario.name} stopped: {run.reason}\n{run.error}")
    rows = run.rows
    tr = Trace.from_rows(rows, scenario, recipe, ctrl.name)
    result = SimResult(
        scenario, ctrl.name, recipe, tr, cell, [r["status"] for r in rows], [r.get("terms", {}) for r in rows]
    )
    result.observed = run.observed
    result.metrics = compute_metrics(result)
    result.wall_s = time.perf_counter() - wall0
    return result


def compare(
    recipe: Recipe | str | Path | None = None,
    scenario: Scenario | str = "recipe",
    controllers: Sequence[str | Controller] = ("integral", "smith", "mpc"),
    *,
    seed: int | None = None,
    feedback: str = "probe",
) -> list[SimResult]:
    """Every controller of ``controllers`` on the same scenario, the same plant and the same noise
    (``fswmpc compare``); the results in that order, ready to overlay
    (:func:`fswmpc.plots.runs.plot_runs`)."""
    recipe, scenario = _resolve(recipe, scenario)
    return [simulate(recipe, scenario, c, seed=seed, feedback=feedback) for c in controllers]


def _resolve(recipe: Recipe | str | Path | None, scenario: Scenario | str) -> tuple[Recipe, Scenario]:
    """A recipe and a scenario from what a caller may give by name."""
    if not isinstance(recipe, Recipe):
        recipe = load_recipe(recipe)
    if isinstance(scenario, str):
        scenario = get_scenario(scenario, recipe)
    return recipe, scenario
