"""The multi-stage MPC against the paper's controller on every corner plant of a wide uncertainty.

The recipe is the paper's with ``[uncertainty]`` Kp_T +-50 %, K_F +-40 %, fn_hz +-30 %,
Td_T +-25 %, Td_F +-25 % (the delays separately: 2^5 = 32 corner plants). The
controllers keep Table 1 as their model; ``mpc_robust`` plans over that section's
corners (its ``robust_keys``). Every corner plant is simulated as ``[plant]`` on every
scenario with each controller, and the acceptance of the robust MPC is checked:

1. on every plant and scenario its worst |T error| and |F error| are no worse than the
   paper's integral controller's, with no fallback step and no limit violation;
2. on the nominal plant its IAE (T and F) is at most 1.5x the nominal MPC's on every scenario.

Prints one row per plant and scenario and the verdicts, and sorts the failures by the
loop they are in: a scenario that closes one loop leaves the other output to the process
(fig21's force, fig22's temperature), and an error there is only what the closed loop's
motion does to it. The verdict is given twice: on the measured errors (the acceptance)
and on the process's own outputs, without the sensors' noise. Near the noise level the
measured peak is the noise's, sampled on a revolution grid that follows the spindle speed
each controller commands: on fig21 the force is not moved at all (z* is held, the model
has no temperature -> force coupling), yet its measured peak differs by controller.
``--csv`` writes the rows; ``--linear`` adds every plant's least damped closed-loop mode
(``fswmpc.robustness.linear``) for each controller and loop set.

    python studies/robust_mpc_corners.py --jobs 2                # 33 plants x 10 scenarios, ~4 min
    python studies/robust_mpc_corners.py --delays-together       # 17 plants
    python studies/robust_mpc_corners.py --scenarios fig22,fig25 # a subset
    python studies/robust_mpc_corners.py --linear --scenarios "" # the linear verdicts only, ~10 s
    python studies/robust_mpc_corners.py --scenarios fig22 --steps --integral "Kc_F=0.0013"
                                   # the steps' IAE, overshoot and late error; a faster paper's law
    python studies/robust_mpc_corners.py --scenarios fig22 --steps --candidate integral_2dof
        --controllers integral,mpc,integral_2dof --two-dof "gain=1.4;ramp_s=1.5"  # (one line)
                                   # the paper's law with a set-point feedforward, judged instead
    ... --two-dof "oracle=1"       # the same law told each plant's K_F, Td_F and fn_hz
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import itertools
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from robust_mpc_corners_report import (  # noqa: E402, F401 (the verdicts are the study's too)
    _closed_outputs,
    failed_outputs,
    open_output_only,
    print_linear,
    print_verdicts,
)
from two_dof_law import TwoDof, TwoDofIntegral  # noqa: E402

from fswmpc.controllers import make_controller  # noqa: E402
from fswmpc.loop import simulate  # noqa: E402
from fswmpc.metrics import OUTPUT_COLUMNS, step_responses  # noqa: E402
from fswmpc.recipe import default_recipe_path, recipe_from_dict  # noqa: E402
from fswmpc.scenarios import SCENARIOS  # noqa: E402
from fswmpc.schema import load_toml  # noqa: E402

#: the acceptance's spreads (relative half-widths)
SPREADS = {"Kp_T": 0.5, "K_F": 0.4, "fn_hz": 0.3, "Td_T": 0.25, "Td_F": 0.25}
CONTROLLERS = ("integral", "mpc", "mpc_robust", "nmpc")
#: the figures judged: worst errors, fallbacks, violations, IAE
FIELDS = (
    "max_abs_err_T",
    "max_abs_err_F",
    "max_abs_err_T_process",
    "max_abs_err_F_process",
    "fallback_steps",
    "limit_violations",
    "iae_T",
    "iae_F",
)


def corner_plants(
    model, delays_together: bool = False, spreads: dict[str, float] = SPREADS
) -> dict[str, dict[str, float]]:
    """'nominal' and the 32 corners of ``spreads`` (16 with both delays at the same end) as [plant]
    tables, labelled like ``Kp_T+ K_F- ...``."""
    out = {"nominal": {}}
    for signs in itertools.product((-1, 1), repeat=len(spreads)):
        sign = dict(zip(spreads, signs, strict=True))
        if delays_together and sign["Td_T"] != sign["Td_F"]:
            continue
        label = " ".join(f"{k}{'+' if s > 0 else '-'}" for k, s in sign.items())
        out[label] = {k: getattr(model, k) * (1 + sign[k] * h) for k, h in spreads.items()}
    return out


def make_study_controller(name: str, recipe, two_dof: TwoDof):
    """A registered controller, or the study's own ``integral_2dof``."""
    return TwoDofIntegral(recipe, two_dof) if name == TwoDofIntegral.name else make_controller(name, recipe)


