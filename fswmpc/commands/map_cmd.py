"""``fswmpc map``: Fig. 32, the integral force loop's stability limit vs delay and natural frequency.

The mapped value is Kc_crit K_F / (2 pi) [Hz], the crossover of the loop's integral asymptote at
the critical gain (:class:`fswmpc.analysis.CrossoverMap`). The default view is the paper's axes
(0-0.25 s, 1-4 Hz), widened to hold the recipe's point and the CNC mill's.
"""

from __future__ import annotations

import math

import numpy as np

from fswmpc.commands.common import CLIError, check_plot_path, load_recipe_arg, print_json
from fswmpc.schema import brief


def register(sub) -> None:
    p = sub.add_parser("map", help="Fig. 32: stability limit of an integral force loop vs delay and fn")
    p.add_argument("--recipe", help="recipe TOML file (default: the paper's)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", metavar="PNG", help="write the map as a contour plot")
    p.add_argument(
        "--delays",
        help="delay grid start:stop:count in s (default: 0 to 0.25 s, or 1.1 x the longest machine delay, "
        "34 points; stop <= 5 s)",
    )
    p.add_argument(
        "--fn",
        help="natural frequency grid start:stop:count in Hz, log-spaced (default: 1-4 Hz widened to the "
        "machines' fn, 24 points; stop <= 50 Hz; count <= 100 per axis, 2500 points in all)",
    )
    p.set_defaults(func=run)


#: Grid limits: each point is one stability search (the default 36 x 24 grid takes a few
#: seconds, longer delays and higher fn take up to ten times longer per point), so the count
#: per axis, the points in all and the stop value of each axis are bounded.
MAX_GRID_POINTS = 100
MAX_GRID_CELLS = 2500
GRID_STOP = {"delays": (5.0, "s"), "fn": (50.0, "Hz")}


def _grid(text: str, name: str, log: bool) -> np.ndarray:
    try:
        a, b, n = text.split(":")
        a, b, n = float(a), float(b), int(n)
    except ValueError:
        raise CLIError(f"--{name} {brief(text)}: expected start:stop:count, e.g. 0:0.25:26") from None
    top, unit = GRID_STOP[name]
    if not (math.isfinite(a) and math.isfinite(b)) or b > top:
        raise CLIError(f"--{name} {brief(text)}: start and stop must be finite, stop <= {top:g} {unit}")
    if not 2 <= n <= MAX_GRID_POINTS:
        raise CLIError(f"--{name} {brief(text)}: count must be 2..{MAX_GRID_POINTS}")
    if b <= a or (log and a <= 0) or a < 0:
        raise CLIError(f"--{name} {brief(text)}: need 0 <= start < stop (start > 0 for fn) and count >= 2")
    return np.logspace(np.log10(a), np.log10(b), n) if log else np.linspace(a, b, n)


def run(args) -> int:
    from pathlib import Path

    from fswmpc.analysis import crossover_map, machine_points, map_axes

    delays = _grid(args.delays, "delays", log=False) if args.delays else None
    fns = _grid(args.fn, "fn", log=True) if args.fn else None
    recipe = load_recipe_arg(args.recipe) if delays is None or fns is None else None
    if recipe is not None:
        d0, f0 = map_axes(machine_points(recipe))
        delays = d0 if delays is None else delays
        fns = f0 if fns is None else fns
    if len(delays) * len(fns) > MAX_GRID_CELLS:
        raise CLIError(
            f"--delays {args.delays} --fn {args.fn}: {len(delays)} x {len(fns)} = {len(delays) * len(fns)} "
            f"grid points; allowed: at most {MAX_GRID_CELLS}"
        )
    check_plot_path(args.plot)
    recipe = recipe or load_recipe_arg(args.recipe)
    m = crossover_map(recipe.model, delays, fns)
    if args.plot:
        from fswmpc.plots.crossover_map import plot_crossover_map

        plot_crossover_map(m, machine_points(recipe), args.plot, recipe.model.K_F, Path(str(recipe.source)).name)
    if args.json:
        print_json(m.as_dict())
        return 0
    print("stability limit Kc_crit K_F / (2 pi) [Hz] of an integral force loop (rows: delay s, columns: fn Hz)")
    print("delay\\fn " + " ".join(f"{f:6.2f}" for f in fns))
    for d, row in zip(delays, m.limit_hz, strict=True):
        print(f"{d:8.3f} " + " ".join(f"{v:6.3f}" for v in row))
    if args.plot:
        print(f"plot: {args.plot}")
    return 0
