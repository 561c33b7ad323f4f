"""``fswmpc select``: tune the controllers, sweep them over the recipe's uncertainty, rank, and choose.

Exit status 3: no candidate is free of bad weld verdicts; the least bad is written, with that warning.
"""

from __future__ import annotations

from fswmpc.commands.common import CLIError, check_output_path, load_recipe_arg, print_json
from fswmpc.commands.robustness import add_sweep_args, format_summary, run_with_progress, sweep_spec

#: The exit status when no candidate is free of bad weld verdicts (the least bad is still written).
EXIT_NONE_CLEAN = 3


def register(sub) -> None:
    p = sub.add_parser(
        "select",
        help="choose the controller for a recipe: tune the candidates, sweep them over [uncertainty], rank",
        description="Tune the integral and Smith gains (robust margins GM 6 dB / PM 45 deg over [uncertainty]) "
        "and the MPC (its documented search), run the robustness sweep of the tuned controllers, rank them "
        "(fraction of runs with a clean weld verdict, then inside the quality windows, then the worst case, "
        "then IAE, then actuator effort), choose the first none of whose runs has a bad weld verdict (the "
        "live supervisor would have held, degraded or aborted the weld, a runaway, a force collapse, the "
        "process at T_max, z* at a limit) and, with --out, write a recipe whose [weld] controller names the "
        "choice, with every tuned section. No clean candidate: the least bad is written with a warning, "
        "exit status 3.",
    )
    add_sweep_args(p)
    p.add_argument("--out", metavar="RECIPE", help="write the recipe with the choice and the tuned sections")
    p.add_argument(
        "--allow",
        default="",
        metavar="KINDS",
        help="comma-separated verdict problems to accept in a candidate: an action (hold, degrade, abort), "
        "a safety rule code (e.g. P04), runaway, collapse, T_max, z_limit, stopped, or any (default: none)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from fswmpc.recipe import write_derived_recipe
    from fswmpc.robustness.selection import CONTROLLERS, explain, select
    from fswmpc.robustness.summary import json_safe

    check_output_path(args.out, "--out", (".toml",))
    recipe = load_recipe_arg(args.recipe)
    base = sweep_spec(args, CONTROLLERS, recipe)  # validates the sweep's arguments
    allow = parse_allow(args.allow)

    def run_spec(spec):
        return run_with_progress(spec, args)

    try:
        sel = select(recipe, base.scenarios, base.samples, base.seed, run_spec, allow)
    except ValueError as exc:  # a tuning that cannot meet its margins
        raise CLIError(str(exc)) from None
    if sel.result.interrupted:
        raise CLIError("interrupted before the sweep finished: nothing chosen")
    if args.out:
        why = f"chosen: {sel.chosen} (fswmpc select, {base.samples} draws, seed {base.seed})"
        if not sel.clean:
            why += "; WARNING: the least bad, no candidate was free of bad weld verdicts"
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
                    "clean": sel.clean,
                    "allow": list(allow),
                    "ranking": [s.controller for s in sel.ranked],
                    "why": explain(sel),
                    "tuned": sel.tuned,
                    "summary": [s.as_dict() for s in sel.ranked],
                    "out": args.out,
                }
            )
        )
        return 0 if sel.clean else EXIT_NONE_CLEAN
    print(f"{recipe.source}: tuned for its [uncertainty]")
    for name, settings in sel.tuned.items():
        print(f"  {name:<9} " + ", ".join(f"{k} = {v:.4g}" for k, v in settings.items()))
    print(
        f"robustness of the tuned controllers: {base.samples} plants, seed {base.seed}, "
        f"{len(base.scenarios)} scenarios ({sel.result.wall_s:.1f} s on {sel.result.workers})"
    )
    print(format_summary(sel.summaries))
    print(f"chosen: {sel.chosen}" + ("" if sel.clean else " (the least bad: no candidate is clean)"))
    for line in explain(sel):
        print(f"  {line}")
    if args.out:
        print(f"written: {args.out} ([weld] controller = {sel.chosen!r}, every tuned section)")
    return 0 if sel.clean else EXIT_NONE_CLEAN


def parse_allow(text: str) -> tuple[str, ...]:
    """``--allow``'s words, checked (a rule code must be one of the safety table's)."""
    import re

    from fswmpc.runtime.safety import RULE

    words = tuple(w.strip() for w in text.split(",") if w.strip())
    kinds = {"hold", "degrade", "abort", "runaway", "collapse", "T_max", "z_limit", "stopped", "any"}
    for w in words:
        if w in kinds or w in RULE:
            continue
        if re.fullmatch(r"[A-Z]+[0-9]+", w):
            raise CLIError(f"--allow {w}: no such safety rule; the rules: {', '.join(RULE)}")
        raise CLIError(f"--allow {w}: unknown; give {', '.join(sorted(kinds))} or a safety rule code")
    return words
