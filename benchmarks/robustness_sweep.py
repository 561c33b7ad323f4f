"""Wall time of a robustness sweep on both engines: N draws x every closed-loop scenario x three controllers.

Runs, in one process and on the same workers, per controller: the sweep of ``--samples`` draws
on the batched engine (:mod:`fswmpc.batch`, the default of ``fswmpc robustness``), then the first
``--serial`` draws on the per-draw simulator (``--engine single``, the reference), and reports
each engine's cost per draw per controller, their ratio for the whole sweep, that the draws both
engines ran agree (the records' metrics to 1e-6), the peak memory of a worker, and the sweep's
own figures (the acceptance of the robustness study). The issue's targets: 200 draws x 3
controllers x 9 scenarios within 60 s on 2 cores, a ratio single / batched of at least 9,
1000 draws within 1 GiB (``--memory 1000`` runs that sweep's largest task alone and reports it).

    python benchmarks/robustness_sweep.py                  # 200 draws, paper recipe
    python benchmarks/robustness_sweep.py --samples 20 --serial 4 --scenarios fig22,fig29,corner
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fswmpc.commands.robustness import format_summary, scenario_list  # noqa: E402
from fswmpc.recipe import load_recipe, recipe_path  # noqa: E402
from fswmpc.robustness.summary import summarize  # noqa: E402
from fswmpc.robustness.sweep import SweepResult, SweepSpec, chunks, run_chunk, run_sweep  # noqa: E402
from fswmpc.scenarios import get_scenario  # noqa: E402
from fswmpc.schema import load_toml  # noqa: E402
from fswmpc.threads import one_blas_thread  # noqa: E402


def cpu_s() -> float:
    """CPU seconds of this process and its finished workers so far: a cost a shared machine's load
    inflates far less than wall time (a sweep's pool is shut down, so its workers are counted)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def peak_mib() -> tuple[float, float]:
    """(this process's, the largest finished worker's) peak resident memory [MiB] so far."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return own, kids


def agree(a, b) -> bool:
    """The draws both engines ran have the same records (metrics to 1e-6 relative, same verdicts)."""
    for da, db in zip(a.draws, b.draws, strict=False):
        for ra, rb in zip(da.runs, db.runs, strict=True):
            if ra.ok != rb.ok or ra.verdict.get("kinds") != rb.verdict.get("kinds"):
                return False
            for k, v in rb.metrics.items():
                if not math.isclose(ra.metrics[k], v, rel_tol=1e-6, abs_tol=1e-6):
                    return False
    return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recipe", default=None)
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--serial", type=int, default=10, help="draws run on the per-draw engine (default 10)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenarios", default="all")
    ap.add_argument("--controllers", default="integral,smith,mpc")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--memory", type=int, default=0, help="also run the largest task of a sweep of N draws alone")
    args = ap.parse_args(argv)
    one_blas_thread()
    recipe = load_recipe(args.recipe)
    scenarios, skipped = scenario_list(args.scenarios, recipe)
    for name, why in skipped.items():
        print(f"note: {name} left out: {why}")
    controllers = tuple(args.controllers.split(","))
    table = load_toml(recipe_path(args.recipe))
    workers = args.workers or os.cpu_count() or 1
    load = os.getloadavg()
    print(f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    simulated_s = sum(get_scenario(s, recipe).duration_s for s in scenarios)
    cost = {"batched": {}, "single": {}}
    cpu = {"batched": {}, "single": {}}
    results = {}
    for engine, samples in (("batched", args.samples), ("single", args.serial)):
        for c in controllers:
            spec = SweepSpec(table, recipe.source, (c,), scenarios, samples, args.seed)
            t0, c0 = time.perf_counter(), cpu_s()
            res = run_sweep(spec, workers=args.workers, scheduler=args.scheduler, engine=engine)
            wall = time.perf_counter() - t0
            cost[engine][c] = wall * workers / samples  # worker-seconds per draw (all scenarios)
            cpu[engine][c] = (cpu_s() - c0) / samples  # CPU-seconds per draw (local workers only)
            results[engine, c] = res
            print(
                f"{engine:8s} {c:12s} {samples:5d} draws x {len(scenarios)} scenarios: {wall:7.1f} s wall, "
                f"{cost[engine][c]:.3f} worker-s per draw ({simulated_s / cost[engine][c]:.0f}x real time per worker), "
                f"{cpu[engine][c]:.3f} CPU-s per draw; load {os.getloadavg()[0]:.2f}"
            )
        own, kids = peak_mib()
        print(f"  peak memory after the {engine} sweeps: this process {own:.0f} MiB, largest worker {kids:.0f} MiB")
    total_b, total_s = sum(cost["batched"].values()), sum(cost["single"].values())
    print(
        f"whole sweep per draw ({len(controllers)} controllers x {len(scenarios)} scenarios): batched "
        f"{total_b:.2f} worker-s, single {total_s:.2f} worker-s, ratio single/batched {total_s / total_b:.1f} "
        f"(target >= 9); {args.samples} draws batched: {total_b * args.samples / workers:.0f} s on {workers} workers "
        f"(target <= 60 s for 200 draws x 3 x 9 on 2 cores)"
    )
    cpu_b, cpu_s_ = sum(cpu["batched"].values()), sum(cpu["single"].values())
    print(
        f"in CPU-s per draw (less sensitive to the machine's load): batched {cpu_b:.2f}, single {cpu_s_:.2f}, "
        f"ratio {cpu_s_ / cpu_b:.1f}; per controller: "
        + ", ".join(f"{c} {cpu['single'][c] / cpu['batched'][c]:.1f}" for c in controllers)
    )
    same = all(agree(results["batched", c], results["single", c]) for c in controllers)
    print(f"the first {args.serial} draws agree between the engines: {same}")
    load = os.getloadavg()
    print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    first = results["batched", controllers[0]]
    draws = [
        dataclasses.replace(d, runs=tuple(r for c in controllers for r in results["batched", c].draws[i].runs))
        for i, d in enumerate(first.draws)
    ]
    print(format_summary(summarize(SweepResult(dataclasses.replace(first.spec, controllers=controllers), draws))))
    if args.memory:
        spec = SweepSpec(table, recipe.source, controllers, scenarios, args.memory, args.seed)
        task = max(chunks(args.memory, workers), key=len)
        t0 = time.perf_counter()
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        run_chunk(spec, task)
        after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        print(
            f"memory: the largest task of {args.memory} draws ({len(task)} draws) ran in "
            f"{time.perf_counter() - t0:.0f} s, peak {after:.0f} MiB in this process (was {before:.0f}); "
            f"{workers} workers: about {after * workers:.0f} MiB for the sweep (target 1024)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