def run_pair(job: tuple[dict, str, dict, str, tuple[str, ...], TwoDof]) -> dict:
    """One (plant, scenario) row: every controller simulated on that plant (a process pool's unit)."""
    base, label, plant, name, controllers, two_dof = job
    recipe = recipe_from_dict({**base, "plant": plant}, f"study [plant] {label}")
    two_dof = two_dof.for_plant(recipe.model, recipe.plant)
    row = {"plant": label, "scenario": name}
    for c in controllers:
        run = simulate(recipe, SCENARIOS[name], make_study_controller(c, recipe, two_dof))
        for f in FIELDS:
            row[f"{c}.{f}"] = getattr(run.metrics, f)
        v = run.verdict
        row |= {f"{c}.runaway": v.runaway, f"{c}.would_abort": v.would_abort, f"{c}.peak_T": v.peak_process_T_degC}
        row.update({f"{c}.{k}": v for k, v in step_summary(run.trace).items()})
    return row


def step_summary(trace) -> dict[str, float]:
    """Each closed loop's set-point steps in brief, keyed ``step1_iae_F`` etc.: the first step's IAE
    (measured), the process output's largest overshoot and largest late error (its mean over the
    second up to 10 s after a step; NaN: no such step)."""
    out = {}
    for o, closed in _closed_outputs(trace.scenario.name).items():
        steps = step_responses(trace, o) if closed else []
        late = [s.err_after_process for s in steps if math.isfinite(s.err_after_process)]
        out[f"step1_iae_{o}"] = steps[0].iae if steps else math.nan
        out[f"step_overshoot_max_{o}"] = max((s.overshoot_process for s in steps), default=math.nan)
        out[f"step_err_after_max_{o}"] = max(late, default=math.nan)
        out[f"peak_past_farthest_{o}"] = _peak_past_farthest(trace, o) if steps else math.nan
    return out


def _peak_past_farthest(trace, output: str) -> float:
    """How far the process output's largest excursion from the scored start goes past the set-point's
    largest (negative: short of it). An open output that rides on this one (fig22's temperature on
    the force) is as large as this excursion: a law that comes closer to the farthest set-point
    than the bar does has the larger open output, however it gets there."""
    ref_c, _, true_c = OUTPUT_COLUMNS[output]
    scored = trace["t_s"] >= trace.scenario.settle_s
    ref, true = trace[ref_c][scored], trace.column(true_c)[scored]
    return float(np.nanmax(np.abs(true - ref[0])) - np.max(np.abs(ref - ref[0])))


