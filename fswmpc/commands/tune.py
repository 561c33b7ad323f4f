"""``fswmpc tune``: the largest gains within the asked margins, or the MPC's settings by the robustness score."""

from __future__ import annotations

import math

from fswmpc.commands.common import CLIError, check_output_path, load_recipe_arg, print_json
from fswmpc.commands.robustness import add_engine_arg


def register(sub) -> None:
    p = sub.add_parser(
        "tune",
        help="tune a controller for a recipe (integral / smith: exact-delay margins; mpc: robustness search)",
        description="integral, smith: the largest integral gain of each loop whose gain and phase margins "
        "(exact delays) stay at or above --gm-db / --pm-deg, on the nominal model or, with --robust, on every "
        "plant of the recipe's [uncertainty] (its corners, the nominal and seeded draws). mpc: the move weights "
        "and observer settings of a documented grid, screened by the linear closed loop on the uncertainty's "
        "corners and ranked by a short robustness sweep. --out writes the tuned [controller.NAME] into a new recipe.",
    )
    p.add_argument("--recipe", help="recipe TOML file or shipped recipe name (default: paper)")
    p.add_argument("--controller", required=True, choices=("integral", "integral_ff", "smith", "mpc"))
    p.add_argument("--gm-db", type=float, default=None, help="least gain margin [dB] (default 6)")
    p.add_argument("--pm-deg", type=float, default=None, help="least phase margin [deg] (default 45)")
    p.add_argument("--robust", action="store_true", help="the margins must hold on every plant of [uncertainty]")
    p.add_argument("--samples", type=int, default=8, help="mpc: draws of each finalist's sweep (default 8)")
    p.add_argument("--seed", type=int, default=1, help="mpc: seed of the finalists' sweeps (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="mpc: run the sweeps on a Dask cluster")
    p.add_argument("--workers", type=int, help="mpc: local worker processes (default: every core)")
    add_engine_arg(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--out", metavar="RECIPE", help="write the recipe with the tuned section to this file")
    p.set_defaults(func=run)


def check_margins(gm_db: float | None, pm_deg: float | None) -> tuple[float, float]:
    from fswmpc.robustness.tuning import DEFAULT_GM_DB, DEFAULT_PM_DEG

    gm = DEFAULT_GM_DB if gm_db is None else gm_db
    pm = DEFAULT_PM_DEG if pm_deg is None else pm_deg
    if not (math.isfinite(gm) and 0 < gm <= 40):
        raise CLIError(f"--gm-db {gm:g}: allowed: 0 < dB <= 40")
    if not (math.isfinite(pm) and 0 < pm < 90):
        raise CLIError(f"--pm-deg {pm:g}: allowed: 0 < deg < 90 (an integral loop never has more)")
    return gm, pm


def write_recipe(recipe, controller: str, changes: dict, path: str, why: str) -> None:
    from fswmpc.recipe import write_derived_recipe
    from fswmpc.robustness.tuning import tuned_recipe_table

    write_derived_recipe(path, tuned_recipe_table(recipe.raw, controller, changes), recipe, why)


def _gains_text(tunings: dict, controller: str) -> str:
    lines = [f"{controller}: largest gains within the margins"]
    for t in tunings.values():
        m, b = t.margins, t.beyond
        lines.append(
            f"  {t.loop:<11} {t.key} = {t.gain:.4g}: GM {m.gain_margin_db:.2f} dB, PM {m.phase_margin_deg:.1f} deg, "
            f"crossover {m.crossover_hz:.3f} Hz, bandwidth {m.bandwidth_hz:.3f} Hz (nominal plant)"
        )
        where = ""
        if t.binding_plant:
            where = " on the plant " + ", ".join(f"{k} {v:.4g}" for k, v in t.binding_plant.items())
        # a resonance can lift the loop gain through 1 far from the tuned crossover: say so, else
        # "PM 81.7 deg ... 0.01 % more gain: PM -83.2 deg" reads like a jump at the same frequency
        jumped = abs(b.crossover_hz - m.crossover_hz) > 0.5 * m.crossover_hz
        at = f"at a new crossover, {b.crossover_hz:.3f} Hz" if jumped else f"at {b.crossover_hz:.3f} Hz"
        lines.append(
            f"  {'':<11} binding: the {t.binding}{where} (0.01 % more gain: GM {b.gain_margin_db:.2f} dB, "
            f"PM {b.phase_margin_deg:.1f} deg {at})"
        )
    return "\n".join(lines)


def run(args) -> int:
    check_output_path(args.out, "--out", (".toml",))
    recipe = load_recipe_arg(args.recipe)
    if args.controller == "mpc":
        return _run_mpc(args, recipe)
    from fswmpc.robustness.tuning import decoupling_changes, tune_gains

    gm, pm = check_margins(args.gm_db, args.pm_deg)
    try:
        tunings = tune_gains(recipe, args.controller, gm, pm, robust=args.robust)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    changes = {**{t.key: t.gain for t in tunings.values()}, **decoupling_changes(recipe, args.controller)}
    if args.out:
        how = "robust over [uncertainty]" if args.robust else "nominal model"
        write_recipe(
            recipe, args.controller, changes, args.out, f"{args.controller} tuned (GM {gm:g} dB, PM {pm:g} deg, {how})"
        )
    if args.json:
        print_json(
            {
                "controller": args.controller,
                "gm_db": gm,
                "pm_deg": pm,
                "robust": args.robust,
                "loops": {k: t.as_dict() for k, t in tunings.items()},
                "section": changes,
                "out": args.out,
            }
        )
        return 0
    print(_gains_text(tunings, args.controller))
    if args.out:
        section = ", ".join(f"{k} = {v:.4g}" for k, v in changes.items())
        print(f"written: {args.out} ([controller.{args.controller}] {section})")
    return 0


def _run_mpc(args, recipe) -> int:
    from fswmpc.robustness.sweep import run_sweep
    from fswmpc.robustness.tuning import MPC_GRID, tune_mpc

    if args.gm_db is not None or args.pm_deg is not None or args.robust:
        raise CLIError("--gm-db, --pm-deg and --robust tune integral or smith; the MPC is always tuned for robustness")
    if not 1 <= args.samples <= 1000:
        raise CLIError(f"--samples {args.samples}: allowed: 1 <= N <= 1000")

    def run_spec(spec):
        return run_sweep(spec, scheduler=args.scheduler, workers=args.workers, engine=args.engine)

    best, candidates = tune_mpc(recipe, samples=args.samples, seed=args.seed, run=run_spec)
    if args.out:
        write_recipe(
            recipe,
            "mpc",
            best.settings,
            args.out,
            f"mpc tuned by the robustness score ({args.samples} draws, seed {args.seed})",
        )
    if args.json:
        print_json(
            {
                "controller": "mpc",
                "best": best.as_dict(),
                "candidates": [c.as_dict() for c in candidates],
                "out": args.out,
            }
        )
        return 0
    print(f"mpc: {len(MPC_GRID)} candidates screened on the corners of [uncertainty]; finalists swept:")
    for c in candidates:
        if c.summary is None:
            continue
        s = c.summary
        mark = "*" if c is best else " "
        settings = ", ".join(f"{k} {v:g}" for k, v in c.settings.items())
        print(
            f" {mark} {settings}: least damping {c.least_damping:.3f}, inside {100 * s.inside:.0f} %, "
            f"worst {s.worst_case:.2f} windows, IAE {s.iae_median:.2f}, effort {s.effort_median:.4f}"
        )
    if args.out:
        print(f"written: {args.out} ([controller.mpc] with the settings marked *)")
    return 0
