"""``fswmpc weld``: a live closed-loop weld through the cell drivers, supervised and logged.

Without ``--config`` the weld runs against a virtual cell started in this
process (the drivers cannot tell it from the real one); with ``--config`` it
runs against the real cell whose ports the file names. The procedure, the
supervisor and the exit sequence live in :mod:`fswmpc.runtime`; this module
only parses the arguments and prints how the weld ended.
Exit status: 0 completed, 1 aborted, 130 interrupted (SIGINT or SIGTERM), 2 bad input.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from fswmpc.commands import CLIError, check_duration, controller_for, load_recipe_arg, print_json, resolve_scenario

#: Longest traverse `fswmpc weld` accepts [s].
MAX_WELD_S = 3600.0


def register(sub) -> None:
    from fswmpc.controllers import controller_names
    from fswmpc.scenarios import scenario_names

    p = sub.add_parser("weld", help="weld in closed loop through the drivers (default: against a virtual cell)")
    p.add_argument("--recipe", help="recipe TOML file (default: the paper's)")
    p.add_argument(
        "--controller",
        help=f"one of: {', '.join(controller_names())} (default: the recipe's [weld] controller, else integral)",
    )
    p.add_argument("--scenario", default="recipe", help=f"set-points and disturbances: {', '.join(scenario_names())}")
    p.add_argument("--config", metavar="CELL.toml", help="weld on the real cell this file describes")
    p.add_argument("--faults", metavar="SPEC", help="faults for the virtual cell (see `fswmpc cell --help`)")
    p.add_argument("--duration", help=f"traverse time to weld [s], at most {MAX_WELD_S:g} (default: the scenario's)")
    p.add_argument("--feedback", choices=("probe", "shoulder"), default="probe", help="thermocouple to regulate")
    p.add_argument("--log", metavar="CSV", help="weld log (default: fswmpc-weld-<time>.csv; never overwritten)")
    p.add_argument("--shadow", metavar="NAME", help="also run this controller in shadow mode (logged, never sent)")
    p.add_argument("--switch-to", metavar="NAME", help="hand over to this controller during the traverse (bumpless)")
    p.add_argument("--switch-at", metavar="S", help="when to hand over [s from the first period]")
    p.add_argument("--json", action="store_true", help="print the result as JSON (no live view)")
    p.add_argument("--quiet", action="store_true", help="no live view while welding (it is off when not on a terminal)")
    p.set_defaults(func=run)


def run(args) -> int:
    from fswmpc.runtime.cellio import StopRequest
    from fswmpc.runtime.procedure import operator_signals

    stop = StopRequest()
    with operator_signals(stop):  # from the start: a signal during the set-up stops the weld cleanly too
        return _run(args, stop)


def _run(args, stop) -> int:
    from fswmpc.commands.simulate import check_controller
    from fswmpc.drivers.config import load_cell_config
    from fswmpc.drivers.virtual.faults import parse_faults
    from fswmpc.runtime.procedure import CellOpenError, weld_on_cell
    from fswmpc.runtime.report import shadow_summary

    recipe = load_recipe_arg(args.recipe)
    sc = resolve_scenario(args.scenario, recipe)
    args.controller = controller_for(args.controller, recipe)
    check_controller(args.controller)
    if args.config and args.faults:
        raise CLIError("--faults injects faults into the virtual cell; it cannot be used with --config")
    try:
        faults = parse_faults(args.faults)
    except ValueError as exc:
        raise CLIError(f"--faults: {exc}") from None
    duration = sc.duration_s if args.duration is None else check_duration(args.duration, "--duration", MAX_WELD_S)
    if duration <= sc.settle_s:
        print(f"note: --duration {duration:g} s ends within the settling window ({sc.settle_s:g} s): no metrics")
    for option, name in (("--shadow", args.shadow), ("--switch-to", args.switch_to)):
        if name is not None:
            try:
                check_controller(name)
            except CLIError as exc:
                raise CLIError(f"{option}: {exc}") from None
    if (args.switch_to is None) != (args.switch_at is None):
        raise CLIError("--switch-to and --switch-at go together (e.g. --switch-to mpc --switch-at 15)")
    switch_at = None
    if args.switch_at is not None:
        switch_at = check_duration(args.switch_at, "--switch-at", MAX_WELD_S)
        if switch_at >= duration:
            raise CLIError(f"--switch-at {switch_at:g}: must be within the weld's {duration:g} s")
    config = load_cell_config(args.config) if args.config else None
    log_path = Path(args.log or time.strftime("fswmpc-weld-%Y%m%d-%H%M%S.csv"))
    try:
        out = weld_on_cell(
            recipe,
            args.controller,
            sc,
            duration,
            log_path,
            config=config,
            config_name=args.config or "",
            faults=faults,
            feedback=args.feedback,
            stop=stop,
            shadow=args.shadow,
            switch_to=args.switch_to,
            switch_at_s=switch_at,
            live=not (args.quiet or args.json) and sys.stderr.isatty(),
        )
    except CellOpenError as exc:  # nothing moved: the loops never closed
        raise CLIError(f"weld not started: {exc}") from None
    res = out.result
    metrics = res.metrics(out.scenario, recipe)
    shadow = shadow_summary(res.trace())
    summary = {
        "status": res.status,
        "reason": res.reason,
        "controller": out.controller,
        "scenario": out.scenario.name,
        "cell": out.cell,
        "log": str(out.log_path),
        "ticks": res.ticks,
        "hold_ticks": res.hold_ticks,
        "degraded_ticks": res.degraded_ticks,
        "overruns": res.overruns,
        "skipped": res.skipped,
        "max_tick_ms": res.max_tick_ms,
        "exit_sequence": [{"step": s.name, "ok": s.ok, "detail": s.detail, "t_s": s.t_s} for s in res.exit_steps],
        "exit_ok": res.exit_ok,
        "driver_errors": out.driver_error_count,
        "shadow": {"controller": args.shadow, **shadow} if shadow else None,
        "metrics": metrics.as_dict() if metrics is not None else None,
    }
    if args.json:
        print_json(summary)
    else:
        print(
            f"weld {res.status} on the {out.cell}: {res.ticks} periods, {res.hold_ticks} held, "
            f"{res.degraded_ticks} degraded, {res.overruns} late"
        )
        if res.reason:
            print(f"  reason: {res.reason}")
        for s in res.exit_steps:
            print(f"  exit {'ok    ' if s.ok else 'FAILED'} {s.name}: {s.detail}")
        for _t, text in out.driver_errors[:5]:
            print(f"  driver error: {text}")
        if out.driver_error_count > 5:
            print(f"  ... {out.driver_error_count - 5} more driver errors (see the log)")
        if shadow:
            print(
                f"  shadow {args.shadow}: |w* - shadow| mean {shadow['rpm_diff_mean']:.1f} max "
                f"{shadow['rpm_diff_max']:.1f} rpm, |z* - shadow| mean {shadow['z_diff_mean_mm']:.3f} max "
                f"{shadow['z_diff_max_mm']:.3f} mm over {shadow['periods']} periods"
            )
        if metrics is None:
            print(f"  no metrics: the weld ended before the settling window ({out.scenario.settle_s:g} s) was over")
        else:
            m = metrics.as_dict()
            for key in ("iae_T", "iae_F", "max_abs_err_T", "max_abs_err_F", "limit_violations"):
                print(f"  {key:<18} {'n/a' if m[key] is None else format(m[key], '.4g')}")
        print(f"log: {out.log_path}")
    if res.error:
        sys.stderr.write(f"the weld was stopped safely after an unexpected error:\n{res.error}")
    return res.exit_code
