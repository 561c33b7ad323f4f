"""Per-step time of the MPC in a closed loop: measurement in, command out, observer included.

Runs the MPC for ``--duration`` seconds (default 60) on a scenario in the
simulated cell, once per QP solver (``--solvers``, default both: DAQP and OSQP in
the same run), and prints the median, 99th percentile and maximum of

* ``step``  -- the whole ``Controller.step`` as timed by the control loop
  (observer correction, parameter maps, QP update + solve, limiter,
  observer prediction): the figure the real-time budget is about;
* ``solve`` -- the QP part as the controller times it (vector maps, update, solve, its Python);
* ``own``   -- the solver's own time per step, as it reports it (its C code: update + solve);

plus the solver's iterations, fallback steps and how far the solver's first move
exceeded a rate limit before it was clipped (relative to the limit), which
shows that the tolerance keeps the rate limits exact. After each variant, the
ratios OSQP / DAQP of the step p50 and p99 and of the solver's own p50, from the
best run of each (the least disturbed).

Variants (``--formulation``, ``--move-blocks``) measure the alternatives the
defaults were chosen from. ``--scenarios 1,4,8,16`` measures the multi-stage MPC
(``robust = "multistage"``) with that many scenarios: the corners of the recipe's
``[uncertainty]`` over the first log2(n) of Kp_T, K_F, fn_hz, Td_F (no nominal
scenario, so the count is exact; 1 = the multi-stage code path with one plant), with
``[controller.mpc_robust]``'s solver settings; ``--band-stride 1,3`` compares soft rows
on every sample against every 3rd, ``--weights fixed,adaptive`` the fixed scenario weights
against the adaptive ones. ``--controller nmpc`` measures the nonlinear MPC instead
(``[controller.nmpc]``: one Gauss-Newton SQP step per period, its QP on the solver), ``--plant``
another ``[plant]`` (``'Kp_T=0.06;K_F=700;fn_hz=0.5'``: the hot, stiff plant whose force steps
reach the softening). do-mpc (IPOPT) on the nmpc's nonlinear problem, in the same run as the nmpc:
``benchmarks/dompc_compare.py --controller nmpc``.
Other processes on the machine distort timings: the 1-minute load average is printed, and ``--repeat`` runs each variant
several times (the best run is the least disturbed one).

    python benchmarks/mpc_step_time.py
    python benchmarks/mpc_step_time.py --formulation condensed,sparse --duration 10   # sparse: OSQP only
    python benchmarks/mpc_step_time.py --scenarios 1,4,8,16 --repeat 1
    python benchmarks/mpc_step_time.py --controller nmpc --scenario fig22 --plant "Kp_T=0.06;K_F=700;fn_hz=0.5"
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fswmpc.controllers.mpc import MPCController  # noqa: E402
from fswmpc.controllers.nmpc import NMPCController  # noqa: E402
from fswmpc.loop import simulate  # noqa: E402
from fswmpc.recipe import MPCParams, Recipe, load_recipe  # noqa: E402
from fswmpc.recipe.controllers import QP_SOLVERS  # noqa: E402
from fswmpc.scenarios import Scenario, get_scenario  # noqa: E402

#: keys whose corners make the multi-stage variants' scenarios, in this order
SCENARIO_KEYS = ("Kp_T", "K_F", "fn_hz", "Td_F")


def measure(recipe, scenario, params) -> dict:
    nonlinear = params.section == "nmpc"
    # robust = 'multistage' in params: the multi-stage MPC
    ctrl = NMPCController(recipe, params) if nonlinear else MPCController(recipe, params)
    iters: list[int] = []
    own: list[float] = []
    excess: list[float] = []
    step = ctrl.step

    def timed_step(t, meas):
        res = step(t, meas)
        if res.iterations is not None:
            iters.append(res.iterations)
            own.append(ctrl.solver_ms)
            if res.status != "fallback" and not nonlinear:  # the nmpc's moves are clipped the same way
                x = ctrl.x_last
                raw = [abs(x[i]) for i in ctrl.qp.first if i is not None]
                excess.append(max(raw) - 1.0)
        return res

    ctrl.step = timed_step
    res = simulate(recipe, scenario, ctrl)
    tr = res.trace
    solve = tr["solve_ms"][np.isfinite(tr["solve_ms"])]
    return {
        "step": tr["step_ms"],
        "solve": solve,
        "own": np.array(own)[np.isfinite(own)],
        "iters": np.array(iters),
        "excess": max(0.0, max(excess, default=0.0)),
        "fallback": res.metrics.fallback_steps,
        "violations": res.metrics.limit_violations,
        "wall_s": res.wall_s,
    }


def fmt(a: np.ndarray) -> str:
    if len(a) == 0:
        return "      -       -       -"
    return f"{np.median(a):7.3f} {np.percentile(a, 99):7.3f} {a.max():7.2f}"


def _parser() -> argparse.ArgumentParser:
    """The options; the description is the module docstring's first paragraph."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="fig26", help="scenario (default fig26: both loops always busy)")
    ap.add_argument("--duration", type=float, default=60.0, help="closed-loop seconds (default 60)")
    ap.add_argument("--formulation", default="condensed", help="comma list: condensed,sparse")
    ap.add_argument("--move-blocks", default=None, help="comma list of move_blocks values (default: recipe)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per variant (default 3)")
    ap.add_argument("--scenarios", default=None, help="comma list of multi-stage scenario counts (powers of 2, <= 16)")
    ap.add_argument(
        "--band-stride", default=None, help="comma list of robust_band_stride values (default: [controller.mpc_robust])"
    )
    ap.add_argument(
        "--weights", default="fixed", help="comma list of multi-stage robust_weights: fixed,adaptive (default fixed)"
    )
    ap.add_argument("--recipe", help="recipe TOML (default: the paper's)")
    ap.add_argument("--controller", default="mpc", choices=("mpc", "nmpc"), help="the MPC measured (default mpc)")
    ap.add_argument("--solvers", default="daqp,osqp", help="comma list of QP solvers (default daqp,osqp)")
    ap.add_argument("--plant", default="", help="[plant] keys, ';'-separated: 'Kp_T=0.06;K_F=700' (default: [model])")
    return ap


