"""One controller on one scenario against N drawn plants, advanced together: :func:`simulate_batch`.

The loop is the per-draw simulator's (:func:`fswmpc.loop.simulate`, through
:func:`fswmpc.runtime.run.run_weld` in virtual time) for every draw at once: at each
control instant the plants advance to it, the sensors are averaged over the last
revolution, the controllers step, the guard limits, the commands are sent. Each draw then
gets the per-draw simulator's record (a :class:`fswmpc.trace.Trace` with
:data:`fswmpc.loop.TRACE_FIELDS`), so its metrics are :func:`fswmpc.metrics.compute_metrics`
and its verdict :func:`fswmpc.verdict.weld_verdict`, with what the supervisor would have
done replayed from the record (:mod:`fswmpc.batch.supervision`) for the draws a vectorised
screen cannot show it leaves alone (:mod:`fswmpc.batch.screen`), the others' record empty.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fswmpc.batch.cell import BatchCell
from fswmpc.batch.laws import BatchTick, PerDrawLaw, make_batch_law
from fswmpc.batch.screen import COLUMNS, quiet_draws
from fswmpc.batch.supervision import observed_decisions
from fswmpc.loop import TRACE_FIELDS
from fswmpc.metrics import Metrics, compute_metrics
from fswmpc.recipe import Recipe
from fswmpc.runtime.control import plan_for
from fswmpc.runtime.run import period_count
from fswmpc.scenarios import Scenario
from fswmpc.trace import Trace


@dataclass(frozen=True)
class BatchRun:
    """One draw of a batch: what :class:`fswmpc.loop.SimResult` holds of a per-draw run."""

    trace: Trace
    metrics: Metrics | None
    observed: tuple[tuple[float, str, str], ...]
    error: str = ""  # why the run stopped ("" if it finished), as the per-draw simulator's RuntimeError

    @functools.cached_property
    def verdict(self):
        """What this run would have done to a weld (:func:`fswmpc.verdict.weld_verdict`)."""
        from fswmpc.verdict import weld_verdict

        return weld_verdict(self.trace, self.observed)


class _Record:
    """The control-period columns of every draw, (periods, N) each."""

    def __init__(self, n_periods: int, N: int):
        self.cols = {k: np.full((n_periods, N), math.nan) for k in TRACE_FIELDS}
        self.degraded: list[tuple[int, str] | None] = [None] * N

    def period(self, k: int, values: dict[str, np.ndarray | float], tick: BatchTick) -> None:
        for name, v in values.items():
            self.cols[name][k] = v
        for i, why in enumerate(tick.degraded):
            if why and self.degraded[i] is None:
                self.degraded[i] = (k, why)

    def trace(self, i: int, scenario: Scenario, recipe: Recipe, controller: str, n: int) -> Trace:
        return Trace({k: v[:n, i] for k, v in self.cols.items()}, scenario, recipe, controller)


def simulate_batch(
    recipes: Sequence[Recipe],
    scenario: Scenario,
    controller: str = "integral",
    *,
    feedback: str = "probe",
    cell: BatchCell | None = None,
    supervise: bool = True,
    vectorised: bool = True,
) -> list[BatchRun]:
    """``controller`` on ``scenario`` against every draw's plant (``recipes[i]``: its ``[plant]`` and
    noise seed); the runs in draw order. ``cell``: a prepared :class:`BatchCell` of these recipes
    (a copy is run, so one cell serves every controller of a sweep). ``supervise``: replay the
    supervisor for the verdict. ``vectorised=False`` runs even the vectorised laws one instance per
    draw (the agreement tests' check of the laws)."""
    base = recipes[0]
    cell = (cell or BatchCell(recipes, scenario)).copy()
    plan = plan_for(scenario, base, feedback)
    law = make_batch_law(controller, recipes, plan, vectorised)
    Ts = base.control_period_s
    n = period_count(scenario.duration_s, Ts)
    rec = _Record(n, len(recipes))
    law.start(cell.measure(0.0))
    for k in range(n):
        t = k * Ts
        cell.advance_to(t)
        meas = cell.measure(t)
        T_true, F_true = cell.truth()
        tick = law.step(meas)
        cell.command(t, tick.rpm_cmd, tick.z_cmd_mm)
        T_meas = meas.T_probe_degC if plan.feedback == "probe" else meas.T_shoulder_degC
        values = {
            "t_s": t,
            "T_ref_degC": plan.T_ref.value(t),
            "F_ref_N": plan.F_ref.value(t),
            "T_degC": T_meas,
            "T_probe_degC": meas.T_probe_degC,
            "T_shoulder_degC": meas.T_shoulder_degC,
            "F_N": meas.F_N,
            "rpm_cmd": tick.rpm_cmd,
            "z_cmd_mm": tick.z_cmd_mm,
            "rpm_ctrl": tick.rpm_ctrl,
            "z_ctrl_mm": tick.z_ctrl_mm,
            "rpm_applied": meas.rpm_applied,
            "z_applied_mm": meas.z_applied_mm,
            "T_true_degC": T_true,
            "F_true_N": F_true,
            "step_ms": tick.step_ms,
            "solve_ms": tick.solve_ms,
            "guard_acted": tick.guard_acted,
            "fallback": tick.fallback,
            "position_mm": meas.position_mm,
            "rpm_ff": tick.rpm_ff,
            "z_ff_mm": tick.z_ff_mm,
        }
        rec.period(k, values, tick)
    failed = law.failed if isinstance(law, PerDrawLaw) else [""] * len(recipes)
    name = law.name
    # the draws the supervisor provably leaves alone need no replay (fswmpc.batch.screen)
    quiet = quiet_draws(recipes, {c: rec.cols[c] for c in COLUMNS}, rec.degraded) if supervise else None
    return [_finish(rec, i, scenario, r, name, n, failed[i], supervise and not quiet[i]) for i, r in enumerate(recipes)]


def _finish(
    rec: _Record, i: int, scenario: Scenario, recipe: Recipe, name: str, n: int, failed: str, replay: bool
) -> BatchRun:
    """Draw ``i``'s record, metrics and (with ``replay``) supervisor decisions; without, none."""
    tr = rec.trace(i, scenario, recipe, name, n)
    if failed or not np.isfinite(tr["rpm_cmd"]).all():
        why = failed or "the commands became non-finite (the plant left every bound)"
        return BatchRun(tr, None, (), f"simulation of {scenario.name} stopped: {why}")
    observed = observed_decisions(recipe, scenario, tr, rec.degraded[i]) if replay else ()
    return BatchRun(tr, compute_metrics(tr), observed)
