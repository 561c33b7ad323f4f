"""``fswmpc identify``: fit the recipe's [model] (eq. 7-8) to step-test logs."""

from __future__ import annotations

import math

from fswmpc.commands.common import CLIError, check_output_path, check_plot_path, load_recipe_arg, print_json
from fswmpc.schema import brief


def register(sub) -> None:
    p = sub.add_parser(
        "identify",
        help="fit the process model (eq. 7-8) to step-test logs; write a recipe with the fit",
        description="Time-domain least squares of the recipe's [model] on step-test logs (columns t_s, "
        "rpm_cmd, z_cmd_mm, T_probe_degC, F_N; T_shoulder_degC, rpm_actual, torque_Nm optional), at any "
        "rate: raw sensor samples are revolution-averaged from the spindle speed in the log (docs/logs.md). "
        "Prints 95%% intervals and the NRMSE per output. Plan the logs with fswmpc plan-steps.",
    )
    p.add_argument(
        "logs",
        nargs="+",
        metavar="LOG",
        help="step-test log CSV (fswmpc simulate --log, or the cell's), or A.csv+B.csv+... for one log "
        "written as one file per stream",
    )
    p.add_argument(
        "--recipe",
        help="base recipe: the cell's [cell] timing, [limits], prior [model] (default: the paper's)",
    )
    p.add_argument(
        "--segment",
        action="append",
        default=[],
        metavar="T0:T1",
        help="use only this window [s] of every log (repeatable; default: segments around each step)",
    )
    p.add_argument(
        "--temperature",
        choices=("probe", "shoulder"),
        default="probe",
        help="thermocouple that the model's T is (default: probe)",
    )
    p.add_argument(
        "--timing",
        choices=("estimate", "recipe", "none"),
        default="estimate",
        help="what lies between the logged command and the process: estimate the robot tick from the "
        "log (default: assumes nothing about the cell), take it from the recipe's [cell] "
        "(link_latency_s, robot_rate_hz), or none (commands reach the process at once)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print JSON: {model: {Kp_T: {value, ci95}, ...}, fit: {...}}",
    )
    p.add_argument("--plot", metavar="PNG", help="plot measured vs model")
    p.add_argument(
        "--out",
        metavar="RECIPE",
        help="write the base recipe with [model] replaced by the fit and [uncertainty] from its 95%% intervals",
    )
    p.set_defaults(func=run)


def parse_segments(texts: list[str]) -> list[tuple[float, float]]:
    out = []
    for text in texts:
        try:
            a, b = (float(x) for x in text.split(":"))
        except ValueError:
            raise CLIError(f"--segment {brief(text)}: expected T0:T1 in seconds, e.g. 2:30") from None
        if not (math.isfinite(a) and math.isfinite(b)) or a < 0:
            raise CLIError(f"--segment {brief(text)}: T0 and T1 must be finite seconds, 0 <= T0 < T1")
        if not b > a:
            raise CLIError(f"--segment {brief(text)}: the end must be after the start")
        out.append((a, b))
    return out


def run(args) -> int:
    from fswmpc.identification import IdentificationError, fitted_recipe_table, identify, load_log
    from fswmpc.logformat import LogFormatError
    from fswmpc.recipe import write_derived_recipe

    windows = parse_segments(args.segment)
    check_plot_path(args.plot)
    check_output_path(args.out, "--out")
    base = load_recipe_arg(args.recipe)
    try:
        logs = [load_log(path) for path in args.logs]
        result = identify(
            logs,
            base,
            segments=[windows] * len(logs) if windows else None,
            channel=args.temperature,
            timing=args.timing,
        )
    except (LogFormatError, IdentificationError) as exc:
        raise CLIError(str(exc)) from None
    table = fitted_recipe_table(result, base)
    if args.out:  # the base recipe's document, its comments and units kept, with the fit in it
        notes = (
            "[model] identified by fswmpc identify from:",
            *[f"  {log.source}" for log in result.logs],
            "NRMSE: " + ", ".join(f"{k} {v.nrmse:.3f}" for k, v in result.outputs.items()),
            "[uncertainty]: the fit's 95 % intervals (docs/logs.md)",
        )
        write_derived_recipe(args.out, table, base, "[model] identified from step tests", notes)
    if args.plot:
        from fswmpc.plots.identification import plot_identification

        plot_identification(result, args.plot)
    if args.json:
        print_json(result.to_json())
        return 0
    print(f"identified from {len(result.logs)} log(s), {len(result.segments)} segment(s), base {base.source}")
    for c in result.conditioned:
        done = f"revolution-averaged {', '.join(c.averaged)} here" if c.averaged else "rows used as logged"
        skipped = ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in c.skipped.items()) or "none"
        print(
            f"{c.source}: {c.rows_read} rows read, {len(c.log)} rows at {c.log.period_s:g} s ({done}); "
            f"skipped: {skipped}"
        )
    for t in result.timing:
        tick = f"robot tick {t.tick_s:g} s" if t.hold > 1 else "no robot tick"
        print(f"timing ({t.mode}): {tick}, command latency {t.latency_s:.3f} s, io delay {t.io_delay_s:.3f} s")
    print(f"{'param':<7} {'value':>11} {'95% interval':>25} {'base':>10}  unit")
    for name, e in result.estimates.items():
        print(f"{name:<7} {e.value:11.5g} [{e.ci95[0]:11.5g}, {e.ci95[1]:11.5g}] {e.prior:10.4g}  {e.unit}")
    methods = sorted({e.ci_method for e in result.estimates.values()})
    print(
        "intervals: "
        + "; ".join(f"{m} ({', '.join(n for n, e in result.estimates.items() if e.ci_method == m)})" for m in methods)
    )
    for col, o in result.outputs.items():
        print(f"{col}: NRMSE {o.nrmse:.3f} (fit {100 * (1 - o.nrmse):.1f}%), residual RMS {o.residual_rms:.3g}")
    m = result.model
    decoupling = base.controller("integral").Khat_W
    print(f"static decoupling Kp_W*K_F = {m.Kp_W * m.K_F:.4g} rpm/mm ([controller.integral] Khat_W = {decoupling:g})")
    for w in result.warnings:
        print(f"warning: {w}")
    for name, path in (("plot", args.plot), ("recipe", args.out)):
        if path:
            print(f"{name}: {path}")
    return 0
