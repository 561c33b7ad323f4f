"""Monte-Carlo robustness sweep: the controllers against plants drawn from ``[uncertainty]``.

Each draw is one plant (:meth:`fswmpc.recipe.uncertainty.Uncertainty.draw_at`); the
controllers keep the recipe's ``[model]``. For every draw, each chosen controller runs
each chosen scenario in the simulated cell (the same loop, cell and metrics as
``fswmpc simulate``), with one sensor-noise seed per draw shared by all controllers,
so they meet the same plant, noise and disturbances. Every run carries its weld verdict
(:mod:`fswmpc.verdict`: what the live supervisor would have done, a runaway, the peak
process temperature...), the judgement of the nonlinear closed loop; ``linear_stable`` is
only the linear closed loop's (:mod:`fswmpc.robustness.linear`), which a runaway into the
softening never shows.

A draw is one task. Its result depends only on the sweep's specification and the draw's
index, so a sweep gives the same figures in one process, on every local core, or on a
Dask cluster, and a sweep cut short keeps every draw that finished.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fswmpc.recipe import Recipe, recipe_from_dict
from fswmpc.recipe.uncertainty import MODEL_KEYS
from fswmpc.threads import one_blas_thread

#: Per-run figures kept from :class:`fswmpc.metrics.Metrics` (all "smaller is better").
RUN_METRICS = (
    "max_abs_err_T",
    "max_abs_err_F",
    "iae_T",
    "iae_F",
    "time_outside_T_s",
    "time_outside_F_s",
    "limit_hits",
    "limit_violations",
    "fallback_steps",
)


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs. Plain data (the recipe as its TOML table), so it travels to any worker."""

    recipe_table: dict[str, Any]
    source: str
    controllers: tuple[str, ...]
    scenarios: tuple[str, ...]
    samples: int
    seed: int

    def recipe(self) -> Recipe:
        return _recipe_cached(self)

    @property
    def key(self) -> str:
        """A digest of everything that decides the results (a sweep's identity in its output)."""
        import json

        text = json.dumps([self.recipe_table, self.controllers, self.scenarios, self.seed], sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


_RECIPES: dict[str, Recipe] = {}


def _recipe_cached(spec: SweepSpec) -> Recipe:
    key = spec.key
    if key not in _RECIPES:
        _RECIPES[key] = recipe_from_dict(spec.recipe_table, spec.source)
    return _RECIPES[key]


@dataclass(frozen=True)
class RunRecord:
    """One controller on one scenario against one drawn plant."""

    draw: int
    controller: str
    scenario: str
    linear_stable: bool  # the linear closed loop of the scenario's loops (fswmpc.robustness.linear)
    radius: float  # spectral radius of the linear closed loop
    damping: float  # least damping ratio of the linear closed loop
    excursion_s: float  # time outside the quality windows (fswmpc.metrics.window_figures)
    peak_T_degC: float  # largest temperature error where the windows apply
    peak_F_N: float  # largest force error there
    effort: float  # actuator effort (fswmpc.metrics.actuator_effort)
    metrics: dict[str, float]
    error: str = ""  # the simulation stopped (with this reason); counted unstable
    #: the weld verdict (fswmpc.verdict.WeldVerdict.as_dict without its events): what the run
    #: would have done to a weld
    verdict: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """The weld verdict is clean (and the run finished)."""
        return self.error == "" and bool(self.verdict.get("ok", False))

    @property
    def runaway(self) -> bool:
        return bool(self.verdict.get("runaway", False))

    @property
    def would_abort(self) -> bool:
        return bool(self.verdict.get("would_abort", False))

    @property
    def inside(self) -> bool:
        return self.error == "" and self.excursion_s == 0.0

    @property
    def violation_free(self) -> bool:
        return self.error == "" and self.metrics.get("limit_violations", 0) == 0

    def as_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "inside": self.inside, "violation_free": self.violation_free}


def _run_verdict(v) -> dict[str, Any]:
    """A run's verdict as kept in a sweep (its events are in its problems' words)."""
    return {k: x for k, x in v.as_dict().items() if k != "events"}


@dataclass(frozen=True)
class DrawResult:
    index: int
    plant: dict[str, float]
    noise_seed: int
    runs: tuple[RunRecord, ...]


def noise_seed(seed: int, index: int) -> int:
    """The sensor-noise seed of draw ``index`` (shared by every controller of that draw)."""
    return int(np.random.SeedSequence(entropy=seed, spawn_key=(index, 1)).generate_state(1)[0])


def plant_recipe(recipe: Recipe, spec: SweepSpec, index: int) -> Recipe:
    """The recipe whose simulated plant (and noise) is draw ``index``; the controllers keep ``[model]``."""
    plant = recipe.uncertainty.draw_at(index, spec.seed)
    cell = dataclasses.replace(recipe.cell, seed=noise_seed(spec.seed, index))
    return dataclasses.replace(recipe, plant=plant, cell=cell)