def _parser() -> argparse.ArgumentParser:
    """The study's command line (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma list (default: every built-in)")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument(
        "--mpc-robust",
        default="",
        help="overrides of [controller.mpc_robust], ';'-separated: 'robust_horizon_s=0.5;weight_F=10'",
    )
    ap.add_argument(
        "--integral",
        default="",
        help="overrides of [controller.integral] (the paper's controller, the bar), ';'-separated: 'Kc_F=0.0013'",
    )
    ap.add_argument(
        "--candidate",
        default=None,
        help="the controller judged against the paper's (default mpc_robust; integral_2dof: the study's own law)",
    )
    ap.add_argument(
        "--two-dof",
        default="",
        help="settings of integral_2dof, ';'-separated: 'gain=1.4;ramp_s=1.5;Kc_F_scale=1;lag_s=0.3' (the defaults);"
        " 'oracle=1': told each plant's K_F, Td_F and fn_hz",
    )
    ap.add_argument(
        "--steps",
        action="store_true",
        help="also the set-point steps of the closed loops: first step's IAE, overshoot, error 9-10 s after",
    )
    ap.add_argument(
        "--spreads",
        default="",
        help="other relative half-widths of the corners, ';'-separated: 'Kp_T=0.2;K_F=0.2' (default: the "
        "acceptance's, " + ", ".join(f"{k} {h:g}" for k, h in SPREADS.items()) + ")",
    )
    ap.add_argument("--delays-together", action="store_true", help="both delays at the same end: 16 corners")
    ap.add_argument("--plants", help="only these plants, ';'-separated labels ('nominal', 'Kp_T+ K_F+ ...')")
    ap.add_argument("--csv", help="write the rows here")
    ap.add_argument("--jobs", type=int, default=1, help="processes (default 1)")
    ap.add_argument("--linear", action="store_true", help="also every plant's least damped linear mode")
    ap.add_argument("--seed", type=int, help="the sensors' noise seed ([cell] seed; default: the recipe's)")
    return ap


def _study_base(ap: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[dict, dict[str, float], TwoDof]:
    """The paper's recipe with the study's [uncertainty], overrides and seed, its spreads and 2-DOF settings."""
    base = load_toml(default_recipe_path())
    spreads = {**SPREADS, **_overrides(ap, "--spreads", args.spreads)}
    bad = {k: h for k, h in spreads.items() if k not in SPREADS or not isinstance(h, float) or not 0 < h < 1}
    if bad:
        ap.error(f"--spreads: {bad} not allowed; keys {', '.join(SPREADS)}, each a relative half-width in (0, 1)")
    base["uncertainty"] = {k: {"rel": h} for k, h in spreads.items()}
    for flag, section, text in (
        ("--mpc-robust", "mpc_robust", args.mpc_robust),
        ("--integral", "integral", args.integral),
    ):
        overrides = _overrides(ap, flag, text)
        if overrides:
            base.setdefault("controller", {}).setdefault(section, {}).update(overrides)
    if args.seed is not None:
        base.setdefault("cell", {})["seed"] = args.seed
    fields = {f.name for f in dataclasses.fields(TwoDof)}
    two_dof_settings = _overrides(ap, "--two-dof", args.two_dof)
    if "oracle" in two_dof_settings:
        flag = two_dof_settings["oracle"]
        two_dof_settings["oracle"] = bool(flag) if flag in (0.0, 1.0) else flag
    if set(two_dof_settings) - fields:
        ap.error(f"--two-dof: {sorted(set(two_dof_settings) - fields)} unknown; allowed: {', '.join(sorted(fields))}")
    try:
        two_dof = TwoDof(**two_dof_settings)
    except ValueError as exc:
        ap.error(f"--two-dof: {exc}")
    return base, spreads, two_dof


def _chosen_plants(ap: argparse.ArgumentParser, args: argparse.Namespace, model, spreads: dict[str, float]) -> dict:
    """The corner plants, or only those ``--plants`` names."""
    plants = corner_plants(model, args.delays_together, spreads)
    if args.plants:
        wanted = [w.strip() for w in args.plants.split(";")]
        unknown = [w for w in wanted if w not in plants]
        if unknown:
            ap.error(f"--plants: {unknown} unknown; allowed: {'; '.join(plants)}")
        plants = {w: plants[w] for w in wanted}
    return plants


def _run_rows(jobs: list[tuple], jobs_n: int, controllers: list[str], cand: str, judged: bool) -> list[dict]:
    """Every (plant, scenario) row, in ``jobs_n`` processes, each printed as it arrives."""
    rows = []
    with ProcessPoolExecutor(jobs_n) if jobs_n > 1 else _Serial() as pool:
        for row in pool.map(run_pair, jobs):
            rows.append(row)
            if "integral" in controllers and judged:
                print(
                    f"{row['plant']:<34} {row['scenario']:<7}"
                    f" T {row['integral.max_abs_err_T']:7.1f} {row[f'{cand}.max_abs_err_T']:7.1f}"
                    f"  F {row['integral.max_abs_err_F']:7.0f} {row[f'{cand}.max_abs_err_F']:7.0f}"
                    f"  fallb {row[f'{cand}.fallback_steps']:4d} viol {row[f'{cand}.limit_violations']:3d}",
                    flush=True,
                )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error("--jobs: at least 1")
    if args.seed is not None and args.seed < 0:
        ap.error("--seed: an integer >= 0")

    base, spreads, two_dof = _study_base(ap, args)
    model = recipe_from_dict(base, "study").model
    scenarios = [s for s in args.scenarios.split(",") if s]
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        ap.error(f"--scenarios: {unknown} unknown; allowed: {', '.join(SCENARIOS)}")
    controllers = args.controllers.split(",")
    cand = args.candidate or "mpc_robust"
    if args.candidate and cand not in controllers:
        ap.error(f"--candidate: {cand!r} is not among --controllers {','.join(controllers)}; add it there")
    judged = cand in controllers and cand != "integral"  # the verdicts need the candidate and the bar
    t0 = time.perf_counter()
    plants = _chosen_plants(ap, args, model, spreads)
    print(
        f"load average {os.getloadavg()[0]:.2f}; {len(scenarios)} scenarios x {len(plants)} plants x {controllers};"
        f" corners at +-{', '.join(f'{k} {h:g}' for k, h in spreads.items())}"
    )
    if args.linear:
        print_linear(base, plants, [c for c in controllers if c != TwoDofIntegral.name])
    jobs = [
        (base, label, plant, name, tuple(controllers), two_dof) for label, plant in plants.items() for name in scenarios
    ]
    rows = _run_rows(jobs, args.jobs, controllers, cand, judged)
    print(f"{len(rows)} rows in {time.perf_counter() - t0:.0f} s")
    if args.csv and rows:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    print_verdicts(rows, controllers, cand, judged, args.steps)
    return 0


def _overrides(ap: argparse.ArgumentParser, flag: str, text: str) -> dict:
    """A recipe section's overrides from ``'key=value;key=value'`` (a list where the key takes one)."""
    out = {}
    for item in filter(None, text.split(";")):
        key, eq, value = (part.strip() for part in item.partition("="))
        if not eq or not key or "=" in value:
            hint = " (robust_keys: a comma list)" if flag == "--mpc-robust" else ""
            ap.error(f"{flag}: {item!r} is not key=value; separate overrides with ';'{hint}")
        out[key] = value.split(",") if key == "robust_keys" else _number_or_text(value)
    return out


def _number_or_text(value: str) -> float | str:
    """An override's value: a number where it reads as one ('0.5'), else the text ('adaptive')."""
    try:
        return float(value)
    except ValueError:
        return value


class _Serial:
    """``ProcessPoolExecutor``'s ``map`` in this process (``--jobs 1``: tracebacks stay readable)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None

    @staticmethod
    def map(fn, items):
        return map(fn, items)


if __name__ == "__main__":
    sys.exit(main())
