"""``fswmpc simulate``: run one scenario with one controller in the simulated cell."""

from __future__ import annotations

from fswmpc.commands.common import (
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
    what.add_argument(
        "--scenario",
        help=f"one of: {', '.join(scenario_names())}, a [scenario.NAME] of the recipe, or FILE.toml:NAME",
    )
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
    p.add_argument(
        "--repeat",
        type=int,
        metavar="N",
        help=f"weld the same part N times (1..{MAX_REPEAT}) with weld-to-weld variation: another noise seed, "
        "the disturbances shifted by up to +-1 mm, a slightly different plate temperature",
    )
    p.add_argument("--learn", action="store_true", help="with --repeat: learn the feedforward between welds")
    p.add_argument(
        "--shift",
        metavar="MM",
        type=float,
        help="the part sits MM further along the seam than programmed (with --repeat: the welds before the last "
        "in place, only the last shifted; the JSON gives that weld's dip_degC and floor_degC)",
    )
    p.add_argument(
        "--part-offset",
        metavar="MM",
        type=float,
        help="registration: the weld is told the part sits MM further on, and reads the table by part position",
    )
    p.set_defaults(func=run)


#: Most welds of one --repeat series.
MAX_REPEAT = 100


def prepared_scenario(args, recipe):
    if getattr(args, "program", None):
        from fswmpc.identification.steptest import load_program, program_scenario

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
    """Recipe, scenario, controller and feedback of the live weld whose log is ``--like``
    (its manifest, checked: a manifest it cannot use is a LogFormatError naming it)."""
    from fswmpc.logformat import read_run_manifest

    if args.recipe or args.loops or args.duration:
        raise CLIError("--like takes the recipe, loops and duration from the weld's manifest; drop the others")
    run = read_run_manifest(args.like)
    m = run.data
    return run.recipe, run.scenario, args.controller or m["controller"], m.get("feedback", args.feedback)


def check_controller(name: str) -> None:
    from fswmpc.controllers import controller_names

    if name not in controller_names():
        raise CLIError(f"unknown controller {name!r}; choose one of: {', '.join(controller_names())}")


def _repeat(args) -> int:
    """``--repeat N [--learn]``: the same part welded N times, learning between welds."""
    from fswmpc.learning.repeat import repeat_welds

    if args.like or args.program:
        raise CLIError("--repeat takes a --scenario (a part to weld again and again)")
    if args.log:
        raise CLIError("--log does not apply to --repeat; weld once with --log, or use fswmpc learn on weld logs")
    if not 1 <= args.repeat <= MAX_REPEAT:
        raise CLIError(f"--repeat {args.repeat}: allowed: 1 to {MAX_REPEAT} welds")
    recipe = load_recipe_arg(args.recipe)
    sc = prepared_scenario(args, recipe)
    controller = args.controller or "integral"
    check_controller(controller)
    if args.part_offset is not None:
        raise CLIError("--part-offset applies to one weld; a --repeat series draws each part's place itself")
    res = repeat_welds(
        recipe,
        sc,
        controller,
        args.repeat,
        learning=args.learn,
        seed=args.seed,
        feedback=args.feedback,
        last_shift_mm=args.shift,
    )
    if args.plot:
        from fswmpc.learning.plots import plot_convergence

        plot_convergence([res], args.plot, title=f"{sc.title}: {res.controller}, {args.repeat} welds")
    if args.json:
        print_json(res.to_json())
        return 0
    what = "learning between welds" if args.learn else "no learning"
    print(f"{sc.title}  [controller: {res.controller}, {args.repeat} welds, {what}]")
    print(
        f"  {'weld':>4} {'jitter mm':>9} {'plate degC':>10} {'max|eT| degC':>12} {'floor degC':>10} "
        f"{'max|eF| N':>9} {'iae_T':>7} {'error':>7} {'viol':>4}"
    )
    for it in res.iterations:
        m, v = it.metrics, it.variation
        print(
            f"  {it.index + 1:>4} {v.jitter_mm:>+9.2f} {v.plate_degC:>+10.2f} {m.max_abs_err_T:>12.2f} "
            f"{it.floor_degC:>10.2f} {m.max_abs_err_F:>9.0f} {m.iae_T:>7.2f} {it.error:>7.4f} {m.limit_violations:>4}"
        )
    print(
        "  floor: the max|eT| that no controller can go below with a table learned for the part in place,"
        " when it sits 'jitter' off (fswmpc.learning.floor)"
    )
    stop = next((it for it in res.iterations if it.stopped), None)
    if stop is not None:
        print(f"  after weld {stop.index + 1}: {stop.message}")
    if args.shift is not None:
        last = res.iterations[-1]
        print(
            f"  weld {last.index + 1}, the part {args.shift:+g} mm off: dip {last.metrics.max_abs_err_T:.2f} degC, "
            f"floor {last.floor_degC:.2f} degC"
        )
    if args.plot:
        print(f"plot: {args.plot}")
    return 0


def _check_mm(value: float | None, option: str) -> None:
    import math

    if value is not None and not (math.isfinite(value) and abs(value) <= MAX_SHIFT_MM):
        raise CLIError(f"{option} {value:g}: allowed: -{MAX_SHIFT_MM:g} to {MAX_SHIFT_MM:g} mm")


def _placed(args, recipe, sc):
    """``--shift`` (where the part sits) and ``--part-offset`` (where the weld is told it sits)."""
    from fswmpc.learning.repeat import Variation, registered, varied

    if args.shift:
        sc = varied(sc, recipe, Variation(0, args.shift, 0.0))
    if args.part_offset is not None:
        recipe = registered(recipe, args.part_offset)
    return recipe, sc


#: Largest --shift or --part-offset [mm].
MAX_SHIFT_MM = 50.0


def run(args) -> int:
    from fswmpc.loop import simulate

    if args.learn and not args.repeat:
        raise CLIError("--learn needs --repeat N: learning happens between welds of the same part")
    check_seed(args.seed)
    _check_mm(args.shift, "--shift")
    _check_mm(args.part_offset, "--part-offset")
    if args.repeat is not None:
        check_plot_path(args.plot)
        return _repeat(args)
    check_plot_path(args.plot)
    check_output_path(args.log, "--log")
    if args.like:
        recipe, sc, controller, feedback = _like(args)
    else:
        recipe = load_recipe_arg(args.recipe)
        sc = prepared_scenario(args, recipe)
        controller, feedback = controller_for(args.controller, recipe), args.feedback
    check_controller(controller)
    recipe, sc = _placed(args, recipe, sc)
    try:
        res = simulate(recipe, sc, controller, seed=args.seed, feedback=feedback, log=args.log)
    except FileExistsError as exc:  # LogExists: logs are never overwritten
        raise CLIError(f"--log {args.log}: {exc.strerror}") from None
    if args.plot:
        from fswmpc.plots.runs import plot_runs

        plot_runs([res], args.plot)
    if args.json:
        print_json(res.to_json())
        return 0
    print(f"{sc.title}  [controller: {res.controller}, {sc.duration_s:g} s simulated in {res.wall_s:.2f} s]")
    for k, v in res.metrics.as_dict().items():
        if v is not None:
            print(f"  {k:<22} {v:.4g}" if isinstance(v, float) else f"  {k:<22} {v}")
    from fswmpc.verdict import verdict_lines

    for line in verdict_lines(res.verdict):
        print(f"  {line}")
    for t, action, why in res.observed[:10]:
        print(f"  on a cell the supervisor would {action} at {t:.2f} s: {why}")
    if len(res.observed) > 10:
        print(f"  ... and {len(res.observed) - 10} more supervisor decisions")
    for name, path in (("plot", args.plot), ("log", args.log)):
        if path:
            print(f"{name}: {path}")
    return 0
