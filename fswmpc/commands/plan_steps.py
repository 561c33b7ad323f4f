"""``fswmpc plan-steps``: design a step-test program that identifies every [model] parameter."""

from __future__ import annotations

import math
from pathlib import Path

from fswmpc.commands.common import CLIError, check_output_path, load_recipe_arg

#: Most steps per input a plan may have (the defaults: 16 and 20).
MAX_STEPS = 1000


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
    p.add_argument("--rpm-step", type=float, help="spindle speed step size [rpm] (default: from the model)")
    p.add_argument("--z-step", type=float, help="z* step size [mm] (default: from the model)")
    p.add_argument(
        "--rpm-steps", type=int, default=16, help=f"number of spindle speed steps, 2..{MAX_STEPS} (default 16)"
    )
    p.add_argument("--z-steps", type=int, default=20, help=f"number of z* steps, 2..{MAX_STEPS} (default 20)")
    p.set_defaults(func=run)


def run(args) -> int:
    from fswmpc.identification.steptest import plan_steps

    for option, value in (("--rpm-step", args.rpm_step), ("--z-step", args.z_step)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise CLIError(f"{option} {value:g}: must be a finite step size > 0")
    for option, value in (("--rpm-steps", args.rpm_steps), ("--z-steps", args.z_steps)):
        if not 2 <= value <= MAX_STEPS:
            raise CLIError(f"{option} {value}: must be 2..{MAX_STEPS} (up and back at least once)")
    check_output_path(args.out, "--out")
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