def run_draw(spec: SweepSpec, index: int) -> DrawResult:
    """Every controller on every scenario against plant number ``index`` (one task)."""
    one_blas_thread()  # also on a Dask worker (cheap when already set)
    from fswmpc.loop import simulate
    from fswmpc.metrics import actuator_effort, window_figures
    from fswmpc.robustness.linear import linear_verdict
    from fswmpc.scenarios import get_scenario
    from fswmpc.verdict import stopped_verdict

    base = spec.recipe()
    recipe = plant_recipe(base, spec, index)
    runs = []
    verdicts: dict[tuple[str, tuple[bool, bool]], Any] = {}
    for name in spec.controllers:
        for sc_name in spec.scenarios:
            sc = get_scenario(sc_name, recipe)
            loops = (sc.temperature_loop, sc.force_loop)
            if (name, loops) not in verdicts:
                verdicts[name, loops] = linear_verdict(base, name, recipe.plant, loops)
            v = verdicts[name, loops]
            try:
                res = simulate(recipe, sc, name)
            except RuntimeError as exc:  # the run stopped (e.g. the plant left every bound)
                inf, why = math.inf, str(exc)[:200]
                verdict = _run_verdict(stopped_verdict(recipe, why))
                runs.append(
                    RunRecord(index, name, sc_name, False, v.radius, v.damping, inf, inf, inf, inf, {}, why, verdict)
                )
                continue
            m = res.metrics.as_dict()
            w = window_figures(res.trace)
            runs.append(
                RunRecord(
                    index,
                    name,
                    sc_name,
                    v.stable,
                    v.radius,
                    v.damping,
                    w.excursion_s,
                    w.peak_T_degC,
                    w.peak_F_N,
                    actuator_effort(res.trace),
                    {k: m[k] for k in RUN_METRICS},
                    verdict=_run_verdict(res.verdict),
                )
            )
    plant = {k: getattr(recipe.plant, k) for k in MODEL_KEYS}
    return DrawResult(index, plant, recipe.cell.seed, tuple(runs))


@dataclass
class SweepResult:
    """The finished draws of a sweep, in draw order (whatever order they finished in)."""

    spec: SweepSpec
    draws: list[DrawResult] = field(default_factory=list)
    interrupted: bool = False
    workers: str = ""
    wall_s: float = 0.0

    @property
    def runs(self) -> list[RunRecord]:
        return [r for d in self.draws for r in d.runs]


Progress = Callable[[int, int], None]


def run_sweep(
    spec: SweepSpec,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
) -> SweepResult:
    """Run every draw: on the Dask cluster at ``scheduler`` (``tcp://host:port``), else on
    ``workers`` local processes (default: every core; 1 runs in this process)."""
    import os
    import time

    t0 = time.perf_counter()
    result = SweepResult(spec)
    indices = range(spec.samples)
    spec.recipe()  # a bad recipe fails here, once, not in every worker
    try:
        if scheduler:
            result.workers = f"dask {scheduler}"
            _collect(result, _dask_results(spec, indices, scheduler), progress)
        else:
            n = workers or os.cpu_count() or 1
            result.workers = f"{n} local process{'es' if n > 1 else ''}"
            source = _serial_results(spec, indices) if n == 1 else _pool_results(spec, indices, n)
            _collect(result, source, progress)
    except KeyboardInterrupt:
        result.interrupted = True
    result.draws.sort(key=lambda d: d.index)
    result.wall_s = time.perf_counter() - t0
    return result


def _collect(result: SweepResult, source: Iterable[DrawResult], progress: Progress | None) -> None:
    total = result.spec.samples
    for draw in source:
        result.draws.append(draw)
        if progress is not None:
            progress(len(result.draws), total)


def _serial_results(spec: SweepSpec, indices: Iterable[int]) -> Iterable[DrawResult]:
    for i in indices:
        yield run_draw(spec, i)


def _pool_results(spec: SweepSpec, indices: Iterable[int], n: int) -> Iterable[DrawResult]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # fork: workers start at once with fswmpc imported; every worker is created by the
    # submits below, before the caller's progress display can start a thread
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context(method), initializer=_worker_init) as pool:
        futures = [pool.submit(run_draw, spec, i) for i in indices]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()


def _worker_init() -> None:
    """A local worker: one BLAS thread, and Ctrl-C is the parent's to handle (it keeps what finished,
    cancels what has not started and lets the running draws end)."""
    import signal

    one_blas_thread()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _dask_results(spec: SweepSpec, indices: Iterable[int], scheduler: str) -> Iterable[DrawResult]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise RuntimeError(
            "--scheduler needs dask.distributed: pip install 'fswmpc[dask]' (or 'dask[distributed]')"
        ) from None
    with Client(scheduler, timeout="10s") as client:
        futures = client.map(run_draw, [spec] * len(indices), list(indices), pure=False)
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.cancel(futures)
