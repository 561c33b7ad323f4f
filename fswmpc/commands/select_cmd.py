"""``fswmpc select``: tune the controllers, sweep them over the recipe's uncertainty, rank, and choose."""

from __future__ import annotations

from fswmpc.commands import CLIError, check_output_path, load_recipe_arg, print_json
from fswmpc.commands.robustness import add_sweep_args, format_summary, run_with_progress, sweep_spec


def register(sub) -> None:
    p = sub.add_parser(
        "select",
        help="choose the controller for a recipe: tune all three, sweep them over [uncertainty], rank",
        description="Tune the integral and Smith gains (robust margins GM 6 dB / PM 45 deg over [uncertainty]) "
        "and the MPC (its documented search), run the robustness sweep of the tuned controllers, rank them "
        "(fraction inside the quality windows, then the worst case, then IAE, then actuator effort) and, with "
        "--out, write a recipe whose [weld] controller names the choice, with every tuned section.",
    )
    add_sweep_args(p)
    p.add_argument("--out", metavar="RECIPE", help="write the recipe with the choice and the tuned sections")
    p.set_defaults(func=run)


def run(args) -> int:
    from fswmpc.recipe import write_derived_recipe
    from fswmpc.robustness.selection import CONTROLLERS, explain, select
    from fswmpc.robustness.summary import json_safe

    check_output_path(args.out, "--out", (".toml",))
    recipe = load_recipe_arg(args.recipe)
    base = sweep_spec(args, CONTROLLERS, recipe)  # validates the sweep's arguments

    def run_spec(spec):
        return run_with_progress(spec, args)

    try:
        sel = select(recipe, base.scenarios, base.samples, base.seed, run_spec)
    except ValueError as exc:  # a tuning that cannot meet its margins
        raise CLIError(str(exc)) from None
    if sel.result.interrupted:
        raise CLIError("interrupted before the sweep finished: nothing chosen")
    if args.out:
        why = f"chosen: {sel.chosen} (fswmpc select, {base.samples} draws, seed {base.seed})"
        write_derived_recipe(args.out, sel.recipe_table, recipe, why)
    if args.json:
        print_json(
            json_safe(
                {
                    "recipe": recipe.source,
                    "seed": base.seed,
                    "samples": base.samples,
                    "scenarios": list(base.scenarios),
                    "chosen": sel.chosen,
                    "ranking": [s.controller for s in sel.ranked],
                    "why": explain(sel),
                    "tuned": sel.tuned,
                    "summary": [s.as_dict() for s in sel.ranked],
                    "out": args.out,
                }
            )
        )
        return 0
    print(f"{recipe.source}: tuned for its [uncertainty]")
    for name, settings in sel.tuned.items():
        print(f"  {name:<9} " + ", ".join(f"{k} = {v:.4g}" for k, v in settings.items()))
    print(
        f"robustness of the tuned controllers: {base.samples} plants, seed {base.seed}, "
        f"{len(base.scenarios)} scenarios ({sel.result.wall_s:.1f} s on {sel.result.workers})"
    )
    print(format_summary(sel.summaries))
    print(f"chosen: {sel.chosen}")
    for line in explain(sel):
        print(f"  {line}")
    if args.out:
        print(f"written: {args.out} ([weld] controller = {sel.chosen!r}, every tuned section)")
    return 0
