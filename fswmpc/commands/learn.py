"""``fswmpc learn``: update a recipe's [feedforward] from the errors of the last welds."""

from __future__ import annotations

from pathlib import Path

from fswmpc.commands.common import CLIError, check_output_path, load_recipe_arg, print_json, resolve_scenario


def register(sub) -> None:
    from fswmpc.scenarios import scenario_names

    p = sub.add_parser(
        "learn",
        help="learn the feedforward by position along the seam from the last welds (iterative learning)",
        description="Update the recipe's [feedforward] (spindle speed and z* offsets by position along the "
        "seam) from weld logs made with it: a norm-optimal update with the recipe's model and delays, bounded "
        "per weld, inside the actuator headroom; learning stops (and says so) once the errors stop falling, "
        "and the table goes back to the best one. See docs/learning.md.",
    )
    p.add_argument(
        "logs",
        nargs="+",
        metavar="LOG",
        help="logs of completed welds, oldest first, each once; the last was made with --recipe",
    )
    p.add_argument("--recipe", required=True, help="the recipe the last weld was made with")
    p.add_argument("--out", required=True, metavar="RECIPE", help="write the recipe with the learned [feedforward]")
    p.add_argument("--scenario", help=f"for logs without a run manifest: one of {', '.join(scenario_names())}")
    p.add_argument("--gain", type=float, help="fraction of the way to the optimum per weld, (0, 1] (default 1)")
    p.add_argument("--smooth-mm", type=float, help="smoothing length along the seam [mm] (default 0.5)")
    p.add_argument("--restart", action="store_true", help="forget the learning history (and a stop) first")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses

    from fswmpc.learning.ilc import LearningError, LearningParams, learn
    from fswmpc.learning.record import records_from_logs
    from fswmpc.learning.repeat import recipe_toml

    check_output_path(args.out, "--out")
    if Path(args.out).exists():
        raise CLIError(f"--out {args.out}: exists; a learned recipe never overwrites one, choose a new path")
    recipe = load_recipe_arg(args.recipe)
    scenario = resolve_scenario(args.scenario, recipe) if args.scenario else None
    changes = {k: v for k, v in (("gain", args.gain), ("smooth_mm", args.smooth_mm)) if v is not None}
    try:
        params = dataclasses.replace(LearningParams(), **changes)
    except ValueError as exc:
        raise CLIError(f"--{str(exc).split()[1].replace('_', '-')}: {exc}") from None
    try:
        # the last log was welded with --recipe (its table is the one the stopping rule scores);
        # earlier ones may have had earlier tables: the update reads each weld's whole command.
        # Each log once, each from a completed weld of this recipe (else LearningError, or a
        # LogFormatError for a file that is no weld log or manifest)
        records = records_from_logs(args.logs, recipe, scenario)
        step = learn(recipe.feedforward, records, recipe, params, restart=args.restart)
    except LearningError as exc:
        raise CLIError(str(exc)) from None
    old = recipe.feedforward if not args.restart else None
    ff = step.feedforward
    header = [
        f"# fswmpc recipe: {recipe.source} with [feedforward] learned by fswmpc learn from",
        *[f"#   {path}" for path in args.logs],
        f"# {step.message}",
        "",
    ]
    Path(args.out).write_text("\n".join(header) + recipe_toml(recipe, ff))
    d_rpm, d_z = step.largest_change(old)
    if args.json:
        print_json(
            {
                "error": step.error,
                "errors": list(ff.errors),
                "learned": step.learned,
                "stopped": step.stopped,
                "message": step.message,
                "max_change_rpm": d_rpm,
                "max_change_mm": d_z,
                "out": args.out,
            }
        )
        return 0
    history = ", ".join(f"{e:.4f}" for e in ff.errors)
    print(f"{len(records)} weld(s); error of the last: {step.error:.4f} (errors so far: {history})")
    print(step.message)
    if step.learned:
        span = f"{ff.position_mm[0]:g}..{ff.position_mm[-1]:g} mm"
        print(f"table: {len(ff.position_mm)} points, {span}; largest change {d_rpm:.1f} rpm, {d_z:.3f} mm")
    print(f"recipe: {args.out}")
    return 0
