"""Loop timing of a live weld against the virtual cell at the control rate (run by hand).

    python benchmarks/loop_timing.py [--duration 30] [--controller integral] [--load N]

Welds ``--duration`` seconds of the paper's recipe through the drivers, the
supervisor and the log (the same code as ``fswmpc weld``), then reports from
the weld's own log: the period jitter (|actual period - Ts|), the
measurement-to-command latency (period start -> command sent), the command
acknowledgement latency, and the late / skipped periods. ``--load N`` runs N
extra processes that keep a core busy each (the weld then shares the 2 cores
with them, and with the virtual cell, which runs in the weld's process).
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fswmpc.recipe import load_recipe  # noqa: E402
from fswmpc.runtime.procedure import weld_on_cell  # noqa: E402
from fswmpc.scenarios import get_scenario  # noqa: E402


def _burn(stop_at: float) -> None:
    x = 0
    while time.time() < stop_at:
        x += 1


def _stats(a: np.ndarray) -> str:
    return f"p50 {np.percentile(a, 50):6.2f}  p99 {np.percentile(a, 99):6.2f}  max {a.max():6.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=30.0, help="traverse seconds")
    ap.add_argument("--controller", default="integral")
    ap.add_argument("--load", type=int, default=0, help="CPU-bound processes running beside the weld")
    args = ap.parse_args()
    recipe = load_recipe()
    sc = get_scenario("recipe", recipe)
    burners = [
        multiprocessing.Process(target=_burn, args=(time.time() + args.duration + 10.0,), daemon=True)
        for _ in range(args.load)
    ]
    for p in burners:
        p.start()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            log = Path(tmp) / "weld.csv"
            out = weld_on_cell(recipe, args.controller, sc, args.duration, log)
            with log.open() as fh:
                rows = [r for r in csv.DictReader(fh) if r["action"] not in ("exit", "end")]
    finally:
        for p in burners:
            p.terminate()
    res = out.result
    Ts = recipe.control_period_s
    t = np.array([float(r["t_s"]) for r in rows])
    t_cmd = np.array([float(r["t_cmd_s"]) for r in rows])
    ack = np.array([float(r["ack_ms"]) for r in rows if r["ack_ms"]])
    print(f"weld {res.status}: {res.ticks} periods of {Ts * 1e3:g} ms, controller {out.controller}, load {args.load}")
    print(f"late periods {res.overruns}, skipped {res.skipped}, held {res.hold_ticks}, degraded {res.degraded_ticks}")
    print(f"period jitter [ms]          {_stats(np.abs(np.diff(t) - Ts) * 1e3)}")
    print(f"measure -> command [ms]     {_stats((t_cmd - t) * 1e3)}")
    print(f"command -> ACK [ms]         {_stats(ack)}  (includes the emulated 10 ms serial latency)")
    return 0 if res.status == "completed" else 1


if __name__ == "__main__":
    raise SystemExit(main())
