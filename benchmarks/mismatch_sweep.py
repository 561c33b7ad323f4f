"""Robustness sweep: the controllers against plants that differ from their model.

Two parts, over the grid Kp_T x K_F x delays x natural frequency with each
factor at (0.7, 1, 1.3) for gains and frequency and (0.75, 1, 1.25) for both
delays (81 plants; the controllers keep the recipe's model):

1. ``linear`` -- the MPC's unconstrained law (the QP's first move as a linear
   function of the estimate and the last command) with its Kalman filter,
   closed around each plant's discrete model: spectral radius and the least
   damped oscillatory mode. Fast; what the MPC tuning was chosen with.
2. ``sim`` -- closed-loop simulations in the simulated cell (rate limits,
   robot ticks, filter, softening) for each controller on ``--scenarios``,
   judged on the last 8 s: RMS errors, command activity, limit violations.
   By default the 2^4 extreme corners plus the single-factor corners; ``--full``
   runs all 81.

    python benchmarks/mismatch_sweep.py linear
    python benchmarks/mismatch_sweep.py sim --scenarios fig25,fig22
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fswmpc.loop import simulate  # noqa: E402
from fswmpc.recipe import default_recipe_path, load_recipe, recipe_from_dict  # noqa: E402
from fswmpc.robustness.linear import closed_loop_eigenvalues, least_damping  # noqa: E402
from fswmpc.scenarios import SCENARIOS  # noqa: E402
from fswmpc.schema import load_toml  # noqa: E402

GAINS = (0.7, 1.0, 1.3)
DELAYS = (0.75, 1.0, 1.25)
FREQS = (0.7, 1.0, 1.3)


def plant_for(model, kT: float, kF: float, kd: float, kn: float):
    return model.replace(
        Kp_T=model.Kp_T * kT,
        K_F=model.K_F * kF,
        Td_T=model.Td_T * kd,
        Td_F=model.Td_F * kd,
        fn_hz=model.fn_hz * kn,
    )


def mpc_closed_loop(recipe, plant, loops: tuple[bool, bool] = (True, True)) -> np.ndarray:
    """Eigenvalues of plant + Kalman filter + unconstrained MPC law (fswmpc.robustness.linear)."""
    return closed_loop_eigenvalues(recipe, "mpc", plant, loops)


def run_linear(recipe) -> None:
    m, Ts = recipe.model, recipe.control_period_s
    configs = {
        "both loops": (True, True),
        "force only": (False, True),
        "temperature only": (True, False),
    }
    for name, loops in configs.items():
        rows = []
        for kT, kF, kd, kn in itertools.product(GAINS, GAINS, DELAYS, FREQS):
            ev = mpc_closed_loop(recipe, plant_for(m, kT, kF, kd, kn), loops)
            z, f = least_damping(ev, Ts)
            rows.append((np.abs(ev).max(), z, f, (kT, kF, kd, kn)))
        print(f"MPC ({name}): unconstrained law + Kalman filter against 81 plants (factors Kp_T, K_F, delays, fn)")
        print(f"  unstable: {sum(r[0] >= 1 for r in rows)} of {len(rows)}")
        r = max(rows, key=lambda r: r[0])
        print(f"  largest spectral radius {r[0]:.4f} at factors {r[3]}")
        for r in sorted(rows, key=lambda r: r[1])[:3]:
            print(f"  least damped: {r[1]:.3f} at {r[2]:.2f} Hz, factors {r[3]}")
        nom = mpc_closed_loop(recipe, m, loops)
        z, f = least_damping(nom, Ts)
        rad = np.abs(nom).max()
        print(f"  nominal: spectral radius {rad:.4f}, least damped {z:.3f} at {f:.2f} Hz")


def run_sim(recipe_path, scenarios: list[str], controllers: list[str], full: bool) -> None:
    base = load_toml(recipe_path or default_recipe_path())
    model = load_recipe(recipe_path).model
    if full:
        grid = list(itertools.product(GAINS, GAINS, DELAYS, FREQS))
    else:
        ext = list(itertools.product((0.7, 1.3), (0.7, 1.3), (0.75, 1.25), (0.7, 1.3)))
        single = [(0.7, 1, 1, 1), (1.3, 1, 1, 1), (1, 0.7, 1, 1), (1, 1.3, 1, 1)]
        single += [(1, 1, 0.75, 1), (1, 1, 1.25, 1), (1, 1, 1, 0.7), (1, 1, 1, 1.3)]
        grid = [(1, 1, 1, 1), *single, *ext]
    print(
        f"{'factors (KpT KF Td fn)':<24} {'scenario':<7} {'controller':<9} {'rms eT':>7} "
        f"{'rms eF':>7} {'|dw*|':>6} {'|dz*|':>7} {'viol':>4} {'guard':>5} {'fallb':>5}  verdict"
    )
    bad = 0
    for f in grid:
        p = plant_for(model, *f)
        plant = {k: getattr(p, k) for k in ("Kp_T", "K_F", "Td_T", "Td_F", "fn_hz")}
        recipe = recipe_from_dict({**base, "plant": plant}, "<sweep>")
        for s in scenarios:
            for c in controllers:
                res = simulate(recipe, SCENARIOS[s], c)
                tr, mt = res.trace, res.metrics
                end = tr["t_s"] >= tr["t_s"][-1] - 8.0
                eT = np.sqrt(np.mean((tr["T_ref_degC"] - tr["T_degC"])[end] ** 2))
                eF = np.sqrt(np.mean((tr["F_ref_N"] - tr["F_N"])[end] ** 2))
                dw = np.mean(np.abs(np.diff(tr["rpm_cmd"][end])))
                dz = np.mean(np.abs(np.diff(tr["z_cmd_mm"][end])))
                ok = mt.limit_violations == 0 and mt.guard_interventions == 0 and dw < 5.0 and dz < 5e-3
                settled = ok and eT < 1.5 and eF < 50.0
                verdict = "settled" if settled else ("stable, not settled" if ok else "NOT OK")
                bad += not ok
                print(
                    f"{str(f):<24} {s:<7} {c:<9} {eT:7.2f} {eF:7.1f} {dw:6.2f} {dz:7.4f} "
                    f"{mt.limit_violations:>4} {mt.guard_interventions:>5} "
                    f"{mt.fallback_steps:>5}  {verdict}"
                )
    print(f"runs not OK (limits violated or commands still cycling): {bad}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("part", choices=("linear", "sim"), help="linear closed-loop check or simulations")
    ap.add_argument("--scenarios", default="fig25,fig29", help="comma list for 'sim'")
    ap.add_argument("--controllers", default="integral,smith,mpc", help="comma list for 'sim'")
    ap.add_argument("--full", action="store_true", help="'sim' over all 81 plants")
    ap.add_argument("--recipe", help="recipe TOML (default: the paper's)")
    args = ap.parse_args(argv)
    if args.part == "linear":
        run_linear(load_recipe(args.recipe))
    else:
        run_sim(args.recipe, args.scenarios.split(","), args.controllers.split(","), args.full)
    return 0


if __name__ == "__main__":
    sys.exit(main())
