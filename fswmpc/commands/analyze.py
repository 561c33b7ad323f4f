"""``fswmpc analyze``: margins, sensitivity peak and bandwidth of a controller's loops, exact delays.

Without ``--controller`` the paper's integral law, each loop on its own process block (the
paper's figures). With ``--controller integral|smith|mpc`` both loops of that controller,
loop-at-a-time (each broken at its command, the other loop closed): the integral and Smith
laws in continuous time on the plant with exact delays, the MPC (discrete) as its linear
unconstrained law at the control period against the exactly sampled plant
(:mod:`fswmpc.analysis.controllers`); ``--sampled`` evaluates the first two that way too.
"""

from __future__ import annotations

from fswmpc.commands.common import CLIError, check_plot_path, load_recipe_arg, print_json


def register(sub) -> None:
    p = sub.add_parser("analyze", help="gain/phase margins, Ms and bandwidth of a controller's loops (exact delays)")
    p.add_argument("--recipe", help="recipe TOML file (default: the paper's)")
    p.add_argument(
        "--controller",
        choices=("integral", "integral_ff", "smith", "mpc"),
        help="analyse this controller's loops loop-at-a-time (default: the paper's law, each loop alone)",
    )
    p.add_argument(
        "--sampled",
        action="store_true",
        help="with --controller integral|smith: the discrete law at the control period against the sampled plant",
    )
    p.add_argument("--plot", metavar="PNG", help="with --controller: Bode and Nyquist of both loops, margins marked")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    recipe = load_recipe_arg(args.recipe)
    if args.controller is None:
        if args.plot or args.sampled:
            raise CLIError("--plot and --sampled need --controller integral|smith|mpc")
        return _paper(recipe, args)
    from fswmpc.analysis.controllers import controller_figures

    check_plot_path(args.plot)
    figs = controller_figures(recipe, args.controller, "sampled" if args.sampled else None)
    if args.plot:
        from pathlib import Path

        from fswmpc.plots.bode import plot_controller_loops

        plot_controller_loops(figs, args.plot, Path(str(recipe.source)).name)
    if args.json:
        print_json(figs.as_dict())
        return 0
    print(format_figures(figs, str(recipe.source)))
    if args.plot:
        print(f"plot: {args.plot}")
    return 0


def format_figures(figs, source: str = "") -> str:
    head = f"{figs.controller} on {source} " if source else f"{figs.controller} "
    out = [
        head + f"({figs.evaluation}, exact delays; each loop broken at its command, the other closed)",
        f"{'loop':<12} {'GM [dB]':>8} {'PM [deg]':>9} {'Ms':>6} {'crossover [Hz]':>15} {'bandwidth [Hz]':>15}",
    ]
    for name, a in figs.loops.items():
        out.append(
            f"{name:<12} {a.gain_margin_db:8.2f} {a.phase_margin_deg:9.2f} {a.ms:6.2f} {a.crossover_hz:15.3f} "
            f"{a.bandwidth_hz:15.3f}"
        )
    out.append(
        f"closed loop (both loops, sampled): spectral radius {figs.spectral_radius:.4f}, "
        f"{'stable' if figs.stable else 'UNSTABLE'}"
    )
    return "\n".join(out)


def _paper(recipe, args) -> int:
    from fswmpc.analysis import analyze_paper_controller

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
