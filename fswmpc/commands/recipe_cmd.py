"""``fswmpc recipe list|show|check``: the shipped recipes; print or validate a recipe."""

from __future__ import annotations

from fswmpc.commands.common import load_recipe_arg


def register(sub) -> None:
    p = sub.add_parser("recipe", help="show or check a recipe (the shared model and limits)")
    rsub = p.add_subparsers(dest="recipe_command", required=True)
    lst = rsub.add_parser("list", help="the recipes shipped with fswmpc (usable as --recipe NAME)")
    lst.set_defaults(func=_list)
    show = rsub.add_parser("show", help="print the recipe (default: the paper's recipe)")
    show.add_argument("--recipe", help="recipe TOML file or shipped recipe name (default: paper)")
    show.set_defaults(func=_show)
    check = rsub.add_parser("check", help="validate a recipe and print a summary")
    check.add_argument("recipe", help="recipe TOML file or shipped recipe name")
    check.set_defaults(func=_check)


def _list(args) -> int:
    from fswmpc.recipe import load_recipe, recipe_summary, shipped_recipes

    for name, path in shipped_recipes().items():
        print(f"{name:<12} {recipe_summary(load_recipe(path))}")
        print(f"{'':<12} {path}")
    return 0


def _show(args) -> int:
    from fswmpc.recipe import recipe_text

    load_recipe_arg(args.recipe)  # validate before printing
    print(recipe_text(args.recipe), end="")
    return 0


def _check(args) -> int:
    from fswmpc.recipe.decoupling import stale_decoupling
    from fswmpc.recipe.delays import delay_budget

    r = load_recipe_arg(args.recipe)
    print(f"{r.source}: ok")
    for warning in stale_decoupling(r):
        print(f"  warning: {warning}")
    for loop in ("T", "F"):
        b = delay_budget(r, loop)
        print(
            f"  Td_{loop} = {b.total_s:.3f} s: link {b.link_s:.3f} + robot wait {b.robot_wait_s:.3f} "
            f"+ filter {b.filter_s:.3f} + process transport {b.transport_s:.3f}"
        )
    return 0
