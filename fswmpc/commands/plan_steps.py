"""``fswmpc plan-steps``: design a step-test program that identifies every [model] parameter."""

from __future__ import annotations

from pathlib import Path

from fswmpc.commands import CLIError, load_recipe_arg


def register(sub) -> None:
    p = sub.add_parser(
        "plan-steps",
        help="print a step-test program (speed and z* steps inside the limits) for identification",
        description="Design an open-loop step-test weld from the recipe's [model] (prior), "
        "[limits] "
        "and [cell]; run it with fswmpc simulate --program FILE --log LOG.csv (or on the cell) and "
        "fit it with fswmpc identify LOG.csv.",
    )
    p.add_argument("--recipe", help="recipe TOML file (default: the paper's)")
    p.add_argument("--out", metavar="TOML", help="write the program here instead of printing it")
    p.add_argument(
        "--rpm-step", type=float, help="spindle speed step size [rpm] (default: from the model)"
    )
    p.add_argument("--z-step", type=float, help="z* step size [mm] (default: from the model)")
    p.add_argument(
        "--rpm-steps", type=int, default=16, help="number of spindle speed steps (default 16)"
    )
    p.add_argument("--z-steps", type=int, default=20, help="number of z* steps (default 20)")
    p.set_defaults(func=run)


def run(args) -> int:
    from fswmpc.steptest import plan_steps

    recipe = load_recipe_arg(args.recipe)
    try:
        plan = plan_steps(
            recipe,
            rpm_step=args.rpm_step,
            z_step_mm=args.z_step,
            rpm_steps=args.rpm_steps,
            z_steps=args.z_steps,
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    text = plan.toml(recipe)
    if args.out:
        Path(args.out).write_text(text)
        for line in plan.summary():
            print(line)
        print(f"program: {args.out}")
    else:
        print(text, end="")
    return 0
