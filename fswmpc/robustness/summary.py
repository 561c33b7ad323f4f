"""What a robustness sweep says about each controller, its score, and its worst draws as recipes.

Per controller, over all its runs (draws x scenarios): the fractions of runs whose weld
verdict is clean (``fraction_ok``, :mod:`fswmpc.verdict`), that ran away, that the live
supervisor would have aborted; that are linearly stable (``linear_stable``: the linear
closed loop only), inside the quality windows (``[weld]`` windows, no excursion), and free
of limit violations; the median, p90 and worst of each metric; the worst draws; the draws
with a bad verdict.

**The score** ranks controllers (:func:`score_key`; smaller is better), in this order:

1. the fraction of runs with a clean weld verdict (more is better): a controller that would
   have run away or been stopped on one draw is behind every one that never was;
2. the fraction of runs inside the quality windows (more is better);
3. the worst case: the largest error of any run where the windows apply, as a fraction of its
   window, ``max(peak|e_T| / T_window, peak|e_F| / F_window)`` (an unstable or stopped run is worst;
   see :func:`fswmpc.metrics.window_figures`: a set-point step's own transient does not count);
4. the median IAE, each loop as a fraction of its window (``iae_T / T_window + iae_F / F_window``);
5. the median actuator effort (:func:`fswmpc.metrics.actuator_effort`).

A draw's badness for one controller is its worst run's normalised error, with a bad weld
verdict first, then a linearly unstable or stopped run: the worst draws are the ones a
user replays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fswmpc.recipe.uncertainty import MODEL_KEYS
from fswmpc.robustness.sweep import RUN_METRICS, RunRecord, SweepResult, SweepSpec, plant_recipe

#: How many worst draws per controller are kept (and written as recipes with --out).
WORST_DRAWS = 3


def normalised_error(run: RunRecord, T_window: float, F_window: float) -> float:
    """The run's peak error as a fraction of its quality window (inf if it stopped)."""
    if run.error:
        return math.inf
    return max(run.peak_T_degC / T_window, run.peak_F_N / F_window)


def _badness(run: RunRecord, T_window: float, F_window: float) -> tuple[int, int, float]:
    return (
        0 if run.ok else 1,
        0 if run.linear_stable and not run.error else 1,
        normalised_error(run, T_window, F_window),
    )


@dataclass(frozen=True)
class BadRun:
    """A run whose weld verdict is not clean: the draw to replay and why."""

    draw: int
    scenario: str
    label: str  # runaway | abort P03 | ... (fswmpc.verdict.WeldVerdict.label's words)
    problems: tuple[str, ...]
    kinds: tuple[str, ...] = ()  # fswmpc.verdict.WeldVerdict.kinds

    def allowed(self, allow: tuple[str, ...]) -> bool:
        """Every problem of the run is one ``allow`` accepts (:func:`fswmpc.verdict.allowed`)."""
        from fswmpc.verdict import allowed

        return bool(self.kinds) and all(allowed(k, allow) for k in self.kinds)

    def as_dict(self) -> dict[str, Any]:
        return {
            "draw": self.draw,
            "scenario": self.scenario,
            "verdict": self.label,
            "problems": list(self.problems),
            "kinds": list(self.kinds),
        }


def verdict_label(verdict: dict[str, Any]) -> str:
    """A kept verdict's short word (as :attr:`fswmpc.verdict.WeldVerdict.label`)."""
    if verdict.get("ok"):
        return "ok"
    if verdict.get("runaway"):
        return "runaway"
    if verdict.get("abort_rule"):
        return f"abort {verdict['abort_rule']}"
    kinds = verdict.get("kinds") or []
    return kinds[0] if kinds else "bad"


