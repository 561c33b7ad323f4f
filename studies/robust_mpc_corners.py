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

from two_dof_law import TwoDof, TwoDofIntegral  # noqa: E402

from fswmpc.controllers import make_controller  # noqa: E402
from fswmpc.loop import simulate  # noqa: E402
from fswmpc.metrics import MIN_STEP, OUTPUT_COLUMNS, step_responses  # noqa: E402
from fswmpc.recipe import default_recipe_path, recipe_from_dict  # noqa: E402
from fswmpc.robustness.linear import linear_verdict, noise_gains  # noqa: E402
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
#: which worst errors a verdict compares: the measured ones (the acceptance), or the process's own
ERRORS = {"measured": "", "process": "_process"}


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


def failed_outputs(row: dict, errors: str = "measured", candidate: str = "mpc_robust") -> list[str]:
    """What keeps the candidate's row from passing: 'T'/'F' (worse worst error), 'fallback', 'violation'.

    ``errors``: "measured" compares the worst errors of the measured outputs (the acceptance);
    "process" those of the process's own outputs, without the sensors' noise.
    """
    sfx = ERRORS[errors]
    c = candidate
    out = [o for o in ("T", "F") if row[f"{c}.max_abs_err_{o}{sfx}"] > row[f"integral.max_abs_err_{o}{sfx}"]]
    if row[f"{c}.fallback_steps"] > 0:
        out.append("fallback")
    if row[f"{c}.limit_violations"] > 0:
        out.append("violation")
    return out


#: The fair verdict's tolerances: worse than the paper's law only beyond these in worst error (the
#: sensors' noise is below them), fig22's process-force overshoot beyond max(25 N, the paper's law's
#: + 10 N), and its mean |F* - F| over 9-10 s after each step beyond 10 N.
FAIR_T_DEGC, FAIR_F_N = 0.5, 25.0
FAIR_OVERSHOOT_N, FAIR_OVERSHOOT_OVER_N, FAIR_LATE_N = 25.0, 10.0, 10.0


def fair_failures(row: dict, candidate: str) -> list[str]:
    """What keeps the candidate's row from passing the fair verdict: 'runaway', 'abort', 'fallback',
    'violation'; on fig22 'overshoot' and 'late' (its open temperature is not compared); elsewhere
    'T' / 'F' (worse than the paper's law beyond FAIR_T_DEGC / FAIR_F_N in measured worst error)."""
    c = candidate
    out = []
    if row[f"{c}.runaway"]:
        out.append("runaway")
    if row[f"{c}.would_abort"]:
        out.append("abort")
    if row[f"{c}.fallback_steps"] > 0:
        out.append("fallback")
    if row[f"{c}.limit_violations"] > 0:
        out.append("violation")
    if row["scenario"] == "fig22":
        bar = max(FAIR_OVERSHOOT_N, row["integral.step_overshoot_max_F"] + FAIR_OVERSHOOT_OVER_N)
        if row[f"{c}.step_overshoot_max_F"] > bar:
            out.append("overshoot")
        if row[f"{c}.step_err_after_max_F"] > FAIR_LATE_N:
            out.append("late")
        return out
    for o, tol in (("T", FAIR_T_DEGC), ("F", FAIR_F_N)):
        if row[f"{c}.max_abs_err_{o}"] > row[f"integral.max_abs_err_{o}"] + tol:
            out.append(o)
    return out


def print_fair(rows: list[dict], controllers: list[str]) -> None:
    """The fair verdict's count per controller, its failures by kind, and the failing pairs."""
    print(
        f"fair verdict (no runaway, abort, fallback or violation; fig22: overshoot <= max({FAIR_OVERSHOOT_N:g} N,"
        f" the paper's law's + {FAIR_OVERSHOOT_OVER_N:g} N), |F* - F| 9-10 s after a step <= {FAIR_LATE_N:g} N;"
        f" elsewhere worst error within {FAIR_T_DEGC:g} degC / {FAIR_F_N:g} N of the paper's law's):"
    )
    for c in controllers:
        if c == "integral":
            continue
        fails = [(r, fair_failures(r, c)) for r in rows]
        bad = [(r, f) for r, f in fails if f]
        kinds: dict[str, int] = {}
        for _, f in bad:
            for k in f:
                kinds[k] = kinds.get(k, 0) + 1
        tally = ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())) or "none"
        print(f"  {c}: {len(rows) - len(bad)} of {len(rows)} pairs pass; failures: {tally}")
        for r, f in bad:
            print(
                f"    {c} fails: {r['plant']:<34} {r['scenario']:<7} {','.join(f)}:"
                f" T {r[f'{c}.max_abs_err_T']:.1f} vs {r['integral.max_abs_err_T']:.1f} degC,"
                f" F {r[f'{c}.max_abs_err_F']:.0f} vs {r['integral.max_abs_err_F']:.0f} N,"
                f" overshoot {r[f'{c}.step_overshoot_max_F']:.0f} vs {r['integral.step_overshoot_max_F']:.0f} N,"
                f" late {r[f'{c}.step_err_after_max_F']:.1f} N, peak T {r[f'{c}.peak_T']:.1f} degC,"
                f" fallbacks {r[f'{c}.fallback_steps']}"
            )


