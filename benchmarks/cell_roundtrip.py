"""Round trip through the virtual weld cell at the control rate (run by hand).

    python benchmarks/cell_roundtrip.py [--duration 30] [--rate 20]

Sends spindle-speed / z* commands at 20 Hz for 30 s over the real pseudo-
terminal to the emulated robot, with the thermocouple receiver and the
dynamometer streaming at the same time, and reports: frames lost on the clean
link (must be 0), command-to-acknowledge latency p50/p99/max (the emulated
robot answers when a command reaches it, after the recipe's 10 ms serial
latency), command-to-applied latency (the robot applies at its 10 Hz tick),
and the sensor streams' counters. Exit status 1 if anything was lost.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fswmpc.drivers.dynamometer import Dynamometer  # noqa: E402
from fswmpc.drivers.interfaces import DeviceTimeout  # noqa: E402
from fswmpc.drivers.robot import SerialRobotLink  # noqa: E402
from fswmpc.drivers.thermocouples import ThermocoupleReceiver  # noqa: E402
from fswmpc.drivers.virtual import VirtualCell, VirtualOptions  # noqa: E402
from fswmpc.recipe import load_recipe  # noqa: E402
from fswmpc.scenarios import get_scenario  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=30.0, help="seconds of commands")
    ap.add_argument("--rate", type=float, default=20.0, help="command rate [Hz]")
    args = ap.parse_args()
    recipe = load_recipe()
    scenario = get_scenario("recipe", recipe)
    opts = VirtualOptions(approach_s=0.0, traverse_s=args.duration + 5.0)
    n = int(round(args.duration * args.rate))
    period = 1.0 / args.rate
    acks, lost = [], 0
    with VirtualCell(recipe, scenario, options=opts) as cell:
        cfg = cell.cell_config()
        with (
            SerialRobotLink(cfg.robot) as robot,
            ThermocoupleReceiver(cfg.thermocouples) as tc,
            Dynamometer(cfg.force) as fs,
        ):
            t0 = time.monotonic()
            late = 0
            for k in range(n):
                t_tick = t0 + k * period
                wait = t_tick - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                elif wait < -0.5 * period:
                    late += 1
                rpm = 2000.0 + 50.0 * np.sin(2 * np.pi * 0.2 * k * period)
                try:
                    acks.append(robot.command(rpm, 10.5))
                except DeviceTimeout:
                    lost += 1
                if k % 20 == 0:  # the sensors are read as a control loop would
                    tc.read(rpm)
                    fs.read(rpm)
            wall = time.monotonic() - t0
            rs, ts, fst = robot.stats, tc.stats, fs.stats
        cell.check()
    lat = np.array([a.latency_s for a in acks]) * 1e3
    sent_at = {a.seq: a.t_s - a.latency_s for a in acks}
    applied = []
    for a in acks:  # first acknowledgement showing a command applied -> its applied latency
        s = a.applied_seq
        if s in sent_at:
            applied.append((s, a.t_s - sent_at[s]))
    first_seen: dict[int, float] = {}
    for s, dt in applied:
        first_seen.setdefault(s, dt)
    app = np.array(list(first_seen.values())) * 1e3
    p = np.percentile
    out = [
        f"commands: {n} at {args.rate:g} Hz over {wall:.2f} s ({late} ticks late by more than half a period)",
        f"robot link: sent {rs.sent}, acknowledged {rs.acked}, lost {lost}, refused {rs.refused}, "
        f"bad frames {rs.bad_frames}, garbage bytes {rs.garbage_bytes}, "
        f"link losses {rs.link_losses}",
        f"command -> ACK latency [ms]: p50 {p(lat, 50):.2f}  p99 {p(lat, 99):.2f}  "
        f"max {lat.max():.2f}  (includes the emulated 10 ms serial latency)",
    ]
    if len(app):
        out.append(
            f"command -> applied, as seen in a later ACK [ms]: p50 {p(app, 50):.1f}  "
            f"p99 {p(app, 99):.1f}; {len(app)} of {n} commands applied (the robot applies "
            "the newest command at each 10 Hz tick, the others are superseded)"
        )
    for name, st in (("thermocouples", ts), ("force", fst)):
        out.append(
            f"{name}: frames {st.frames}, missed {st.missed_frames}, bad {st.bad_frames}, "
            f"late {st.late_frames}, max lateness {st.max_lateness_s * 1e3:.1f} ms, "
            f"link losses {st.link_losses}"
        )
    print("\n".join(out))
    bad = lost or rs.bad_frames or rs.link_losses or rs.acked != n
    bad = bad or any(st.missed_frames or st.bad_frames or st.link_losses for st in (ts, fst))
    print("clean link: " + ("FRAMES LOST" if bad else "no frame lost"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