@dataclass(frozen=True)
class ControllerSummary:
    controller: str
    runs: int
    ok: float  # fraction of runs with a clean weld verdict (fswmpc.verdict)
    runaway: float  # fraction of runs that ran away
    would_abort: float  # fraction of runs the live supervisor would have aborted
    linear_stable: float  # fraction of runs whose linear closed loop is stable
    inside: float
    violation_free: float
    stats: dict[str, dict[str, float]]  # metric -> {median, p90, worst}
    per_scenario: dict[str, dict[str, float]]  # scenario -> {stable, inside, violation_free, worst_T, worst_F}
    worst_case: float  # score item 2
    iae_median: float  # score item 3
    effort_median: float  # score item 4
    least_damping: float  # over all draws
    worst_draws: tuple[tuple[int, str, float], ...]  # (draw, scenario, normalised error)
    bad_runs: tuple[BadRun, ...] = ()  # every run with a bad verdict, in draw order

    @property
    def clean(self) -> bool:
        """No run of any draw has a bad weld verdict."""
        return self.runs > 0 and not self.bad_runs

    def acceptable(self, allow: tuple[str, ...] = ()) -> bool:
        """Clean, or every bad run's problems are ones ``allow`` accepts (``select --allow``)."""
        return self.runs > 0 and all(b.allowed(allow) for b in self.bad_runs)

    def score_key(self) -> tuple[float, float, float, float, float]:
        return (-self.ok, -self.inside, self.worst_case, self.iae_median, self.effort_median)

    def verdict_counts(self) -> str:
        """The verdict counts in words: '60 of 60 runs ok' or '58 of 60 runs ok, 2 runaways (draws 4, 11)...'."""
        n_ok = self.runs - len(self.bad_runs)
        text = f"{n_ok} of {self.runs} runs ok"
        kinds: dict[str, list[int]] = {}
        for b in self.bad_runs:
            kinds.setdefault(b.label, []).append(b.draw)
        for label, draws in kinds.items():
            d = sorted(set(draws))
            text += f", {len(draws)} {label} (draw{'s' if len(d) > 1 else ''} {', '.join(map(str, d))})"
        return text

    def as_dict(self) -> dict[str, Any]:
        return {
            "controller": self.controller,
            "runs": self.runs,
            "fraction_ok": self.ok,
            "fraction_runaway": self.runaway,
            "fraction_would_abort": self.would_abort,
            "fraction_linear_stable": self.linear_stable,
            "fraction_inside_windows": self.inside,
            "fraction_violation_free": self.violation_free,
            "metrics": self.stats,
            "scenarios": self.per_scenario,
            "score": {
                "fraction_ok": self.ok,
                "fraction_inside_windows": self.inside,
                "worst_normalised_error": _finite(self.worst_case),
                "median_normalised_iae": _finite(self.iae_median),
                "median_actuator_effort": _finite(self.effort_median),
            },
            "least_damping": self.least_damping,
            "worst_draws": [{"draw": d, "scenario": s, "normalised_error": _finite(e)} for d, s, e in self.worst_draws],
            "bad_runs": [b.as_dict() for b in self.bad_runs],
        }


def _finite(x: float) -> float | None:
    return None if not math.isfinite(x) else x


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, float)
    if len(a) == 0:
        return {"median": math.nan, "p90": math.nan, "worst": math.nan}
    return {"median": float(np.median(a)), "p90": float(np.percentile(a, 90)), "worst": float(np.max(a))}


def summarize(result: SweepResult) -> list[ControllerSummary]:
    """One summary per controller, in the order of the sweep's controllers."""
    from fswmpc.metrics import scenario_purpose
    from fswmpc.scenarios import get_scenario

    recipe = result.spec.recipe()
    weld = recipe.weld
    Tw, Fw = weld.T_window_degC, weld.F_window_N
    purposes = {sc: scenario_purpose(get_scenario(sc, recipe)) for sc in result.spec.scenarios}
    out = []
    for name in result.spec.controllers:
        runs = [r for r in result.runs if r.controller == name]
        n = max(len(runs), 1)
        ok = [r for r in runs if not r.error]
        stats = {k: _stats([r.metrics[k] for r in ok]) for k in RUN_METRICS}
        stats["window_excursion_s"] = _stats([r.excursion_s for r in ok])
        stats["peak_T_degC"] = _stats([r.peak_T_degC for r in ok])
        stats["peak_F_N"] = _stats([r.peak_F_N for r in ok])
        stats["actuator_effort"] = _stats([r.effort for r in ok])
        per_sc = {}
        for sc in result.spec.scenarios:
            rs = [r for r in runs if r.scenario == sc]
            m = max(len(rs), 1)
            per_sc[sc] = {
                "purpose": purposes.get(sc, ""),
                "ok": sum(r.ok for r in rs) / m,
                "runaway": sum(r.runaway for r in rs) / m,
                "would_abort": sum(r.would_abort for r in rs) / m,
                "linear_stable": sum(r.linear_stable and not r.error for r in rs) / m,
                "inside": sum(r.inside for r in rs) / m,
                "violation_free": sum(r.violation_free for r in rs) / m,
                "worst_peak_T_degC": max((r.peak_T_degC for r in rs if not r.error), default=math.nan),
                "worst_peak_F_N": max((r.peak_F_N for r in rs if not r.error), default=math.nan),
            }
        by_draw: dict[int, RunRecord] = {}
        for r in runs:
            if r.draw not in by_draw or _badness(r, Tw, Fw) > _badness(by_draw[r.draw], Tw, Fw):
                by_draw[r.draw] = r
        ranked = sorted(by_draw.values(), key=lambda r: _badness(r, Tw, Fw), reverse=True)
        unstable = any(not r.linear_stable or r.error for r in runs)
        worst_case = math.inf if unstable else max((normalised_error(r, Tw, Fw) for r in runs), default=math.nan)
        out.append(
            ControllerSummary(
                controller=name,
                runs=len(runs),
                ok=sum(r.ok for r in runs) / n,
                runaway=sum(r.runaway for r in runs) / n,
                would_abort=sum(r.would_abort for r in runs) / n,
                linear_stable=sum(r.linear_stable and not r.error for r in runs) / n,
                inside=sum(r.inside for r in runs) / n,
                violation_free=sum(r.violation_free for r in runs) / n,
                stats=stats,
                per_scenario=per_sc,
                worst_case=worst_case,
                iae_median=float(np.median([r.metrics["iae_T"] / Tw + r.metrics["iae_F"] / Fw for r in ok]))
                if ok
                else math.inf,
                effort_median=float(np.median([r.effort for r in ok])) if ok else math.inf,
                least_damping=min((r.damping for r in runs), default=math.nan),
                worst_draws=tuple((r.draw, r.scenario, normalised_error(r, Tw, Fw)) for r in ranked[:WORST_DRAWS]),
                bad_runs=tuple(
                    BadRun(
                        r.draw,
                        r.scenario,
                        verdict_label(r.verdict),
                        tuple(r.verdict.get("problems", ())),
                        tuple(r.verdict.get("kinds", ())),
                    )
                    for r in runs
                    if not r.ok
                ),
            )
        )
    return out


