"""``fswmpc weld``: a live closed-loop weld through the cell drivers, supervised and logged.

Without ``--config`` the weld runs against a virtual cell started in this
process (the drivers cannot tell it from the real one); with ``--config`` it
runs against the real cell whose ports the file names. Either way: tare the
dynamometer while the robot reports PLUNGE, wait for TRAVERSE (and two control
periods, so the revolution averages hold traverse samples only), then run the
controller at the recipe's control rate for the weld's duration, with the
safety supervisor deciding every period, and every period logged.
Exit status: 0 completed, 1 aborted by the supervisor, 130 interrupted.
"""

from __future__ import annotations

import time
from contextlib import ExitStack
from pathlib import Path

from fswmpc.commands import CLIError, load_recipe_arg, print_json, resolve_scenario


def register(sub) -> None:
    from fswmpc.controllers import controller_names
    from fswmpc.scenarios import scenario_names

    p = sub.add_parser("weld", help="weld in closed loop through the drivers (default: against a virtual cell)")
    p.add_argument("--recipe", help="recipe TOML file (default: the paper's)")
    p.add_argument("--controller", default="integral", help=f"one of: {', '.join(controller_names())}")
    p.add_argument("--scenario", default="recipe", help=f"set-points and disturbances: {', '.join(scenario_names())}")
    p.add_argument("--config", metavar="CELL.toml", help="weld on the real cell this file describes")
    p.add_argument("--faults", metavar="SPEC", help="faults for the virtual cell (see `fswmpc cell --help`)")
    p.add_argument("--duration", type=float, help="traverse time to weld [s] (default: the scenario's)")
    p.add_argument("--feedback", choices=("probe", "shoulder"), default="probe", help="thermocouple to regulate")
    p.add_argument("--log", metavar="CSV", help="weld log (default: fswmpc-weld-<time>.csv; never overwritten)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from fswmpc.commands.simulate import check_controller
    from fswmpc.controllers import make_controller
    from fswmpc.drivers.config import load_cell_config
    from fswmpc.drivers.runner import DriverCell
    from fswmpc.drivers.virtual.faults import parse_faults
    from fswmpc.loop import plan_for
    from fswmpc.runtime.log import WeldLog
    from fswmpc.runtime.loop import run_weld

    recipe = load_recipe_arg(args.recipe)
    sc = resolve_scenario(args.scenario, recipe)
    check_controller(args.controller)
    if args.config and args.faults:
        raise CLIError("--faults injects faults into the virtual cell; it cannot be used with --config")
    try:
        faults = parse_faults(args.faults)
    except ValueError as exc:
        raise CLIError(f"--faults: {exc}") from None
    duration = sc.duration_s if args.duration is None else args.duration
    if duration <= sc.settle_s:
        raise CLIError(f"--duration {duration:g}: must exceed the scenario's settling window ({sc.settle_s:g} s)")
    sc = sc.with_duration(duration)
    log_path = Path(args.log or time.strftime("fswmpc-weld-%Y%m%d-%H%M%S.csv"))
    controller = make_controller(args.controller, recipe)
    with ExitStack() as stack:
        if args.config:
            config = load_cell_config(args.config)
            where = args.config
        else:
            from fswmpc.drivers.virtual.cell import VirtualCell, VirtualOptions

            virtual = stack.enter_context(
                VirtualCell(
                    recipe, sc, faults=faults, options=VirtualOptions(approach_s=1.0, traverse_s=duration + 1.0)
                )
            )
            config = virtual.cell_config()
            where = "virtual cell"
        log = WeldLog(log_path)
        stack.callback(log.close)
        cell = stack.enter_context(DriverCell(config, feedback=args.feedback))
        cell.wait_for_phase("PLUNGE", timeout_s=30.0)
        cell.force.tare(0.3)  # tool out of contact
        cell.wait_for_phase("TRAVERSE", timeout_s=60.0)
        time.sleep(2 * recipe.control_period_s)  # let the revolution averages leave the plunge behind
        res = run_weld(recipe, controller, cell, plan_for(sc, recipe, args.feedback), duration, log=log)
        errors = list(cell.errors)
    metrics = res.metrics(sc, recipe).as_dict() if res.rows else {}
    out = {
        "status": res.status,
        "reason": res.reason,
        "controller": controller.name,
        "scenario": sc.name,
        "cell": where,
        "log": str(log_path),
        "ticks": res.ticks,
        "hold_ticks": res.hold_ticks,
        "overruns": res.overruns,
        "max_tick_ms": res.max_tick_ms,
        "driver_errors": len(errors),
        "metrics": metrics,
    }
    if args.json:
        print_json(out)
    else:
        print(f"weld {res.status} on the {where}: {res.ticks} periods, {res.hold_ticks} held, {res.overruns} late")
        if res.reason:
            print(f"  reason: {res.reason}")
        for t, text in errors[:5]:
            print(f"  driver error at {t:.2f} s: {text}")
        for key in ("iae_T", "iae_F", "max_abs_err_T", "max_abs_err_F", "limit_violations"):
            if key in metrics:
                print(f"  {key:<18} {metrics[key]:.4g}")
        print(f"log: {log_path}")
    return {"completed": 0, "aborted": 1}.get(res.status, 130)
