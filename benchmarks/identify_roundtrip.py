"""Round-trip accuracy and run time of ``identify`` on the simulated cell (run by hand).

    python benchmarks/identify_roundtrip.py [SEEDS]

For each plant of the round-trip tests plus Table 1: plan with the paper's
recipe, simulate the program with ripple and noise for SEEDS noise seeds
(default 5), identify, and print the worst error of each parameter over the
seeds (percent; ms for delays), how often the 95 % interval held the truth,
the margin differences of the paper's controller and the fit time.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_identification import PLANTS as ROUND_TRIP_PLANTS  # noqa: E402  (the acceptance sets)

from fswmpc.analysis import analyze_paper_controller  # noqa: E402
from fswmpc.identification import PARAM_NAMES, fitted_recipe_table, identify  # noqa: E402
from fswmpc.identification.steptest import plan_steps, program_scenario  # noqa: E402
from fswmpc.logformat import WeldLog  # noqa: E402
from fswmpc.loop import simulate  # noqa: E402
from fswmpc.recipe import load_recipe, recipe_from_dict  # noqa: E402

PLANTS = {**ROUND_TRIP_PLANTS, "table1": {}}


def main(seeds: int) -> None:
    base = load_recipe()
    program = plan_steps(base).program
    for name, plant_table in PLANTS.items():
        plant = recipe_from_dict({**base.raw, "plant": plant_table}, name)
        true = recipe_from_dict({**base.raw, "model": {**base.raw["model"], **plant_table}}, name)
        want = analyze_paper_controller(true)
        worst = dict.fromkeys(PARAM_NAMES, 0.0)
        covered = dict.fromkeys(PARAM_NAMES, 0)
        d_gm = d_pm = 0.0
        times = []
        for seed in range(1, seeds + 1):
            tr = simulate(plant, program_scenario(program, plant), seed=seed).trace
            log = WeldLog("sim", tr["t_s"], tr["rpm_cmd"], tr["z_cmd_mm"], tr["T_probe_degC"], tr["F_N"])
            t0 = time.perf_counter()
            fit = identify([log], base)
            times.append(time.perf_counter() - t0)
            for p in PARAM_NAMES:
                e, tv = fit.estimates[p], getattr(plant.plant, p)
                err = (e.value - tv) * 1e3 if p.startswith("Td") or p == "Kp_Z" else 100 * (e.value - tv) / tv
                worst[p] = max(worst[p], abs(err))
                covered[p] += e.ci95[0] <= tv <= e.ci95[1]
            got = analyze_paper_controller(recipe_from_dict(fitted_recipe_table(fit, base), "fit"))
            for loop in got:
                d_gm = max(d_gm, abs(got[loop].gain_margin_db - want[loop].gain_margin_db))
                d_pm = max(d_pm, abs(got[loop].phase_margin_deg - want[loop].phase_margin_deg))
        cells = " ".join(
            f"{p} {worst[p]:.1f}{'ms' if p.startswith('Td') else ('e-3' if p == 'Kp_Z' else '%')}"
            f" ({covered[p]}/{seeds})"
            for p in PARAM_NAMES
        )
        margins = f"margins +-{d_gm:.2f} dB +-{d_pm:.2f} deg"
        print(f"{name:<14} {cells} | {margins} | fit {min(times):.1f}-{max(times):.1f} s")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
