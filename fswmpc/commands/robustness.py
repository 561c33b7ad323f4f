"""``fswmpc robustness``: the controllers against plants drawn from the recipe's ``[uncertainty]``."""

from __future__ import annotations

import sys
from pathlib import Path

from fswmpc.commands.common import CLIError, check_plot_path, check_seed, load_recipe_arg, print_json

#: Draws of a sweep when --samples is not given (about a minute on two cores for three controllers).
DEFAULT_SAMPLES = 20
MAX_SAMPLES = 100_000


def add_sweep_args(p, samples: int = DEFAULT_SAMPLES) -> None:
    """The options every sweeping command shares (robustness, select)."""
    p.add_argument("--recipe", help="recipe TOML file or shipped recipe name (default: paper)")
    p.add_argument(
        "--scenarios",
        default="all",
        help="comma-separated scenarios, or all (default: every scenario with a closed loop that fits the "
        "recipe's machine; fig20 is open-loop)",
    )
    p.add_argument("--samples", type=int, default=samples, help=f"plants drawn (default {samples})")
    p.add_argument("--seed", type=int, default=1, help="seed of the draws and their noise (default 1)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a dask.distributed cluster, e.g. tcp://10.0.0.5:8786 (default: every local core)",
    )
    p.add_argument("--workers", type=int, help="local worker processes (default: every core; 1 = this process)")
    add_engine_arg(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of tables (no progress bar)")


def add_engine_arg(p) -> None:
    """``--engine``: the batched simulator (default) or the per-draw one (the reference)."""
    p.add_argument(
        "--engine",
        choices=("batched", "single"),
        default="batched",
        help="batched: draws advanced together (fswmpc.batch, default); single: the per-draw simulator",
    )


def register(sub) -> None:
    p = sub.add_parser(
        "robustness",
        help="Monte-Carlo sweep of the controllers over plants drawn from the recipe's [uncertainty]",
        description="Draw plants from the recipe's [uncertainty] (the controllers keep [model]), run every "
        "controller on every scenario against each, and report per controller the fractions of runs stable, "
        "inside the [weld] quality windows and free of limit violations, the median / p90 / worst of each "
        "metric, and the worst draws (written as replayable recipes with --out).",
    )
    add_sweep_args(p)
    p.add_argument("--controllers", default="integral,smith,mpc", help="comma-separated (default: all three)")
    p.add_argument("--plot", metavar="PNG", help="write the error distributions per scenario and controller")
    p.add_argument("--out", metavar="DIR", help="write sweep.json and the worst draws as recipes into DIR")
    p.set_defaults(func=run)


def scenario_list(text: str, recipe) -> tuple[tuple[str, ...], dict[str, str]]:
    """The scenarios ``--scenarios`` names, and those ``all`` left out because they do not fit the recipe.

    ``all``: every scenario with a closed loop that fits the recipe's machine
    (:meth:`fswmpc.scenarios.Scenario.misfit`); a named one that does not fit is an error.
    """
    from fswmpc.scenarios import SCENARIOS, get_scenario

    if text.strip() == "all":
        fits, skipped = [], {}
        for name in SCENARIOS:
            sc = get_scenario(name, recipe)
            if sc.temperature_loop or sc.force_loop:
                why = sc.misfit(recipe)
                if why:
                    skipped[name] = why
                else:
                    fits.append(name)
        return tuple(fits), skipped
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise CLIError("--scenarios: give scenario names, e.g. fig22,fig29, or all")
    for n in names:
        try:
            sc = get_scenario(n, recipe)
        except KeyError as exc:
            raise CLIError(f"--scenarios: {exc.args[0]}, or all") from None
        why = sc.misfit(recipe)
        if why:
            raise CLIError(f"--scenarios: {n} does not fit {Path(recipe.source).name}: {why}")
    if len(set(names)) != len(names):
        raise CLIError(f"--scenarios: {text!r} names a scenario twice")
    return tuple(names), {}


def sweep_spec(args, controllers: tuple[str, ...], recipe=None):
    """The sweep the arguments ask for (``recipe``: use this one instead of ``--recipe``)."""
    from fswmpc.recipe import recipe_path
    from fswmpc.robustness.sweep import SweepSpec
    from fswmpc.schema import load_toml

    check_seed(args.seed)
    if not 1 <= args.samples <= MAX_SAMPLES:
        raise CLIError(f"--samples {args.samples}: allowed: 1 <= N <= {MAX_SAMPLES}")
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers {args.workers}: give at least 1")
    if args.scheduler and not args.scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
        raise CLIError(f"--scheduler {args.scheduler}: give a Dask scheduler address such as tcp://host:8786")
    if recipe is None:
        recipe = load_recipe_arg(args.recipe)
        table = load_toml(recipe_path(args.recipe))
    else:
        table = recipe.raw
    scenarios, skipped = scenario_list(args.scenarios, recipe)
    if skipped and not args.json:
        for name, why in skipped.items():
            print(f"note: {name} left out: {why}", file=sys.stderr)
    if not scenarios:
        raise CLIError(f"--scenarios {args.scenarios}: no scenario fits {Path(recipe.source).name}")
    return SweepSpec(table, recipe.source, controllers, scenarios, args.samples, args.seed)


def run_with_progress(spec, args, label: str = "draws"):
    """Run the sweep; a progress bar on a terminal (not with --json)."""
    from fswmpc.robustness.sweep import run_sweep

    show = not args.json and sys.stderr.isatty()
    bar = {}

    def progress(done: int, total: int) -> None:
        if not show:
            return
        if not bar:  # started at the first finished draw: every worker process exists by then
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

            p = Progress(
                "[progress.description]{task.description}",
                BarColumn(),
                MofNCompleteColumn(),
                TimeRemainingColumn(),
                transient=True,
            )
            p.start()
            bar["p"], bar["task"] = p, p.add_task(label, total=total)
        bar["p"].update(bar["task"], completed=done)

    if show:
        print(
            f"{spec.samples} {label} x {len(spec.scenarios)} scenarios x {len(spec.controllers)} controllers ...",
            file=sys.stderr,
        )
    try:
        return run_sweep(spec, scheduler=args.scheduler, workers=args.workers, progress=progress, engine=args.engine)
    except OSError as exc:  # e.g. no scheduler at the address
        raise CLIError(f"--scheduler {args.scheduler}: {exc}") from None
    finally:
        if bar:
            bar["p"].stop()


def format_summary(summaries) -> str:
    from fswmpc.robustness.summary import ranking

    head = (
        f"{'controller':<10} {'ok':>7} {'runaway':>7} {'abort':>7} {'lin.stab':>8} {'inside':>7} {'no viol':>7}  "
        f"{'peak |eT| med/p90/worst degC':>29}  {'peak |eF| med/p90/worst N':>25}  {'least zeta':>10}"
    )
    lines = [head]
    for s in ranking(summaries):
        T, F = s.stats["peak_T_degC"], s.stats["peak_F_N"]
        lines.append(
            f"{s.controller:<10} {100 * s.ok:6.1f}% {100 * s.runaway:6.1f}% {100 * s.would_abort:6.1f}% "
            f"{100 * s.linear_stable:7.1f}% {100 * s.inside:6.1f}% {100 * s.violation_free:6.1f}%  "
            f"{T['median']:12.1f} {T['p90']:7.1f} {T['worst']:8.1f}  "
            f"{F['median']:9.0f} {F['p90']:6.0f} {F['worst']:8.0f}  {s.least_damping:10.3f}"
        )
    return "\n".join(lines)


def report_sweep(result, summaries, args) -> None:
    """Print the tables (or JSON), write the figure and --out."""
    from fswmpc.robustness.summary import sweep_json, write_worst_draws

    if args.out:
        import json

        out = Path(args.out)
        paths = write_worst_draws(result, summaries, out)
        (out / "sweep.json").write_text(json.dumps(sweep_json(result, summaries), indent=1) + "\n")
    if getattr(args, "plot", None):
        from fswmpc.robustness.plot import plot_sweep

        plot_sweep(result, summaries, args.plot)
    if args.json:
        return
    spec = result.spec
    state = " (interrupted: the draws that finished)" if result.interrupted else ""
    print(
        f"{Path(spec.source).name}: {len(result.draws)} of {spec.samples} plants from [uncertainty], seed {spec.seed}, "
        f"{len(spec.scenarios)} scenarios, {result.wall_s:.1f} s on {result.workers}{state}"
    )
    print(format_summary(summaries))
    print("  ok: the weld verdict is clean (fswmpc.verdict); lin.stab: the linear closed loop only")
    for s in summaries:
        worst = ", ".join(f"draw {d} on {sc} ({e:.2f} windows)" for d, sc, e in s.worst_draws)
        print(f"  worst for {s.controller}: {worst}")
        print(f"  verdicts of {s.controller}: {s.verdict_counts()}")
    if args.out:
        print(
            f"written: {Path(args.out) / 'sweep.json'} and {len(paths)} worst-draw recipes "
            f"(replay: fswmpc compare --recipe FILE --scenario S)"
        )
    if getattr(args, "plot", None):
        print(f"plot: {args.plot}")


def run(args) -> int:
    from fswmpc.commands.compare import parse_controllers
    from fswmpc.robustness.summary import summarize, sweep_json

    check_plot_path(args.plot)
    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        raise CLIError(f"--out {args.out}: exists and is not a directory")
    spec = sweep_spec(args, tuple(parse_controllers(args.controllers)))
    result = run_with_progress(spec, args)
    summaries = summarize(result)
    report_sweep(result, summaries, args)
    if args.json:
        print_json(sweep_json(result, summaries))
    return 130 if result.interrupted else 0
