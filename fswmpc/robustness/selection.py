"""Selection: tune every controller for a recipe, sweep them over its uncertainty, rank, choose.

1. **Tune** (:mod:`fswmpc.robustness.tuning`): the integral and Smith controllers get the
   largest gains whose margins (GM 6 dB, PM 45 deg, exact delays) hold on every plant of the
   recipe's ``[uncertainty]``; the MPC gets the best settings of its documented search.
2. **Sweep** (:mod:`fswmpc.robustness.sweep`): the tuned controllers, side by side, on the same
   drawn plants, noise and scenarios.
3. **Rank** by the score of :mod:`fswmpc.robustness.summary` (fraction inside the quality
   windows, then the worst case, then the median IAE, then the actuator effort) and write a
   recipe whose ``[weld] controller`` names the first, with every tuned section.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from fswmpc.recipe import Recipe
from fswmpc.robustness.summary import ControllerSummary, ranking, summarize
from fswmpc.robustness.sweep import SweepResult, SweepSpec

#: The controllers select tunes and ranks. The multi-stage MPC (``mpc_robust``) is left out until it
#: meets its robustness targets (docs/robust_mpc.md); ``fswmpc robustness --controllers`` runs it.
CONTROLLERS = ("integral", "smith", "mpc")


@dataclass
class Selection:
    recipe_table: dict[str, Any]  # the recipe with the tuned sections and [weld] controller
    tuned: dict[str, dict[str, float]]  # controller -> the settings tuning changed
    tuning: dict[str, Any]  # controller -> the tuning's evidence (LoopTunings or the MPC candidate)
    result: SweepResult
    summaries: list[ControllerSummary]
    ranked: list[ControllerSummary] = field(default_factory=list)

    @property
    def chosen(self) -> str:
        return self.ranked[0].controller


def tune_all(recipe: Recipe, samples: int, seed: int, run: Callable[[SweepSpec], SweepResult]):
    """Every controller tuned for ``recipe`` (module docstring, step 1)."""
    from fswmpc.robustness.tuning import tune_gains, tune_mpc, tuned_recipe_table

    table = recipe.raw
    tuned: dict[str, dict[str, float]] = {}
    evidence: dict[str, Any] = {}
    for name in ("integral", "smith"):
        loops = tune_gains(recipe, name, robust=True)
        tuned[name] = {t.key: t.gain for t in loops.values()}
        evidence[name] = loops
        table = tuned_recipe_table(table, name, tuned[name])
    best, _ = tune_mpc(recipe, samples=min(samples, 8), seed=seed, run=run)
    tuned["mpc"] = dict(best.settings)
    evidence["mpc"] = best
    table = tuned_recipe_table(table, "mpc", tuned["mpc"])
    return table, tuned, evidence


def select(
    recipe: Recipe,
    scenarios: tuple[str, ...],
    samples: int,
    seed: int,
    run: Callable[[SweepSpec], SweepResult],
) -> Selection:
    table, tuned, evidence = tune_all(recipe, samples, seed, run)
    spec = SweepSpec(table, recipe.source, CONTROLLERS, scenarios, samples, seed)
    result = run(spec)
    summaries = summarize(result)
    ranked = ranking(summaries)
    table = {**table, "weld": {**table.get("weld", {}), "controller": ranked[0].controller}}
    return Selection(table, tuned, evidence, result, summaries, ranked)


def explain(sel: Selection) -> list[str]:
    """Why the first beat each of the others: the first item of the score that differs."""
    first = sel.ranked[0]
    lines = []
    for other in sel.ranked[1:]:
        a, b = first.score_key(), other.score_key()
        if a[0] != b[0]:
            why = (
                f"more runs inside the quality windows ({100 * first.inside:.1f} % against {100 * other.inside:.1f} %)"
            )
        elif a[1] != b[1]:
            why = f"a smaller worst case ({first.worst_case:.2f} against {other.worst_case:.2f} windows)"
        elif a[2] != b[2]:
            why = f"a smaller median IAE ({first.iae_median:.2f} against {other.iae_median:.2f})"
        else:
            why = f"less actuator effort ({first.effort_median:.4f} against {other.effort_median:.4f})"
        lines.append(f"{first.controller} over {other.controller}: {why}")
    return lines
