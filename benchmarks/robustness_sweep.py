"""Wall time of a robustness sweep: N draws x every closed-loop scenario x three controllers.

Runs the sweep of ``fswmpc robustness`` on every local core (or ``--scheduler``), then the
first ``--serial`` draws one by one in this process (what a sweep without workers does) and
reports both rates, the speed-up, and the sweep's own figures (the MPC's stability and limit
violations, the acceptance of the robustness study).

    python benchmarks/robustness_sweep.py                  # 200 draws, paper recipe
    python benchmarks/robustness_sweep.py --samples 50 --serial 5 --recipe cnc_mill
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fswmpc.commands.robustness import format_summary, scenario_list  # noqa: E402
from fswmpc.recipe import load_recipe, recipe_path  # noqa: E402
from fswmpc.robustness.summary import summarize  # noqa: E402
from fswmpc.robustness.sweep import SweepSpec, run_sweep  # noqa: E402
from fswmpc.scenarios import SCENARIOS  # noqa: E402
from fswmpc.schema import load_toml  # noqa: E402
from fswmpc.threads import one_blas_thread  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recipe", default=None)
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--serial", type=int, default=10, help="draws timed one by one (default 10)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None)
    args = ap.parse_args(argv)
    one_blas_thread()
    recipe = load_recipe(args.recipe)
    scenarios, skipped = scenario_list("all", recipe)
    for name, why in skipped.items():
        print(f"note: {name} left out: {why}")
    controllers = ("integral", "smith", "mpc")
    spec = SweepSpec(
        load_toml(recipe_path(args.recipe)), recipe.source, controllers, scenarios, args.samples, args.seed
    )
    runs = args.samples * len(scenarios) * len(controllers)
    simulated = args.samples * len(controllers) * sum(SCENARIOS[s].duration_s for s in scenarios)
    t0 = time.perf_counter()
    res = run_sweep(spec, workers=args.workers, scheduler=args.scheduler)
    wall = time.perf_counter() - t0
    print(
        f"sweep: {args.samples} draws x {len(scenarios)} scenarios x {len(controllers)} controllers = {runs} runs "
        f"({simulated / 3600:.1f} h of welding) in {wall:.1f} s on {res.workers} "
        f"({wall / args.samples:.3f} s per draw, {simulated / wall:.0f}x real time)"
    )
    summaries = summarize(res)
    print(format_summary(summaries))
    for s in summaries:
        unstable = s.runs - round(s.linear_stable * s.runs)
        violating = s.runs - round(s.violation_free * s.runs)
        print(
            f"  {s.controller}: unstable runs {unstable}, runs with a limit violation {violating}, "
            f"least damping {s.least_damping:.3f}"
        )
    if args.serial:
        serial_spec = SweepSpec(spec.recipe_table, spec.source, controllers, scenarios, args.serial, args.seed)
        t0 = time.perf_counter()
        one = run_sweep(serial_spec, workers=1)
        per_draw = (time.perf_counter() - t0) / args.serial
        assert one.draws == res.draws[: args.serial], "the serial draws differ from the sweep's"
        print(
            f"one by one: {per_draw:.3f} s per draw (first {args.serial} draws, identical results): "
            f"{args.samples} draws would take {per_draw * args.samples:.0f} s; "
            f"speed-up {per_draw * args.samples / wall:.2f}x"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
