"""``fswmpc compare``: several controllers on the same scenario, plant, noise and disturbances.

Each controller runs the scenario in its own simulated cell built from the
same recipe and seed, so the plant, the sensor noise and the disturbances are
identical; only the controller differs. Output: one table (controller x
metric) per scenario with each run's weld verdict (:mod:`fswmpc.verdict`), or
JSON (a list of the ``simulate`` objects, each with its ``verdict`` and the solver
time percentiles ``solve_ms_p50`` / ``solve_ms_p99``, null for a controller that
solves nothing), and optionally one overlay figure per scenario.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fswmpc.commands.common import (
    MAX_DURATION_S,
    CLIError,
    check_duration,
    check_plot_path,
    check_seed,
    load_recipe_arg,
    print_json,
)

#: Table columns: (metric key, header, format).
COLUMNS = (
    ("iae_T", "IAE T", "{:.1f}"),
    ("max_abs_err_T", "max|eT|", "{:.2f}"),
    ("time_outside_T_s", "T out s", "{:.2f}"),
    ("phase_lag_T_deg", "lag T", "{:.1f}"),
    ("magnitude_ratio_T", "mag T", "{:.3f}"),
    ("iae_F", "IAE F", "{:.0f}"),
    ("max_abs_err_F", "max|eF|", "{:.0f}"),
    ("time_outside_F_s", "F out s", "{:.2f}"),
    ("mean_abs_err_F_end", "F end", "{:.1f}"),
    ("phase_lag_F_deg", "lag F", "{:.1f}"),
    ("magnitude_ratio_F", "mag F", "{:.3f}"),
    ("time_constant_F_s", "tau F", "{:.2f}"),
    ("overshoot_F_process", "over F proc", "{:.0f}"),
    ("limit_hits", "hits", "{:d}"),
    ("limit_violations", "viol", "{:d}"),
    ("fallback_steps", "fallb", "{:d}"),
    ("solve_ms_p50", "solve p50", "{:.3f}"),
    ("solve_ms_p99", "solve p99", "{:.3f}"),
)


#: What compare runs when --controllers is not given: the paper's controller, the same law with the
#: MPC's set-point preview (integral_ff: what the preview alone buys) and its two upgrades.
#: The multi-stage MPC (mpc_robust) runs when named: it does not yet meet its robustness targets
#: (docs/robust_mpc.md).
DEFAULT_CONTROLLERS = "integral,integral_ff,smith,mpc"


def register(sub) -> None:
    from fswmpc.controllers import controller_names
    from fswmpc.scenarios import scenario_names

    p = sub.add_parser(
        "compare",
        help="run several controllers on the same scenario and compare their metrics",
        description="Run each controller on the same scenario (same plant, noise and disturbances) "
        "and print one table of metrics per scenario.",
    )
    p.add_argument(
        "--scenario",
        required=True,
        help=f"one of: {', '.join(scenario_names())}, or 'all' for every paper scenario",
    )
    p.add_argument(
        "--controllers",
        default=DEFAULT_CONTROLLERS,
        help=f"comma-separated list of {', '.join(controller_names())} (default: {DEFAULT_CONTROLLERS})",
    )
    p.add_argument("--recipe", help="recipe TOML file (default: the paper's)")
    p.add_argument("--seed", type=int, help="sensor noise seed >= 0 (default: the recipe's [cell] seed)")
    p.add_argument(
        "--feedback",
        choices=("probe", "shoulder"),
        default="probe",
        help="thermocouple to regulate",
    )
    p.add_argument("--duration", help=f"override the scenario duration [s], at most {MAX_DURATION_S:g}")
    p.add_argument("--json", action="store_true", help="print JSON (a list of simulate objects)")
    p.add_argument(
        "--plot",
        metavar="PNG",
        help="overlay the controllers in one figure; with --scenario all one file per "
        "scenario, named <stem>_<scenario>.png next to PNG",
    )
    p.set_defaults(func=run)


def parse_controllers(text: str) -> list[str]:
    from fswmpc.controllers import controller_names

    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise CLIError("--controllers: give at least one controller, e.g. integral,smith,mpc")
    known = controller_names()
    for n in names:
        if n not in known:
            raise CLIError(f"--controllers: unknown controller {n!r}; choose from: {', '.join(known)}")
    if len(set(names)) != len(names):
        raise CLIError(f"--controllers: {text!r} names a controller twice")
    return names


def scenarios_for(name: str, recipe, duration: float | None) -> list:
    from fswmpc.commands.common import resolve_scenario
    from fswmpc.scenarios import SCENARIOS

    scs = [resolve_scenario(n, recipe) for n in SCENARIOS] if name == "all" else [resolve_scenario(name, recipe)]
    if duration is not None:
        duration = check_duration(duration)
        for sc in scs:
            if duration <= sc.settle_s:
                raise CLIError(
                    f"--duration {duration:g}: must exceed the settling window of {sc.name} ({sc.settle_s:g} s)"
                )
        scs = [sc.with_duration(duration) for sc in scs]
    return scs


def plot_path(plot: str, scenario: str, many: bool) -> str:
    """The figure file for one scenario: PNG itself, or <stem>_<scenario><suffix> for many."""
    if not many:
        return plot
    p = Path(plot)
    return str(p.with_name(f"{p.stem}_{scenario}{p.suffix or '.png'}"))


def solve_percentiles(result) -> tuple[float | None, float | None]:
    """(p50, p99) of the controller's per-step solve time [ms]; None if it solves nothing."""
    s = result.trace["solve_ms"]
    s = s[np.isfinite(s)]
    if len(s) == 0:
        return None, None
    return float(np.percentile(s, 50)), float(np.percentile(s, 99))


