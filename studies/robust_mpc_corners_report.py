"""The corner study's verdicts and report: which rows the candidate fails and why, and the printed
tallies (the acceptance on measured and on process outputs, the fair verdict, the set-point steps,
the linear closed loops). ``studies/robust_mpc_corners.py`` runs the rows and prints these.
"""

from __future__ import annotations

import math

from two_dof_law import TwoDofIntegral

from fswmpc.metrics import MIN_STEP
from fswmpc.recipe import recipe_from_dict
from fswmpc.robustness.linear import linear_verdict, noise_gains
from fswmpc.scenarios import SCENARIOS

#: which worst errors a verdict compares: the measured ones (the acceptance), or the process's own
ERRORS = {"measured": "", "process": "_process"}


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


def print_verdicts(rows: list[dict], controllers: list[str], cand: str, judged: bool, steps: bool) -> None:
    """The acceptance of ``cand`` (measured, then process outputs), the fair verdict, the steps, acceptance 2."""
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
    if steps and rows:
        print_steps(rows, controllers)
    if "mpc" in controllers and judged and cand != "mpc" and rows:
        print(f"acceptance 2 (nominal plant, IAE {cand} / nominal MPC):")
        for r in (r for r in rows if r["plant"] == "nominal"):
            rT = r[f"{cand}.iae_T"] / max(r["mpc.iae_T"], 1e-9)
            rF = r[f"{cand}.iae_F"] / max(r["mpc.iae_F"], 1e-9)
            verdict = "pass" if max(rT, rF) <= 1.5 else "FAIL"
            print(f"  {r['scenario']:<7} T {rT:5.2f}  F {rF:5.2f}  {verdict}")