def _closed_outputs(scenario: str) -> dict[str, bool]:
    """Which outputs the scenario's closed loops regulate ('T', 'F')."""
    sc = SCENARIOS[scenario]
    return {"T": sc.temperature_loop, "F": sc.force_loop}


def open_output_only(row: dict, errors: str = "measured", candidate: str = "mpc_robust") -> bool:
    """The row fails only on the output of a loop its scenario leaves open."""
    closed = _closed_outputs(row["scenario"])
    fails = failed_outputs(row, errors, candidate)
    return bool(fails) and all(f in closed and not closed[f] for f in fails)


def print_failures(rows: list[dict], errors: str, candidate: str = "mpc_robust") -> None:
    """The rows that fail on ``errors``, then a tally by scenario and output."""
    sfx = ERRORS[errors]
    c = candidate
    worse = [r for r in rows if failed_outputs(r, errors, c)]
    for r in worse:
        print(
            f"  fails: {r['plant']:<34} {r['scenario']:<7} "
            f"T {r[f'{c}.max_abs_err_T{sfx}']:.1f} vs {r[f'integral.max_abs_err_T{sfx}']:.1f} degC, "
            f"F {r[f'{c}.max_abs_err_F{sfx}']:.0f} vs {r[f'integral.max_abs_err_F{sfx}']:.0f} N, "
            f"fallbacks {r[f'{c}.fallback_steps']}, violations {r[f'{c}.limit_violations']}"
            + ("  (open loop's output only)" if open_output_only(r, errors, c) else "")
        )
    print(f"{errors} errors, failures by scenario and output (o: the output of a loop the scenario leaves open):")
    tally: dict[tuple[str, str], list[float]] = {}
    for r in worse:
        closed = _closed_outputs(r["scenario"])
        for f in failed_outputs(r, errors, c):
            key = (r["scenario"], f if f not in closed or closed[f] else f"{f} (o)")
            excess = r[f"{c}.max_abs_err_{f}{sfx}"] - r[f"integral.max_abs_err_{f}{sfx}"] if f in closed else 0.0
            tally.setdefault(key, []).append(excess)
    for (name, what), ex in sorted(tally.items()):
        unit = "degC" if what.startswith("T") else "N" if what.startswith("F") else ""
        span = f", worse by {min(ex):.1f} .. {max(ex):.1f} {unit}" if unit else ""
        print(f"  {name:<7} {what:<10} {len(ex):3d}{span}")
    n_open = sum(open_output_only(r, errors, c) for r in worse)
    print(f"  {n_open} of the {len(worse)} fail only on the output of a loop their scenario leaves open")


def print_steps(rows: list[dict], controllers: list[str]) -> None:
    """Per scenario and closed loop with set-point steps: the nominal plant's first-step IAE per
    controller (and against the nominal MPC's), and over all plants the largest overshoot and
    the largest late error (the mean over 9-10 s after a step), of the process outputs."""
    print("set-point steps of the closed loops (process outputs; IAE of the measured, nominal plant's first step):")
    for name in dict.fromkeys(r["scenario"] for r in rows):
        mine = [r for r in rows if r["scenario"] == name]
        nominal = next((r for r in mine if r["plant"] == "nominal"), None)
        for o, unit in (("T", "degC"), ("F", "N")):
            if all(math.isnan(r[f"{controllers[0]}.step1_iae_{o}"]) for r in mine):
                continue
            for c in controllers:
                over = max(mine, key=lambda r: r[f"{c}.step_overshoot_max_{o}"])
                late = max(r[f"{c}.step_err_after_max_{o}"] for r in mine)
                first = ""
                if nominal is not None:
                    first = f"first step IAE {nominal[f'{c}.step1_iae_{o}']:7.1f}"
                    if "mpc" in controllers:
                        ref = max(nominal[f"mpc.step1_iae_{o}"], 1e-9)
                        first += f" ({nominal[f'{c}.step1_iae_{o}'] / ref:4.2f}x mpc's)"
                small = MIN_STEP[o] / 20
                n_over = sum(r[f"{c}.step_overshoot_max_{o}"] > small for r in mine)
                past = [r[f"{c}.peak_past_farthest_{o}"] for r in mine]
                short = [-p for p in past if p < 0]
                print(
                    f"  {name:<7} {o} {c:<10} {first}  overshoot up to {over[f'{c}.step_overshoot_max_{o}']:6.1f}"
                    f" {unit} ({over['plant']}), on {n_over} of {len(mine)} plants > {small:g};"
                    f" error 9-10 s after a step up to {late:6.1f} {unit}; peak past the farthest set-point"
                    f" {min(past):+.1f} .. {max(past):+.1f} {unit}, short of it on {len(short)} plants"
                    + (f" (by {min(short):.1f} .. {max(short):.1f})" if short else "")
                )