def ranking(summaries: list[ControllerSummary]) -> list[ControllerSummary]:
    """Best first, by the score (module docstring)."""
    return sorted(summaries, key=ControllerSummary.score_key)


def draw_recipe_text(spec: SweepSpec, index: int, why: str, scenario: str = "all") -> str:
    """Draw ``index`` as a recipe: the sweep's recipe with ``[plant]`` (and the noise seed) of the draw.

    ``fswmpc simulate --recipe FILE`` and ``fswmpc compare --recipe FILE`` replay it exactly. The
    text is the sweep's recipe file with its comments (:mod:`fswmpc.recipe.writing`).
    """
    from fswmpc.recipe.writing import derived_recipe_text

    base = spec.recipe()
    recipe = plant_recipe(base, spec, index)
    table = {k: v for k, v in spec.recipe_table.items()}
    table["plant"] = {k: getattr(recipe.plant, k) for k in MODEL_KEYS}
    table["cell"] = {**spec.recipe_table.get("cell", {}), "seed": recipe.cell.seed}
    notes = (
        "[plant] is the drawn plant and [cell] seed its sensor noise; the controllers keep [model].",
        f"Replay: fswmpc compare --recipe THIS_FILE --scenario {scenario}",
    )
    why = f"draw {index} of a robustness sweep (seed {spec.seed}): {why}"
    return derived_recipe_text(table, base, why, notes)


def write_worst_draws(result: SweepResult, summaries: list[ControllerSummary], out_dir: Path) -> list[Path]:
    """Each controller's worst draws as recipes in ``out_dir`` (``worst-<controller>-<rank>.toml``)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for s in summaries:
        for rank, (draw, scenario, err) in enumerate(s.worst_draws, 1):
            path = out_dir / f"worst-{s.controller}-{rank}.toml"
            why = f"{s.controller}'s worst draw no. {rank}, error {err:.2f} windows on {scenario}"
            path.write_text(draw_recipe_text(result.spec, draw, why, scenario))
            paths.append(path)
    return paths


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float as None (JSON has no inf or nan)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def sweep_json(result: SweepResult, summaries: list[ControllerSummary]) -> dict[str, Any]:
    """The sweep as JSON-ready data: its specification, the summaries, the ranking, every run."""
    spec = result.spec
    return json_safe(
        {
            "recipe": spec.source,
            "seed": spec.seed,
            "samples": spec.samples,
            "draws_finished": len(result.draws),
            "interrupted": result.interrupted,
            "controllers": list(spec.controllers),
            "scenarios": list(spec.scenarios),
            "workers": result.workers,
            "wall_s": result.wall_s,
            "summary": [s.as_dict() for s in summaries],
            "ranking": [s.controller for s in ranking(summaries)],
            "draws": [
                {
                    "draw": d.index,
                    "plant": d.plant,
                    "noise_seed": d.noise_seed,
                    "runs": [{k: v for k, v in r.as_dict().items() if k != "draw"} for r in d.runs],
                }
                for d in result.draws
            ],
        }
    )
