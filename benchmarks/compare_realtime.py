"""Real-time factor of whole ``fswmpc compare`` runs (simulated seconds per wall-clock second).

Runs every scenario (or ``--scenario``) with each controller exactly as
``fswmpc compare`` does -- simulated cell at 1 kHz with its sensor streams,
revolution averages, controller, guard, metrics -- and prints the wall time
and the real-time factor per scenario and controller, then for the whole
comparison. A factor above 1 means faster than the weld itself.

    python benchmarks/compare_realtime.py
    python benchmarks/compare_realtime.py --scenario fig29 --repeat 3
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fswmpc.commands.compare import parse_controllers, scenarios_for  # noqa: E402
from fswmpc.loop import simulate  # noqa: E402
from fswmpc.recipe import load_recipe  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="all", help="a scenario or 'all' (default)")
    ap.add_argument("--controllers", default="integral,smith,mpc")
    ap.add_argument("--repeat", type=int, default=1, help="repeat the whole comparison (best is kept)")
    ap.add_argument("--recipe", help="recipe TOML (default: the paper's)")
    args = ap.parse_args(argv)

    recipe = load_recipe(args.recipe)
    controllers = parse_controllers(args.controllers)
    scenarios = scenarios_for(args.scenario, recipe, None)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    best: dict[tuple[str, str], float] = {}
    totals = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        for sc in scenarios:
            for c in controllers:
                w0 = time.perf_counter()
                simulate(recipe, sc, c)
                w = time.perf_counter() - w0
                key = (sc.name, c)
                best[key] = min(best.get(key, float("inf")), w)
        totals.append(time.perf_counter() - t0)
    sim_total = sum(sc.duration_s for sc in scenarios) * len(controllers)
    print(f"{'scenario':<8} {'sim s':>6}  " + "  ".join(f"{c + ' wall s':>14} {'x real':>7}" for c in controllers))
    for sc in scenarios:
        cells = []
        for c in controllers:
            w = best[(sc.name, c)]
            cells.append(f"{w:14.2f} {sc.duration_s / w:7.1f}")
        print(f"{sc.name:<8} {sc.duration_s:6.0f}  " + "  ".join(cells))
    for c in controllers:
        sim_c = sum(sc.duration_s for sc in scenarios)
        wall_c = sum(best[(sc.name, c)] for sc in scenarios)
        print(f"{c:<8}: {sim_c:.0f} s simulated in {wall_c:.2f} s, real-time factor {sim_c / wall_c:.1f}")
    t = min(totals)
    print(
        f"whole comparison ({len(scenarios)} scenarios x {len(controllers)} controllers): "
        f"{sim_total:.0f} s simulated in {t:.2f} s wall (best of {args.repeat}), "
        f"real-time factor {sim_total / t:.1f}"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