def print_linear(recipe_base: dict, plants: dict[str, dict], controllers: list[str]) -> None:
    """Every plant's least damping ratio per controller (both loops / temperature only / force
    only), and how much of the force sensor's noise its loops pass to the process force."""
    recipe = recipe_from_dict(recipe_base, "study")
    model = recipe.model
    loop_sets = (((True, True), "both"), ((True, False), "T"), ((False, True), "F"))
    print(
        "least damping ratio of the linear closed loop (both loops / T only / F only),"
        " and the process force's rms per unit rms of force sensor noise (both loops):"
    )
    worst: dict[str, tuple[float, str]] = {}
    noisiest: dict[str, tuple[float, str]] = {}
    for label, plant in plants.items():
        p = model.replace(**plant) if plant else model
        cells = []
        for c in controllers:
            ds = [linear_verdict(recipe, c, p, loops).damping for loops, _ in loop_sets]
            g = float(noise_gains(recipe, c, p)[1, 1])
            cells.append(f"{c} {' '.join(f'{d:6.3f}' for d in ds)} noise {g:5.3f}")
            if c not in worst or min(ds) < worst[c][0]:
                worst[c] = (min(ds), label)
            if c not in noisiest or g > noisiest[c][0]:
                noisiest[c] = (g, label)
        print(f"  {label:<34} " + "   ".join(cells))
    for c, (d, label) in worst.items():
        g, glabel = noisiest[c]
        print(f"  least over the plants: {c} damping {d:.3f} ({label}); most noise {g:.3f} ({glabel})")


def main(argv: list[str] | None = None) -> int:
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
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error("--jobs: at least 1")
    if args.seed is not None and args.seed < 0:
        ap.error("--seed: an integer >= 0")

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
    rows = []
    t0 = time.perf_counter()
    plants = corner_plants(model, args.delays_together, spreads)
    if args.plants:
        wanted = [w.strip() for w in args.plants.split(";")]
        unknown = [w for w in wanted if w not in plants]
        if unknown:
            ap.error(f"--plants: {unknown} unknown; allowed: {'; '.join(plants)}")
        plants = {w: plants[w] for w in wanted}
    print(
        f"load average {os.getloadavg()[0]:.2f}; {len(scenarios)} scenarios x {len(plants)} plants x {controllers};"
        f" corners at +-{', '.join(f'{k} {h:g}' for k, h in spreads.items())}"
    )
    if args.linear:
        print_linear(base, plants, [c for c in controllers if c != TwoDofIntegral.name])
    jobs = [
        (base, label, plant, name, tuple(controllers), two_dof) for label, plant in plants.items() for name in scenarios
    ]
    with ProcessPoolExecutor(args.jobs) if args.jobs > 1 else _Serial() as pool:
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
    print(f"{len(rows)} rows in {time.perf_counter() - t0:.0f} s")
    if args.csv and rows:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if "integral" in controllers and judged and rows:
        passed = sum(not failed_outputs(r, candidate=cand) for r in rows)
        print(f"acceptance 1 ({cand}): {passed} of {len(rows)} (plant, scenario) pass")
        print_failures(rows, "measured", cand)
        noise = [r for r in rows if failed_outputs(r, candidate=cand) and not failed_outputs(r, "process", cand)]
        passed = sum(not failed_outputs(r, "process", cand) for r in rows)
        print(
            f"on the process's own outputs (no sensor noise): {passed} of {len(rows)} pass; {len(noise)} of the "
            "failures above fail on the measured errors only (the sensors' noise decides them)"
        )
        print_failures(rows, "process", cand)
    if "integral" in controllers and rows:
        print_fair(rows, [c for c in controllers if c != TwoDofIntegral.name])
    if args.steps and rows:
        print_steps(rows, controllers)
    if "mpc" in controllers and judged and cand != "mpc" and rows:
        print(f"acceptance 2 (nominal plant, IAE {cand} / nominal MPC):")
        for r in (r for r in rows if r["plant"] == "nominal"):
            rT = r[f"{cand}.iae_T"] / max(r["mpc.iae_T"], 1e-9)
            rF = r[f"{cand}.iae_F"] / max(r["mpc.iae_F"], 1e-9)
            verdict = "pass" if max(rT, rF) <= 1.5 else "FAIL"
            print(f"  {r['scenario']:<7} T {rT:5.2f}  F {rF:5.2f}  {verdict}")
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
