"""Coverage of identify's 95 % intervals: how often each contains the true value (run by hand).

    python benchmarks/identify_coverage.py [SEEDS] [--timing MODE] [--only SET,SET]

Parameter sets: the three plants of the independent 1 kHz cell of the tests
(``tests/cell_logs.py``: raw 500 Hz logs with ripple, no robot tick) and
fswmpc's own simulated cell on Table 1 and on one plant of the round-trip
tests (20 Hz logs of revolution averages, the planned program). For each set
and seed: make the log, identify, and count per parameter whether the
interval holds the truth. Prints a table parameter x set of coverage in
percent, the mean interval half-width relative to the spread of the
estimates over the seeds (about 1.96 for an honest interval of an unbiased
estimate), and the fit times.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np  # noqa: E402
from cell_logs import PARAMETER_SETS, simulate_cell, whole_cell_delays, write_uniform  # noqa: E402
from test_identification import PLANTS  # noqa: E402

from fswmpc.identification import PARAM_NAMES, identify, load_log  # noqa: E402
from fswmpc.identification.steptest import plan_steps, program_scenario  # noqa: E402
from fswmpc.logformat import WeldLog  # noqa: E402
from fswmpc.loop import simulate  # noqa: E402
from fswmpc.recipe import load_recipe, recipe_from_dict  # noqa: E402
from fswmpc.threads import one_blas_thread  # noqa: E402

SIM_SETS = {"sim_table1": {}, "sim_thermal": PLANTS["thermal"]}


def _independent(name: str, seed: int, tmp: Path):
    p = PARAMETER_SETS[name]
    path = write_uniform(simulate_cell(p, seed=seed), tmp / f"{name}_{seed}.csv", seed=seed)
    return load_log(path), {**p, **whole_cell_delays(p)}


def _sim(name: str, seed: int, base, program):
    plant = recipe_from_dict({**base.raw, "plant": SIM_SETS[name]}, name)
    tr = simulate(plant, program_scenario(program, plant), seed=seed).trace
    log = WeldLog("sim", tr["t_s"], tr["rpm_cmd"], tr["z_cmd_mm"], tr["T_probe_degC"], tr["F_N"])
    return log, {p: getattr(plant.plant, p) for p in PARAM_NAMES}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("seeds", nargs="?", type=int, default=40)
    ap.add_argument("--timing", default="estimate")
    ap.add_argument("--only", default="", help="comma-separated set names")
    args = ap.parse_args()
    one_blas_thread()  # many small fits, as the command line runs them
    base = load_recipe()
    program = plan_steps(base).program
    sets = [*PARAMETER_SETS, *SIM_SETS]
    if args.only:
        sets = [s for s in sets if s in args.only.split(",")]
    table: dict[str, dict[str, float]] = {}
    ratio: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmpdir:
        for name in sets:
            hits = dict.fromkeys(PARAM_NAMES, 0)
            values: dict[str, list[float]] = {p: [] for p in PARAM_NAMES}
            halves: dict[str, list[float]] = {p: [] for p in PARAM_NAMES}
            times = []
            for seed in range(1, args.seeds + 1):
                if name in SIM_SETS:
                    log, truth = _sim(name, seed, base, program)
                else:
                    log, truth = _independent(name, seed, Path(tmpdir))
                t0 = time.perf_counter()
                fit = identify([log], base, timing=args.timing)
                times.append(time.perf_counter() - t0)
                for p in PARAM_NAMES:
                    lo, hi = fit.estimates[p].ci95
                    hits[p] += lo <= truth[p] <= hi
                    values[p].append(fit.estimates[p].value)
                    halves[p].append(0.5 * (hi - lo))
            table[name] = {p: 100.0 * hits[p] / args.seeds for p in PARAM_NAMES}
            ratio[name] = {
                p: float(np.mean(halves[p]) / np.std(values[p])) if args.seeds > 1 else float("nan")
                for p in PARAM_NAMES
            }
            print(f"{name}: {args.seeds} seeds, fit {min(times):.1f}-{max(times):.1f} s", flush=True)
    print(f"\ncoverage of the 95 % intervals [%], {args.seeds} seeds per set, --timing {args.timing}")
    print(f"{'param':<7}" + "".join(f"{s:>13}" for s in table))
    for p in PARAM_NAMES:
        print(f"{p:<7}" + "".join(f"{table[s][p]:13.0f}" for s in table))
    print(f"{'worst':<7}" + "".join(f"{min(table[s].values()):13.0f}" for s in table))
    print("\nmean half-width / spread of the estimates over the seeds (1.96 = honest and unbiased)")
    for p in PARAM_NAMES:
        print(f"{p:<7}" + "".join(f"{ratio[s][p]:13.2f}" for s in table))


if __name__ == "__main__":
    main()
