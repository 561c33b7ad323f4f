"""``fswmpc report LOG``: the metrics, loop timing, supervisor events and end of a live weld, from its log."""

from __future__ import annotations

import math

from fswmpc.commands.common import check_plot_path, print_json


def register(sub) -> None:
    p = sub.add_parser("report", help="report on a weld log written by fswmpc weld (also one cut short)")
    p.add_argument("log", metavar="LOG", help="weld log CSV (its run manifest LOG.manifest.json beside it)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--plot", metavar="PNG", help="write a figure of the weld")
    p.set_defaults(func=run)


def _ms(d: dict) -> str:
    return "  ".join(f"{k} {v:.2f}" for k, v in d.items() if not math.isnan(v)) or "n/a"


def run(args) -> int:
    from fswmpc.runtime.report import plot_report, weld_report

    check_plot_path(args.plot)
    rep = weld_report(args.log)  # a log or manifest it cannot use: LogFormatError, one line
    if args.plot:
        plot_report(args.log, args.plot)
    if args.json:
        print_json(rep.as_dict())
        return 0
    m = rep.manifest
    what = f"{m.get('controller')} on {m.get('scenario')} ({m.get('cell')})"
    print(f"weld log {rep.log}: {what}, started {m.get('started_utc')}")
    print(f"  ended: {rep.ended}")
    print(f"  periods {rep.periods}, held {rep.held}, degraded {rep.degraded}, late {rep.late}, skipped {rep.skipped}")
    print(f"  period jitter [ms]      {_ms(rep.jitter_ms)}")
    print(f"  measure -> command [ms] {_ms(rep.latency_ms)}")
    if rep.wakeup_late_ms:
        print(f"  loop wake-up late [ms]  {_ms(rep.wakeup_late_ms)}")
    if rep.held_causes:
        print("  held/degraded/aborted periods by cause: " + ", ".join(f"{k} {n}" for k, n in rep.held_causes.items()))
    for e in rep.events:
        print(f"  {e['t_s']:8.3f} s  {e['action']:<8} {e['event']}")
    for s in rep.exit_steps:
        print(f"  exit {'ok    ' if s['ok'] else 'FAILED'} {s['step']}")
    if rep.shadow:
        sh = rep.shadow
        print(
            f"  shadow {m.get('shadow')}: |w* - shadow| mean {sh['rpm_diff_mean']:.1f} "
            f"max {sh['rpm_diff_max']:.1f} rpm, "
            f"|z* - shadow| mean {sh['z_diff_mean_mm']:.3f} max {sh['z_diff_max_mm']:.3f} mm"
        )
    if rep.metrics is None:
        print("  no metrics: the weld ended before the settling window was over")
    else:
        for k, v in rep.metrics.items():
            if v is not None:
                print(f"  {k:<22} {v:.4g}" if isinstance(v, float) else f"  {k:<22} {v}")
    if args.plot:
        print(f"plot: {args.plot}")
    return 0
