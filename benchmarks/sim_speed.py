"""Simulation speed: real-time factor of a 60 s fig29 run with the paper's controller.

Run:  python benchmarks/sim_speed.py [--repeat 5] [--duration 60] [--scenario fig29]
Prints the wall time of each run and the median real-time factor (simulated s / wall s).
"""

from __future__ import annotations

import argparse
import statistics
import time

from fswmpc.loop import simulate
from fswmpc.recipe import load_recipe
from fswmpc.scenarios import get_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="fig29")
    ap.add_argument("--controller", default="integral")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    recipe = load_recipe()
    sc = get_scenario(args.scenario, recipe).with_duration(args.duration)
    simulate(recipe, sc.with_duration(sc.settle_s + 1.0), args.controller)  # warm caches and imports
    walls = []
    for i in range(args.repeat):
        t0 = time.perf_counter()
        res = simulate(recipe, sc, args.controller, seed=i + 1)
        walls.append(time.perf_counter() - t0)
        print(f"run {i + 1}: {args.duration:g} s simulated in {walls[-1]:.3f} s ({args.duration / walls[-1]:.0f}x)")
    med = statistics.median(walls)
    c = recipe.cell
    print(
        f"{args.scenario}/{args.controller}: median {med:.3f} s, real-time factor {args.duration / med:.0f}x "
        f"(plant {c.plant_rate_hz:g} Hz, sensors {c.tc_rate_hz:g}/{c.force_rate_hz:g} Hz, "
        f"control {c.control_rate_hz:g} Hz); violations {res.metrics.limit_violations}"
    )


if __name__ == "__main__":
    main()
