"""A live virtual-cell weld against the simulation of the same weld, per controller (run by hand).

    python benchmarks/live_vs_sim.py [--scenario fig29] [--controllers integral,smith,mpc] [--parallel 3]

Welds the scenario through the drivers, the supervisor and the log (``fswmpc weld`` against
the virtual cell, one process per controller), simulates it (``fswmpc simulate``), and reads
the weld log back (``fswmpc report``). Prints, per controller and metric, the live value, the
simulated one and their ratio, and how far the report's metrics are from the weld's own.
The live weld differs from the simulation by the wall-clock timing (the robot's tick phase, the
serial latency's jitter, the sensors' frame timing) and its noise draws.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

KEYS = ("iae_T", "iae_F", "max_abs_err_T", "max_abs_err_F", "time_outside_T_s", "limit_violations")


def _json(*args: str) -> dict:
    p = subprocess.run([sys.executable, "-m", "fswmpc", *args, "--json"], capture_output=True, text=True)
    if p.returncode not in (0, 1):
        raise SystemExit(f"fswmpc {' '.join(args)} failed: {p.stderr}")
    return json.loads(p.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="fig29")
    ap.add_argument("--controllers", default="integral,smith,mpc")
    ap.add_argument("--parallel", type=int, default=3, help="live welds at once (each its own process)")
    args = ap.parse_args()
    ctrls = args.controllers.split(",")
    worst_live, worst_report = 0.0, 0.0
    with tempfile.TemporaryDirectory() as tmp:
        logs = {c: Path(tmp) / f"{c}.csv" for c in ctrls}
        welds: dict[str, dict] = {}
        for i in range(0, len(ctrls), args.parallel):
            batch = ctrls[i : i + args.parallel]
            procs = {
                c: subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "fswmpc",
                        "weld",
                        "--scenario",
                        args.scenario,
                        "--controller",
                        c,
                        "--json",
                        "--log",
                        str(logs[c]),
                    ],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                )
                for c in batch
            }
            for c, p in procs.items():
                out, err = p.communicate()
                welds[c] = json.loads(out)
        incomplete: list[str] = []
        for c in ctrls:
            sim = _json("simulate", "--scenario", args.scenario, "--controller", c)["metrics"]
            rep = _json("report", str(logs[c]))
            live = welds[c]["metrics"]
            w = welds[c]
            print(f"{c}: weld {w['status']}, {w['ticks']} periods, {w['hold_ticks']} held, {w['overruns']} late")
            if live is None or rep.get("metrics") is None:  # ended before the settling window: nothing to compare
                print(f"  no metrics to compare: {w.get('reason', '')}")
                incomplete.append(c)
                continue
            print(f"  {'metric':<18} {'live':>10} {'simulated':>10} {'live/sim':>9} {'report/live':>12}")
            for k in KEYS:
                a, b, r = live[k], sim[k], rep["metrics"][k]
                ratio = a / b if b else float("nan")
                rr = r / a if a else (1.0 if r == a else float("nan"))
                if k not in ("limit_violations", "time_outside_T_s") and b:
                    worst_live = max(worst_live, abs(ratio - 1))
                if a:
                    worst_report = max(worst_report, abs(rr - 1))
                print(f"  {k:<18} {a:>10.4g} {b:>10.4g} {ratio:>9.3f} {rr:>12.5f}")
    print(
        f"worst |live/sim - 1| over IAE and peak errors: {worst_live:.1%}; worst |report/live - 1|: {worst_report:.4%}"
    )
    if incomplete:
        print(f"not compared (the weld did not run its course, e.g. on a starved host): {', '.join(incomplete)}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
