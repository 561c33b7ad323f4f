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

A task is a chunk of draws run together by the batched engine (:mod:`fswmpc.batch`, the
default), or one draw run by the per-draw simulator (``engine="single"``, the reference).
A draw's result depends only on the sweep's specification and the draw's index, so a sweep
gives the same figures in one process, on every local core, or on a Dask cluster, and a
sweep cut short keeps every task that finished.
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


def run_record(index: int, name: str, sc_name: str, lin, res, recipe: Recipe, error: str = "") -> RunRecord:
    """One run's record from its result (the per-draw simulator's :class:`fswmpc.loop.SimResult` or
    the batched engine's :class:`fswmpc.batch.BatchRun`: both carry a trace, metrics and a verdict),
    or, with ``error``, of a run that stopped. ``lin``: the draw's linear verdict."""
    from fswmpc.metrics import actuator_effort, window_figures
    from fswmpc.verdict import stopped_verdict

    if error:  # the run stopped (e.g. the plant left every bound): counted unstable
        inf, why = math.inf, error[:200]
        verdict = _run_verdict(stopped_verdict(recipe, why))
        return RunRecord(index, name, sc_name, False, lin.radius, lin.damping, inf, inf, inf, inf, {}, why, verdict)
    m = res.metrics.as_dict()
    w = window_figures(res.trace)
    return RunRecord(
        index,
        name,
        sc_name,
        lin.stable,
        lin.radius,
        lin.damping,
        w.excursion_s,
        w.peak_T_degC,
        w.peak_F_N,
        actuator_effort(res.trace),
        {k: m[k] for k in RUN_METRICS},
        verdict=_run_verdict(res.verdict),
    )


def linear_verdicts(base: Recipe, recipe: Recipe, spec: SweepSpec) -> dict:
    """The draw's linear verdict per (controller, scenario) (:func:`fswmpc.robustness.linear.linear_verdict`),
    computed once per closed-loop combination."""
    from fswmpc.robustness.linear import linear_verdict
    from fswmpc.scenarios import get_scenario

    by_loops: dict = {}
    out = {}
    for name in spec.controllers:
        for sc_name in spec.scenarios:
            sc = get_scenario(sc_name, recipe)
            loops = (sc.temperature_loop, sc.force_loop)
            if (name, loops) not in by_loops:
                by_loops[name, loops] = linear_verdict(base, name, recipe.plant, loops)
            out[name, sc_name] = by_loops[name, loops]
    return out


def run_draw(spec: SweepSpec, index: int) -> DrawResult:
    """Every controller on every scenario against plant number ``index`` (one task of the per-draw engine)."""
    one_blas_thread()  # also on a Dask worker (cheap when already set)
    from fswmpc.loop import simulate
    from fswmpc.scenarios import get_scenario

    base = spec.recipe()
    recipe = plant_recipe(base, spec, index)
    lin = linear_verdicts(base, recipe, spec)
    runs = []
    for name in spec.controllers:
        for sc_name in spec.scenarios:
            try:
                res = simulate(recipe, get_scenario(sc_name, recipe), name)
            except RuntimeError as exc:  # the run stopped (e.g. the plant left every bound)
                runs.append(run_record(index, name, sc_name, lin[name, sc_name], None, recipe, str(exc)))
                continue
            runs.append(run_record(index, name, sc_name, lin[name, sc_name], res, recipe))
    return _draw_result(index, recipe, runs)


def _draw_result(index: int, recipe: Recipe, runs: list[RunRecord]) -> DrawResult:
    plant = {k: getattr(recipe.plant, k) for k in MODEL_KEYS}
    return DrawResult(index, plant, recipe.cell.seed, tuple(runs))


def run_chunk(spec: SweepSpec, indices: tuple[int, ...]) -> list[DrawResult]:
    """Every controller on every scenario against the plants ``indices``, run as one batch (one task
    of the batched engine, :mod:`fswmpc.batch`): the same records as :func:`run_draw` gives each."""
    one_blas_thread()
    from fswmpc.batch import BatchCell, simulate_batch
    from fswmpc.scenarios import get_scenario

    base = spec.recipe()
    recipes = [plant_recipe(base, spec, i) for i in indices]
    lin = [linear_verdicts(base, r, spec) for r in recipes]
    runs: dict[tuple[int, str, str], RunRecord] = {}
    for sc_name in spec.scenarios:
        sc = get_scenario(sc_name, recipes[0])
        cell = BatchCell(recipes, sc)  # one plant set-up and noise for every controller
        for name in spec.controllers:
            for i, res in enumerate(simulate_batch(recipes, sc, name, cell=cell)):
                rec = run_record(indices[i], name, sc_name, lin[i][name, sc_name], res, recipes[i], res.error)
                runs[i, name, sc_name] = rec
        del cell
    return [
        _draw_result(idx, recipes[i], [runs[i, c, s] for c in spec.controllers for s in spec.scenarios])
        for i, idx in enumerate(indices)
    ]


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