def result_json(result) -> dict:
    from fswmpc.metrics import scenario_purpose

    obj = result.to_json()
    obj["purpose"] = scenario_purpose(result.scenario)  # tracking or disturbance rejection: what a gain there is
    obj["solve_ms_p50"], obj["solve_ms_p99"] = solve_percentiles(result)
    return obj


def format_table(results) -> str:
    """One row per controller; columns with no value for any controller are left out."""
    rows = [result_json(r) for r in results]
    vals = [
        {**row["metrics"], "solve_ms_p50": row["solve_ms_p50"], "solve_ms_p99": row["solve_ms_p99"]} for row in rows
    ]
    cols = [c for c in COLUMNS if any(v.get(c[0]) is not None for v in vals)]
    width = max(10, *(len(r.controller) for r in results))
    cells = [[c[1] for c in cols]]
    for v in vals:
        line = []
        for key, _, fmt in cols:
            x = v.get(key)
            if x is None or (isinstance(x, float) and not math.isfinite(x)):
                line.append("-")
            else:
                line.append(fmt.format(int(x)) if fmt == "{:d}" else fmt.format(x))
        cells.append(line)
    colw = [max(len(cells[i][j]) for i in range(len(cells))) for j in range(len(cols))]
    cells[0].insert(0, "verdict")
    for line, r in zip(cells[1:], results, strict=True):
        line.insert(0, r.verdict.label)
    colw = [max(len(c[0]) for c in cells), *colw]
    names = ["controller"] + [r.controller for r in results]
    out = []
    for name, line in zip(names, cells, strict=True):
        out.append(
            f"{name:<{width}} {line[0]:<{colw[0]}} "
            + " ".join(f"{c:>{w}}" for c, w in zip(line[1:], colw[1:], strict=True))
        )
    bad = [r for r in results if not r.verdict.ok]
    for r in bad:
        out.extend(f"  {r.controller}: {p}" for p in r.verdict.problems)
    return "\n".join(out)


def frequency_figures(recipe, controllers) -> dict:
    """Each controller's loop figures (:mod:`fswmpc.analysis.controllers`), None where it has no
    linear law analysed there; computed once, they do not depend on the scenario."""
    from fswmpc.analysis.controllers import CONTROLLERS, controller_figures

    return {c: (controller_figures(recipe, c) if c in CONTROLLERS else None) for c in controllers}


def format_frequency(figs: dict) -> str:
    """The frequency-domain figures beside the table: GM dB / PM deg / Ms / bandwidth Hz per loop."""
    width = max(10, *(len(c) for c in figs))
    out = [
        f"{'controller':<{width}} {'eval':<10} {'T: GM dB':>8} {'PM deg':>6} {'Ms':>5} {'bw Hz':>6}"
        f"   {'F: GM dB':>8} {'PM deg':>6} {'Ms':>5} {'bw Hz':>6}"
    ]
    for c, f in figs.items():
        if f is None:
            out.append(f"{c:<{width}} {'-':<10}")
            continue
        cells = [
            f"{a.gain_margin_db:8.2f} {a.phase_margin_deg:6.1f} {a.ms:5.2f} {a.bandwidth_hz:6.3f}"
            for a in (f.loops["temperature"], f.loops["force"])
        ]
        out.append(f"{c:<{width}} {f.evaluation:<10} {cells[0]}   {cells[1]}")
    out.append("(each loop broken at its command with the other closed, exact delays; the MPC sampled at its period)")
    return "\n".join(out)


def run(args) -> int:
    from fswmpc.loop import simulate
    from fswmpc.metrics import scenario_purpose

    check_seed(args.seed)
    check_plot_path(args.plot)
    recipe = load_recipe_arg(args.recipe)
    controllers = parse_controllers(args.controllers)
    scenarios = scenarios_for(args.scenario, recipe, args.duration)
    many = len(scenarios) > 1
    freq = frequency_figures(recipe, controllers)
    objects = []
    for sc in scenarios:
        results = [simulate(recipe, sc, c, seed=args.seed, feedback=args.feedback) for c in controllers]
        path = None
        if args.plot:
            from fswmpc.plots.runs import plot_runs

            path = plot_path(args.plot, sc.name, many)
            plot_runs(results, path)
        if args.json:
            for r in results:
                obj = result_json(r)
                f = freq.get(r.controller)
                obj["frequency"] = f.as_dict() if f is not None else None
                objects.append(obj)
            continue
        wall = sum(r.wall_s for r in results)
        purpose = scenario_purpose(sc)
        print(f"{sc.title}  [{purpose}; {sc.duration_s:g} s each, {len(results)} controllers in {wall:.1f} s]")
        print(format_table(results))
        print(format_frequency(freq))
        if path:
            print(f"plot: {path}")
        if many:
            print()
    if args.json:
        print_json(objects)
    return 0
