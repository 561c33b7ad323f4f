"""Selection: tune every controller for a recipe, sweep them over its uncertainty, rank, choose.

1. **Tune** (:mod:`fswmpc.robustness.tuning`): the integral and Smith controllers get the
   largest gains whose margins (GM 6 dB, PM 45 deg, exact delays) hold on every plant of the
   recipe's ``[uncertainty]`` (``integral_ff`` the integral's: the same loop); the MPC gets the
   best settings of its documented search.
2. **Sweep** (:mod:`fswmpc.robustness.sweep`): the tuned controllers, side by side, on the same
   drawn plants, noise and scenarios.
3. **Rank** by the score of :mod:`fswmpc.robustness.summary` (fraction of runs with a clean
   weld verdict, then inside the quality windows, then the worst case, then the median IAE,
   then the actuator effort).
4. **Choose** the first controller none of whose runs, on any draw and scenario, has a bad
   weld verdict (:mod:`fswmpc.verdict`: the live supervisor would have held, degraded or
   aborted the weld; a runaway; a force collapse; the process at ``T_max_degC``; z* at a
   limit). ``allow`` names problems to accept anyway (``select --allow``: an action such as
   ``degrade``, a rule code such as ``P04``, a kind such as ``z_limit``, or ``any``). If no
   candidate is acceptable, the least bad (the first of the ranking) is written with that
   warning and :attr:`Selection.clean` is False.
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
#: ``integral_ff`` is the paper's law with the MPC's set-point preview: what the preview alone buys.
CONTROLLERS = ("integral", "integral_ff", "smith", "mpc")


#: The MPC search's sweeps (:func:`fswmpc.robustness.tuning.tune_mpc`) use these of the scenarios
#: ``select`` judges on (the force steps, the combined steps, the backing plate, the corner): all
#: of them would take 2.5 times as long for a search that only ranks four finalists.
MPC_TUNING_SCENARIOS = ("fig22", "fig25", "fig29", "corner")


@dataclass
class Selection:
    recipe_table: dict[str, Any]  # the recipe with the tuned sections and [weld] controller
    tuned: dict[str, dict[str, float]]  # controller -> the settings tuning changed
    tuning: dict[str, Any]  # controller -> the tuning's evidence (LoopTunings or the MPC candidate)
    result: SweepResult
    summaries: list[ControllerSummary]
    ranked: list[ControllerSummary] = field(default_factory=list)
    chosen: str = ""  # the controller written into [weld] controller
    clean: bool = True  # the chosen one is acceptable (no bad verdict beyond --allow)
    allow: tuple[str, ...] = ()

    @property
    def chosen_summary(self) -> ControllerSummary:
        return next(s for s in self.ranked if s.controller == self.chosen)


def tuning_scenarios(scenarios: tuple[str, ...]) -> tuple[str, ...]:
    """The scenarios of the MPC search: :data:`MPC_TUNING_SCENARIOS` among ``scenarios`` (all of
    ``scenarios`` when it names none of them)."""
    return tuple(s for s in MPC_TUNING_SCENARIOS if s in scenarios) or tuple(scenarios)


def tune_all(
    recipe: Recipe,
    samples: int,
    seed: int,
    run: Callable[[SweepSpec], SweepResult],
    scenarios: tuple[str, ...] = MPC_TUNING_SCENARIOS,
):
    """Every controller tuned for ``recipe`` (module docstring, step 1)."""
    from fswmpc.robustness.tuning import decoupling_changes, tune_gains, tune_mpc, tuned_recipe_table

    table = recipe.raw
    tuned: dict[str, dict[str, float]] = {}
    evidence: dict[str, Any] = {}
    for name in ("integral", "smith"):
        loops = tune_gains(recipe, name, robust=True)
        tuned[name] = {**{t.key: t.gain for t in loops.values()}, **decoupling_changes(recipe, name)}
        evidence[name] = loops
        table = tuned_recipe_table(table, name, tuned[name])
    # integral_ff closes the integral's loop (its set-point path lies outside it): the same gains
    tuned["integral_ff"] = {**tuned["integral"], **decoupling_changes(recipe, "integral_ff")}
    evidence["integral_ff"] = evidence["integral"]
    table = tuned_recipe_table(table, "integral_ff", tuned["integral_ff"])
    best, _ = tune_mpc(recipe, samples=min(samples, 8), seed=seed, scenarios=tuning_scenarios(scenarios), run=run)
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
    allow: tuple[str, ...] = (),
) -> Selection:
    """Tune, sweep, rank and choose (module docstring)."""
    table, tuned, evidence = tune_all(recipe, samples, seed, run, scenarios)
    spec = SweepSpec(table, recipe.source, CONTROLLERS, scenarios, samples, seed)
    result = run(spec)
    summaries = summarize(result)
    ranked = ranking(summaries)
    fit = [s for s in ranked if s.acceptable(allow)]
    chosen = (fit or ranked)[0].controller
    table = {**table, "weld": {**table.get("weld", {}), "controller": chosen}}
    return Selection(table, tuned, evidence, result, summaries, ranked, chosen, bool(fit), allow)


def explain(sel: Selection) -> list[str]:
    """The verdict counts of every candidate, then why the chosen one beat each of the others (the
    first item of the score that differs, or that the other's verdicts are not acceptable)."""
    first = sel.chosen_summary
    lines = [f"{s.controller}: {s.verdict_counts()}" for s in sel.ranked]
    if not sel.clean:
        lines.append(
            f"WARNING: no candidate is free of bad weld verdicts; {first.controller} is the least bad "
            "(replay its bad draws: fswmpc robustness --out DIR writes them as recipes)"
        )
    for other in sel.ranked:
        if other is first:
            continue
        a, b = first.score_key(), other.score_key()
        if sel.clean and not other.acceptable(sel.allow):
            n = len(other.bad_runs)
            why = f"{other.controller} has {n} run{'s' if n > 1 else ''} with a bad weld verdict"
        elif a[0] != b[0]:
            why = f"more runs with a clean weld verdict ({100 * first.ok:.1f} % against {100 * other.ok:.1f} %)"
        elif a[1] != b[1]:
            why = (
                f"more runs inside the quality windows ({100 * first.inside:.1f} % against {100 * other.inside:.1f} %)"
            )
        elif a[2] != b[2]:
            why = f"a smaller worst case ({first.worst_case:.2f} against {other.worst_case:.2f} windows)"
        elif a[3] != b[3]:
            why = f"a smaller median IAE ({first.iae_median:.2f} against {other.iae_median:.2f})"
        else:
            why = f"less actuator effort ({first.effort_median:.4f} against {other.effort_median:.4f})"
        lines.append(f"{first.controller} over {other.controller}: {why}")
    return lines
