"""The multi-stage MPC against the paper's controller on every corner plant of a wide uncertainty.

The recipe is the paper's with ``[uncertainty]`` Kp_T +-50 %, K_F +-40 %, fn_hz +-30 %,
Td_T +-25 %, Td_F +-25 % (the delays separately: 2^5 = 32 corner plants). The
controllers keep Table 1 as their model; ``mpc_robust`` plans over that section's
corners (its ``robust_keys``). Every corner plant is simulated as ``[plant]`` on every
scenario with each controller, and the acceptance of the robust MPC is checked:

1. on every plant and scenario its worst |T error| and |F error| are no worse than the
   paper's integral controller's, with no fallback step and no limit violation;
2. on the nominal plant its IAE (T and F) is at most 1.5x the nominal MPC's on every scenario.

Prints one row per plant and scenario and the verdicts; ``--csv`` writes the rows.

    python studies/robust_mpc_corners.py                         # 33 plants x 10 scenarios, ~50 min
    python studies/robust_mpc_corners.py --delays-together       # 17 plants, ~15 min
    python studies/robust_mpc_corners.py --scenarios fig22,fig25 # a subset
"""

from __future__ import annotations

import argparse
import csv
import itertools
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fswmpc.controllers import make_controller  # noqa: E402
from fswmpc.loop import simulate  # noqa: E402
from fswmpc.recipe import default_recipe_path, recipe_from_dict  # noqa: E402
from fswmpc.scenarios import SCENARIOS  # noqa: E402
from fswmpc.schema import load_toml  # noqa: E402

#: the acceptance's spreads (relative half-widths)
SPREADS = {"Kp_T": 0.5, "K_F": 0.4, "fn_hz": 0.3, "Td_T": 0.25, "Td_F": 0.25}
CONTROLLERS = ("integral", "mpc", "mpc_robust")
#: the figures judged: worst errors, fallbacks, violations, IAE
FIELDS = ("max_abs_err_T", "max_abs_err_F", "fallback_steps", "limit_violations", "iae_T", "iae_F")


def corner_plants(model, delays_together: bool = False) -> dict[str, dict[str, float]]:
    """'nominal' and the 32 corners (16 with both delays at the same end) as [plant] tables,
    labelled like ``Kp_T+ K_F- ...``."""
    out = {"nominal": {}}
    for signs in itertools.product((-1, 1), repeat=len(SPREADS)):
        if delays_together and signs[3] != signs[4]:
            continue
        label = " ".join(f"{k}{'+' if s > 0 else '-'}" for k, s in zip(SPREADS, signs, strict=True))
        out[label] = {k: getattr(model, k) * (1 + s * h) for (k, h), s in zip(SPREADS.items(), signs, strict=True)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma list (default: every built-in)")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument(
        "--mpc-robust", default="", help="overrides of [controller.mpc_robust], e.g. 'robust_horizon_s=0.5'"
    )
    ap.add_argument("--delays-together", action="store_true", help="both delays at the same end: 16 corners")
    ap.add_argument("--plants", help="only these plants, ';'-separated labels ('nominal', 'Kp_T+ K_F+ ...')")
    ap.add_argument("--csv", help="write the rows here")
    args = ap.parse_args(argv)

    base = load_toml(default_recipe_path())
    base["uncertainty"] = {k: {"rel": h} for k, h in SPREADS.items()}
    overrides = {}
    for item in filter(None, args.mpc_robust.split(";")):
        key, value = item.split("=")
        overrides[key.strip()] = value.split(",") if key.strip() == "robust_keys" else float(value)
    if overrides:
        base.setdefault("controller", {}).setdefault("mpc_robust", {}).update(overrides)
    model = recipe_from_dict(base, "study").model
    scenarios = args.scenarios.split(",")
    controllers = args.controllers.split(",")
    rows = []
    t0 = time.perf_counter()
    plants = corner_plants(model, args.delays_together)
    if args.plants:
        wanted = [w.strip() for w in args.plants.split(";")]
        unknown = [w for w in wanted if w not in plants]
        if unknown:
            ap.error(f"--plants: {unknown} unknown; allowed: {'; '.join(plants)}")
        plants = {w: plants[w] for w in wanted}
    print(f"load average {os.getloadavg()[0]:.2f}; {len(scenarios)} scenarios x {len(plants)} plants x {controllers}")
    for label, plant in plants.items():
        recipe = recipe_from_dict({**base, "plant": plant}, f"study [plant] {label}")
        for name in scenarios:
            sc = SCENARIOS[name]
            row = {"plant": label, "scenario": name}
            for c in controllers:
                m = simulate(recipe, sc, make_controller(c, recipe)).metrics
                for f in FIELDS:
                    row[f"{c}.{f}"] = getattr(m, f)
            rows.append(row)
            if "integral" in controllers and "mpc_robust" in controllers:
                T_int, T_rob = row["integral.max_abs_err_T"], row["mpc_robust.max_abs_err_T"]
                print(
                    f"{label:<34} {name:<7} T {T_int:7.1f} {T_rob:7.1f}"
                    f"  F {row['integral.max_abs_err_F']:7.0f} {row['mpc_robust.max_abs_err_F']:7.0f}"
                    f"  fallb {row['mpc_robust.fallback_steps']:4d} viol {row['mpc_robust.limit_violations']:3d}",
                    flush=True,
                )
    print(f"{len(rows)} rows in {time.perf_counter() - t0:.0f} s")
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if {"integral", "mpc_robust"} <= set(controllers):
        worse = [
            r
            for r in rows
            if r["mpc_robust.max_abs_err_T"] > r["integral.max_abs_err_T"]
            or r["mpc_robust.max_abs_err_F"] > r["integral.max_abs_err_F"]
            or r["mpc_robust.fallback_steps"] > 0
            or r["mpc_robust.limit_violations"] > 0
        ]
        print(f"acceptance 1: {len(rows) - len(worse)} of {len(rows)} (plant, scenario) pass")
        for r in worse:
            print(
                f"  fails: {r['plant']:<34} {r['scenario']:<7} "
                f"T {r['mpc_robust.max_abs_err_T']:.1f} vs {r['integral.max_abs_err_T']:.1f} degC, "
                f"F {r['mpc_robust.max_abs_err_F']:.0f} vs {r['integral.max_abs_err_F']:.0f} N, "
                f"fallbacks {r['mpc_robust.fallback_steps']}, violations {r['mpc_robust.limit_violations']}"
            )
    if {"mpc", "mpc_robust"} <= set(controllers):
        print("acceptance 2 (nominal plant, IAE robust / nominal MPC):")
        for r in (r for r in rows if r["plant"] == "nominal"):
            rT = r["mpc_robust.iae_T"] / max(r["mpc.iae_T"], 1e-9)
            rF = r["mpc_robust.iae_F"] / max(r["mpc.iae_F"], 1e-9)
            verdict = "pass" if max(rT, rF) <= 1.5 else "FAIL"
            print(f"  {r['scenario']:<7} T {rT:5.2f}  F {rF:5.2f}  {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