def _recipe_and_scenario(ap: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[Recipe, Scenario]:
    """The recipe with ``--plant``'s keys as its plant, and the scenario cut to ``--duration``."""
    recipe = load_recipe(args.recipe)
    if args.plant:
        try:
            plant = {k.strip(): float(v) for k, v in (item.split("=") for item in args.plant.split(";") if item)}
            recipe = dataclasses.replace(recipe, plant=recipe.model.replace(**plant))
        except (ValueError, TypeError) as exc:
            ap.error(f"--plant: {args.plant!r}: {exc}")
    sc = get_scenario(args.scenario, recipe)
    if args.duration <= sc.settle_s:  # timing only: metrics' settling window does not matter
        sc = dataclasses.replace(sc, settle_s=0.0)
    return recipe, sc.with_duration(args.duration)


def _variants(
    ap: argparse.ArgumentParser, args: argparse.Namespace, recipe: Recipe, base: MPCParams, blocks: list[int]
) -> list[tuple[str, MPCParams]]:
    """(name, tuning) of every variant asked for: formulations x move blocks, then the multi-stage counts."""
    weights = args.weights.split(",")
    variants = []
    for form in args.formulation.split(","):
        for mb in blocks:
            prm = dataclasses.replace(base, formulation=form, move_blocks=mb)
            if form == "sparse":  # far slower: give it room instead of measuring fallbacks
                prm = dataclasses.replace(prm, max_iter=max(prm.max_iter, 4000), time_budget_ms=1000.0)
            variants.append((f"{form} blocks={mb}", prm))
    for count in [] if args.scenarios is None else [int(c) for c in args.scenarios.split(",")]:
        n_keys = int(round(math.log2(count)))
        if 2**n_keys != count or n_keys > len(SCENARIO_KEYS):
            ap.error(f"--scenarios: {count} is not one of 1, 2, 4, 8, 16")
        robust = recipe.controller("mpc_robust")  # its solver settings
        strides = [robust.robust_band_stride] if args.band_stride is None else args.band_stride.split(",")
        for stride in strides:
            for w in weights if count > 1 else ["fixed"]:  # one scenario has nothing to weigh
                prm = dataclasses.replace(
                    robust,
                    robust_keys=SCENARIO_KEYS[:n_keys],
                    robust_nominal_weight=0.0,
                    robust_band_stride=int(stride),
                    robust_weights=w,
                )
                tag = "" if w == "fixed" else " adaptive"
                variants.append((f"multistage S={count} rows/{stride}{tag}", prm))
    return variants


def _time_variant(recipe: Recipe, sc: Scenario, name: str, prm: MPCParams, solvers: list[str], repeat: int) -> None:
    """One line per run and solver; then, with both solvers, OSQP / DAQP from each one's least disturbed run."""
    best: dict[str, dict] = {}
    for solver in ["osqp"] if prm.formulation == "sparse" else solvers:  # the sparse form is OSQP's only
        sprm = dataclasses.replace(prm, solver=solver)
        for i in range(repeat):
            m = measure(recipe, sc, sprm)
            it = m["iters"]
            its = f"{np.median(it):4.0f} {np.percentile(it, 99):4.0f} {it.max():4d}" if len(it) else "-"
            print(
                f"{name + ' ' + solver:<40} {i + 1:>3}  {fmt(m['step'])}     {fmt(m['solve'])}     {fmt(m['own'])}"
                f"      {its:<16} {m['fallback']:>5} {m['violations']:>4} {m['excess']:>11.2e}"
            )
            if solver not in best or np.percentile(m["step"], 99) < np.percentile(best[solver]["step"], 99):
                best[solver] = m
    if {"daqp", "osqp"} <= set(best):
        d, o = best["daqp"], best["osqp"]
        ratio = [np.percentile(o["step"], q) / np.percentile(d["step"], q) for q in (50, 99)]
        own = np.median(o["own"]) / np.median(d["own"]) if len(d["own"]) and len(o["own"]) else float("nan")
        print(
            f"{name:<40}      osqp/daqp: step p50 {ratio[0]:.2f}x, p99 {ratio[1]:.2f}x; "
            f"solver's own p50 {own:.1f}x; load average {os.getloadavg()[0]:.2f}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    solvers = args.solvers.split(",")
    if not set(solvers) <= set(QP_SOLVERS):
        ap.error(f"--solvers: {args.solvers!r}; allowed: {', '.join(QP_SOLVERS)}")
    if not set(args.weights.split(",")) <= {"fixed", "adaptive"}:
        ap.error(f"--weights: {args.weights!r}; allowed: fixed, adaptive")

    recipe, sc = _recipe_and_scenario(ap, args)
    base = recipe.controller(args.controller)
    blocks = [base.move_blocks] if args.move_blocks is None else [int(b) for b in args.move_blocks.split(",")]
    steps = int(round(sc.duration_s / recipe.control_period_s))
    load = os.getloadavg()[0]
    print(
        f"{args.controller} per-step time, {sc.name} for {sc.duration_s:g} s ({steps} steps), "
        f"horizon {base.horizon_s:g} s, eps {base.eps_abs:g}/{base.eps_rel:g} "
        f"(mpc_robust {recipe.controller('mpc_robust').eps_abs:g}); "
        f"load average {load:.2f} on {os.cpu_count()} cores"
    )
    variants = _variants(ap, args, recipe, base, blocks)  # after the header: a bad --scenarios errs below it
    head = "step ms p50     p99     max  solve ms p50     p99     max   own ms p50     p99     max  iter p50 p99 max"
    print(f"{'variant':<40} {'run':>3}  {head} fallb viol rate excess")
    for name, prm in variants:
        _time_variant(recipe, sc, name, prm, solvers, args.repeat)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
