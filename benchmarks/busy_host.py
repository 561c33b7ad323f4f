"""Run a command beside N CPU-bound processes: the live runtime and its tests on a busy host.

    python benchmarks/busy_host.py --hogs 2 --repeat 3                # the README's test command
    python benchmarks/busy_host.py --hogs 2 -- fswmpc weld --quiet --duration 60 --log w.csv
    python benchmarks/busy_host.py --hogs 2 --weld 60                 # a weld, and its held periods

Each hog is ``python -c "while True: pass"``; they start before the command and are killed
(by their own pids) when it ends, however it ends. Prints, per run, the exit status and the wall
time, and the load average before and after (what else ran on the machine shows in it). With
``--weld S`` the command is a fault-free ``fswmpc weld`` of S seconds, and the run also prints its
periods, held periods and their causes from the log (the ``cause`` column).
"""

from __future__ import annotations

import argparse
import collections
import csv
import os
import subprocess
import sys
import tempfile
import time

README_TEST = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"]


def _hogs(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


def _weld_summary(log: str) -> str:
    with open(log) as fh:
        rows = [r for r in csv.DictReader(fh) if r["action"] not in ("exit", "end")]
    held = [r for r in rows if r["action"] == "hold"]
    causes = collections.Counter(r.get("cause") or "(none)" for r in held)
    late = [float(r["late_ms"]) for r in rows if r.get("late_ms")]
    out = f"periods {len(rows)}, held {len(held)} ({100.0 * len(held) / max(len(rows), 1):.2f} %)"
    if late:
        late.sort()
        out += f", wake-up lateness median {late[len(late) // 2]:.1f} ms, max {late[-1]:.1f} ms"
    for c, n in causes.most_common():
        out += f"\n    {n:4d}  {c}"
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hogs", type=int, default=2, help="CPU-bound processes beside the command (default 2)")
    ap.add_argument("--repeat", type=int, default=1, help="runs in a row (default 1)")
    ap.add_argument("--weld", type=float, metavar="S", help="run a fault-free `fswmpc weld` of S seconds")
    ap.add_argument("command", nargs="*", help="the command (default: the README's test command)")
    args = ap.parse_args(argv)
    worst = 0
    for i in range(args.repeat):
        tmp = tempfile.mkdtemp(prefix="busy-host-")
        log = os.path.join(tmp, "weld.csv")
        if args.weld:
            cmd = [sys.executable, "-m", "fswmpc", "weld", "--quiet", "--duration", f"{args.weld:g}", "--log", log]
        else:
            cmd = args.command or README_TEST
        before = _load()
        hogs = _hogs(args.hogs)
        t0 = time.monotonic()
        try:
            rc = subprocess.call(cmd)
        finally:
            for h in hogs:
                h.kill()
            for h in hogs:
                h.wait()
        wall = time.monotonic() - t0
        print(
            f"run {i + 1}/{args.repeat}: exit {rc}, {wall:.1f} s beside {args.hogs} CPU-bound processes "
            f"(load before {before}, after {_load()})",
            flush=True,
        )
        if args.weld and os.path.exists(log):
            print("  " + _weld_summary(log), flush=True)
        worst = worst or rc
    return worst


if __name__ == "__main__":
    sys.exit(main())
