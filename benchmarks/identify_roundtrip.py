"""Round-trip accuracy and run time of ``identify`` (run by hand).

    python benchmarks/identify_roundtrip.py [SEEDS] [--cells]

For each plant of the round-trip tests plus Table 1: plan with the paper's
recipe, simulate the program with ripple and noise for SEEDS noise seeds
(default 5), identify, and print the worst error of each parameter over the
seeds (percent; ms for delays), how often the 95 % interval held the truth,
the margin differences of the paper's controller and the fit time.

With ``--cells``: the independent 1 kHz cell of the tests (``tests/cell_logs.py``)
instead, each parameter set as a raw 500 Hz log and as 333/2500 Hz streams
with empty cells, identified with ``--timing estimate`` and ``none``; worst
errors over the seeds (percent; ms for delays against the whole-cell delay).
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
from fswmpc.threads import one_blas_thread  # noqa: E402

PLANTS = {**ROUND_TRIP_PLANTS, "table1": {}}


def cells(seeds: int) -> None:
    import tempfile

    from cell_logs import PARAMETER_SETS, simulate_cell, whole_cell_delays, write_multirate, write_uniform

    from fswmpc.identification import load_log

    base = load_recipe()
    with tempfile.TemporaryDirectory() as tmp:
        for name, p in PARAMETER_SETS.items():
            truth = {**p, **whole_cell_delays(p)}
            for form, write in (("500Hz", write_uniform), ("333/2500Hz", write_multirate)):
                for timing in ("estimate", "none"):
                    worst = dict.fromkeys(PARAM_NAMES, 0.0)
                    times = []
                    for seed in range(1, seeds + 1):
                        path = write(simulate_cell(p, seed=seed), Path(tmp) / f"{name}.csv", seed=seed)
                        t0 = time.perf_counter()
                        fit = identify([load_log(path)], base, timing=timing)
                        times.append(time.perf_counter() - t0)
                        for q in PARAM_NAMES:
                            e, tv = fit.estimates[q].value, truth[q]
                            err = (e - tv) * 1e3 if q.startswith("Td") or q == "Kp_Z" else 100 * (e - tv) / tv
                            worst[q] = max(worst[q], abs(err))
                    cells_txt = " ".join(
                        f"{q} {worst[q]:.1f}{'ms' if q.startswith('Td') else ('e-3' if q == 'Kp_Z' else '%')}"
                        for q in PARAM_NAMES
                    )
                    print(f"{name:<11} {form:<10} {timing:<8} {cells_txt} | {max(times):.1f} s", flush=True)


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
    one_blas_thread()  # as the command line runs identify
    n = int(next((a for a in sys.argv[1:] if a.isdigit()), 5))
    cells(n) if "--cells" in sys.argv else main(n)
