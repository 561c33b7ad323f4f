"""``fswmpc simulate``: run one scenario with one controller in the simulated cell."""

from __future__ import annotations

from fswmpc.commands import (
    MAX_DURATION_S,
    CLIError,
    check_duration,
    check_output_path,
    check_plot_path,
    check_seed,
    controller_for,
    load_recipe_arg,
    print_json,
    resolve_scenario,
)


def register(sub) -> None:
    from fswmpc.controllers import controller_names
    from fswmpc.scenarios import LOOPS, scenario_names

    p = sub.add_parser("simulate", help="run a scenario or step-test program in the simulated cell")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--scenario", help=f"one of: {', '.join(scenario_names())}")
    what.add_argument("--program", metavar="TOML", help="step-test program (plan-steps)")
    what.add_argument(
        "--like", metavar="LOG", help="re-run a live weld in simulation: its recipe, scenario, controller, duration"
    )
    p.add_argument(
        "--controller",
        help=f"one of: {', '.join(controller_names())} (default: the recipe's [weld] controller, else integral)",
    )
    p.add_argument("--recipe", help="recipe TOML file (default: the paper's)")
    p.add_argument("--loops", choices=LOOPS, help="override which loops are closed")
    p.add_argument("--feedback", choices=("probe", "shoulder"), default="probe", help="thermocouple to regulate")
    p.add_argument("--duration", help=f"override the scenario duration [s], at most {MAX_DURATION_S:g}")
    p.add_argument("--seed", type=int, help="sensor noise seed >= 0 (default: the recipe's [cell] seed)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", metavar="PNG", help="write a figure in the paper's style")
    p.add_argument("--log", metavar="CSV", help="write the control-rate log (weld log format)")
    p.set_defaults(func=run)


def prepared_scenario(args, recipe):
    if getattr(args, "program", None):
        from fswmpc.steptest import load_program, program_scenario

        if args.loops:
            raise CLIError("--loops does not apply to --program: a step test runs with open loops")
        sc = program_scenario(load_program(args.program, recipe), recipe)
    else:
        sc = resolve_scenario(args.scenario, recipe)
    if args.loops:
        sc = sc.with_loops(args.loops)
    if args.duration is not None:
        duration = check_duration(args.duration)
        if duration <= sc.settle_s:
            raise CLIError(f"--duration {duration:g}: must exceed the scenario's settling window ({sc.settle_s:g} s)")
        sc = sc.with_duration(duration)
    return sc


def _like(args):
    """Recipe, scenario, controller and feedback of the live weld whose log is ``--like``."""
    from fswmpc.runtime.manifest import ManifestError, read_manifest, recipe_of, scenario_of

    if args.recipe or args.loops or args.duration:
        raise CLIError("--like takes the recipe, loops and duration from the weld's manifest; drop the others")
    try:
        m = read_manifest(args.like)
    except ManifestError as exc:
        raise CLIError(f"--like {args.like}: {exc}") from None
    recipe = recipe_of(m)
    return recipe, scenario_of(m, recipe), args.controller or m["controller"], m.get("feedback", args.feedback)


def check_controller(name: str) -> None:
    from fswmpc.controllers import controller_names

    if name not in controller_names():
        raise CLIError(f"unknown controller {name!r}; choose one of: {', '.join(controller_names())}")


def run(args) -> int:
    from fswmpc.loop import simulate

    check_seed(args.seed)
    check_plot_path(args.plot)
    check_output_path(args.log, "--log")
    if args.like:
        recipe, sc, controller, feedback = _like(args)
    else:
        recipe = load_recipe_arg(args.recipe)
        sc = prepared_scenario(args, recipe)
        controller, feedback = controller_for(args.controller, recipe), args.feedback
    check_controller(controller)
    try:
        res = simulate(recipe, sc, controller, seed=args.seed, feedback=feedback, log=args.log)
    except FileExistsError as exc:  # LogExists: logs are never overwritten
        raise CLIError(f"--log {args.log}: {exc.strerror}") from None
    if args.plot:
        from fswmpc.plots import plot_runs

        plot_runs([res], args.plot)
    if args.json:
        print_json(res.to_json())
        return 0
    print(f"{sc.title}  [controller: {res.controller}, {sc.duration_s:g} s simulated in {res.wall_s:.2f} s]")
    for k, v in res.metrics.as_dict().items():
        if v is not None:
            print(f"  {k:<22} {v:.4g}" if isinstance(v, float) else f"  {k:<22} {v}")
    for t, action, why in res.observed[:10]:
        print(f"  on a cell the supervisor would {action} at {t:.2f} s: {why}")
    if len(res.observed) > 10:
        print(f"  ... and {len(res.observed) - 10} more supervisor decisions")
    for name, path in (("plot", args.plot), ("log", args.log)):
        if path:
            print(f"{name}: {path}")
    return 0
