"""Do the analytical-redundancy rules stay quiet on healthy but mismatched plants?

The supervisor's model-residual rules (P08 stuck or drifting probe, P09 probe
against shoulder, P10 stuck or drifting force, R06 robot not applying) and the
per-channel frozen check (P06) must never trip on a fault-free weld, however far
the plant lies from the recipe's ``[model]`` within the robustness study's
corners (Kp_T +-50 %, K_F +-40 %, fn +-30 %, delays +-25 %). This study runs
every scenario on the nominal plant and the 32 corners in simulation, with the
supervisor observing, and reports every rule that would have acted, and how
close each residual test came to its bound (the largest excess, negative = margin).

    python studies/redundancy_false_trips.py [--controllers integral,smith,mpc] [--jobs 2]
"""

from __future__ import annotations

import argparse
import concurrent.futures
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from robust_mpc_corners import corner_plants  # noqa: E402

from fswmpc.loop import simulate  # noqa: E402
from fswmpc.recipe import default_recipe_path, load_recipe, recipe_from_dict  # noqa: E402
from fswmpc.runtime.redundancy import AnalyticalRedundancy  # noqa: E402
from fswmpc.scenarios import get_scenario, scenario_names  # noqa: E402
from fswmpc.schema import load_toml  # noqa: E402

#: The rules this study watches: the redundancy rules and the frozen check they completed.
WATCHED = ("P06", "P08", "P09", "P10", "R06")


def margins(recipe, trace, until_s: float = float("inf")) -> dict[str, float]:
    """Replay a run's trace through the redundancy tests: the largest excess of each (< 0: margin left),
    up to ``until_s`` (where the supervisor would have aborted for another rule: a cell stops there)."""
    ar = AnalyticalRedundancy(recipe)
    cols = ("t_s", "rpm_applied", "z_applied_mm", "T_probe_degC", "T_shoulder_degC", "F_N", "rpm_cmd", "z_cmd_mm")
    c = {k: trace[k] for k in cols}
    ar.start(*(float(c[k][0]) for k in cols[:6]))
    worst = {"T_drift": -1e9, "T_stuck": -1e9, "F_drift": -1e9, "F_stuck": -1e9, "shoulder": -1e9}
    b = ar.bounds
    for i in range(1, len(c["t_s"])):
        if c["t_s"][i] >= until_s:
            break
        args = [float(c[k][i]) for k in cols[:6]]
        ar.update(*args, True, float(c["rpm_cmd"][i - 1]), float(c["z_cmd_mm"][i - 1]), True)
        for key, band, least in (("T", b.flat_T_degC, b.stuck_T_degC), ("F", b.flat_F_N, b.stuck_F_N)):
            chk = ar.last.get(key)
            if chk is not None:
                worst[f"{key}_drift"] = max(worst[f"{key}_drift"], chk.excess)
                # how close to stuck: both conditions' margins, the smaller one counts (> 0: stuck)
                near = min(band - chk.flat, chk.moved - least)
                worst[f"{key}_stuck"] = max(worst[f"{key}_stuck"], near)
        if len(ar.diff) == ar.diff.maxlen:
            worst["shoulder"] = max(worst["shoulder"], abs(ar.diff[-1] - ar.diff[0]) - b.shoulder_degC)
    return worst


def run_one(job: tuple[str, dict, str, str]) -> dict:
    label, plant, scenario, controller = job
    data = load_toml(default_recipe_path())
    if plant:
        data["plant"] = plant
    recipe = recipe_from_dict(data, "<corner plant>")
    res = simulate(recipe, get_scenario(scenario, recipe), controller, seed=3)
    trips = [(round(t, 2), why) for t, action, why in res.observed if why.split(" ", 1)[0] in WATCHED]
    return {
        "plant": label,
        "scenario": scenario,
        "controller": controller,
        "trips": trips,
        "aborted_by": next((why.split(" ", 1)[0] for _, a, why in res.observed if a == "abort"), ""),
        **margins(recipe, res.trace, next((t for t, a, _ in res.observed if a == "abort"), math.inf)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default="integral,smith,mpc")
    ap.add_argument("--scenarios", default=",".join(scenario_names()))
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args(argv)
    model = load_recipe(default_recipe_path()).model
    plants = {"nominal": {}, **{k: v for k, v in corner_plants(model).items() if k != "nominal"}}
    jobs = [
        (label, plant, s, c)
        for c in args.controllers.split(",")
        for label, plant in plants.items()
        for s in args.scenarios.split(",")
    ]
    rows = []
    with concurrent.futures.ProcessPoolExecutor(args.jobs) as pool:
        for row in pool.map(run_one, jobs):
            rows.append(row)
            if row["trips"]:
                print(f"TRIP {row['controller']} {row['plant']} {row['scenario']}: {row['trips'][:2]}", flush=True)
    other = [r for r in rows if r["aborted_by"] and not r["trips"]]
    if other:
        rules = ", ".join(sorted({r["aborted_by"] for r in other}))
        print(f"{len(other)} runs a cell would have aborted by another rule ({rules}): margins up to there")
    print(
        f"{len(rows)} healthy runs ({len(plants)} plants x {len(args.scenarios.split(','))} scenarios x "
        f"{args.controllers}); runs with a watched rule acting: {sum(bool(r['trips']) for r in rows)}"
    )
    for key in ("T_drift", "T_stuck", "F_drift", "F_stuck", "shoulder"):
        worst = max(rows, key=lambda r: r[key])
        print(
            f"  {key:<9} largest excess {worst[key]:+9.2f} ({worst['controller']}, {worst['plant']}, "
            f"{worst['scenario']})"
        )
    return 1 if any(r["trips"] for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
