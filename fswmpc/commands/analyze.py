"""``fswmpc analyze``: margins and bandwidths of the paper's controller, exact delays."""

from __future__ import annotations

from fswmpc.commands import load_recipe_arg, print_json


def register(sub) -> None:
    p = sub.add_parser("analyze", help="gain/phase margins and bandwidth of the paper's controller (exact delays)")
    p.add_argument("--recipe", help="recipe TOML file (default: the paper's)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from fswmpc.analysis import analyze_paper_controller

    recipe = load_recipe_arg(args.recipe)
    res = analyze_paper_controller(recipe)
    if args.json:
        print_json({name: a.as_dict() for name, a in res.items()})
        return 0
    print(f"paper's integral controller on {recipe.source} (exact delays)")
    print(f"{'loop':<12} {'GM [dB]':>8} {'PM [deg]':>9} {'crossover [Hz]':>15} {'bandwidth [Hz]':>15}  stable")
    for name, a in res.items():
        print(
            f"{name:<12} {a.gain_margin_db:8.2f} {a.phase_margin_deg:9.2f} {a.crossover_hz:15.3f} "
            f"{a.bandwidth_hz:15.3f}  {'yes' if a.stable else 'NO'}"
        )
    return 0