#: The engines a sweep can run on: ``batched`` (:mod:`fswmpc.batch`, a task is a chunk of draws run
#: together) and ``single`` (the per-draw simulator, :func:`fswmpc.loop.simulate`, a task is a draw).
ENGINES = ("batched", "single")
#: Draws per task of the batched engine at most: about 1 MB of sensor noise each per scenario, so a
#: worker's memory stays bounded whatever the sweep's size.
CHUNK_MAX = 50


def chunks(samples: int, workers: int, chunk: int | None = None) -> list[tuple[int, ...]]:
    """The batched engine's tasks: draws 0..samples-1 in consecutive chunks, at least two per worker
    (so a worker that finishes early takes the next) and at most :data:`CHUNK_MAX` draws each."""
    size = chunk or max(1, min(CHUNK_MAX, math.ceil(samples / (2 * max(workers, 1)))))
    return [tuple(range(i, min(i + size, samples))) for i in range(0, samples, size)]


def run_sweep(
    spec: SweepSpec,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
    engine: str = "batched",
    chunk: int | None = None,
) -> SweepResult:
    """Run every draw: on the Dask cluster at ``scheduler`` (``tcp://host:port``), else on
    ``workers`` local processes (default: every core; 1 runs in this process). ``engine``: one of
    :data:`ENGINES`; ``chunk``: draws per batched task (default: :func:`chunks`)."""
    import os
    import time

    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, not {engine!r}")
    t0 = time.perf_counter()
    result = SweepResult(spec)
    n = workers or os.cpu_count() or 1
    if engine == "batched":
        fn, tasks = run_chunk, chunks(spec.samples, 4 if scheduler else n, chunk)
    else:
        fn, tasks = _one_draw, [(i,) for i in range(spec.samples)]
    spec.recipe()  # a bad recipe fails here, once, not in every worker
    try:
        if scheduler:
            result.workers = f"dask {scheduler}"
            _collect(result, _dask_results(spec, fn, tasks, scheduler), progress)
        else:
            result.workers = f"{n} local process{'es' if n > 1 else ''}"
            source = _serial_results(spec, fn, tasks) if n == 1 else _pool_results(spec, fn, tasks, n)
            _collect(result, source, progress)
    except KeyboardInterrupt:
        result.interrupted = True
    result.draws.sort(key=lambda d: d.index)
    result.wall_s = time.perf_counter() - t0
    return result


def _one_draw(spec: SweepSpec, indices: tuple[int, ...]) -> list[DrawResult]:
    """The per-draw engine's task: one draw (as a list, like a batched task's)."""
    return [run_draw(spec, i) for i in indices]


def _collect(result: SweepResult, source: Iterable[list[DrawResult]], progress: Progress | None) -> None:
    total = result.spec.samples
    for draws in source:
        result.draws.extend(draws)
        if progress is not None:
            progress(len(result.draws), total)


def _serial_results(spec: SweepSpec, fn, tasks: list[tuple[int, ...]]) -> Iterable[list[DrawResult]]:
    for task in tasks:
        yield fn(spec, task)


def _pool_results(spec: SweepSpec, fn, tasks: list[tuple[int, ...]], n: int) -> Iterable[list[DrawResult]]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # fork: workers start at once with fswmpc imported; every worker is created by the
    # submits below, before the caller's progress display can start a thread
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context(method), initializer=_worker_init) as pool:
        futures = [pool.submit(fn, spec, task) for task in tasks]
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


def _dask_results(spec: SweepSpec, fn, tasks: list[tuple[int, ...]], scheduler: str) -> Iterable[list[DrawResult]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise RuntimeError(
            "--scheduler needs dask.distributed: pip install 'fswmpc[dask]' (or 'dask[distributed]')"
        ) from None
    with Client(scheduler, timeout="10s") as client:
        futures = client.map(fn, [spec] * len(tasks), tasks, pure=False)
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.cancel(futures)
