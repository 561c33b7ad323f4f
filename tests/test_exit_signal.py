"""A SIGTERM while the exit sequence waits on a robot that cannot answer: the sequence is not cut
short, and the weld still ends within the sequence's bound (``exit_bound_s``).

A real ``python -m fswmpc weld`` against its own virtual cell; the robot link is cut mid-weld
(both ways, for longer than the exit), so every exit request goes unanswered and each step can
only end at its deadline.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fswmpc.recipe import load_recipe, recipe_text
from fswmpc.runtime.exit import exit_bound_s, retract_deadline_s, spindle_stop_deadline_s

ROOT = Path(__file__).resolve().parents[1]
START_S = 60.0  # the virtual cell's start-up and the weld's set-up on a loaded machine


def _exit_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return [r for r in csv.DictReader(fh) if r.get("action") in ("exit", "end")]


def test_sigterm_during_the_exit_neither_cuts_it_short_nor_keeps_it_past_its_bound(tmp_path):
    text = recipe_text()
    for old, new in {
        "retract_rate_mm_s = 5.0": "retract_rate_mm_s = 50.0",
        "spindle_stop_rate_rpm_s = 1000.0": "spindle_stop_rate_rpm_s = 20000.0",
    }.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "fast-exit.toml"
    path.write_text(text)
    recipe = load_recipe(path)
    bound = exit_bound_s(recipe)  # 1 + (18 / 50 + 2) + (2900 / 20000 + 2) + 0.3 = 5.8 s
    log = tmp_path / "weld.csv"
    cmd = [sys.executable, "-m", "fswmpc", "weld", "--recipe", str(path), "--duration", "20"]
    cmd += ["--faults", "cut:robot@3+60", "--json", "--quiet", "--log", str(log)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + START_S
        while not _exit_rows(log) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        rows = _exit_rows(log)
        assert rows and rows[0]["event"].startswith("stop_loops:"), (rows, proc.poll())
        began = time.monotonic()
        time.sleep(0.5)  # the retract's request is being resent to a robot that does not answer
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=bound + 10.0)
        ended = time.monotonic()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert "Traceback" not in err, err
    assert proc.returncode >= 0, proc.returncode  # handled, not killed by the signal
    rows = _exit_rows(log)
    steps = [r for r in rows if r["action"] == "exit"]
    assert [s["event"].split(":")[0] for s in steps] == ["stop_loops", "hold_speed", "retract", "stop_spindle"]
    assert rows[-1]["action"] == "end" and rows[-1]["status"] == "exit failed", rows[-1]
    retract, stop = steps[2], steps[3]
    assert retract["status"] == stop["status"] == "failed", steps  # the robot never confirmed either
    # each step waited for its deadline (the robot's state unknown: from z_max_mm and rpm_max), the
    # SIGTERM 0.5 s into the retract cut neither short, and none waited longer
    t = [float(s["t_s"]) for s in steps]
    slack = 0.3  # a loaded machine: thread wake-ups, the driver's last wait
    assert t[2] - t[1] == pytest.approx(retract_deadline_s(recipe), abs=slack), steps
    assert t[3] - t[2] == pytest.approx(spindle_stop_deadline_s(recipe), abs=slack), steps
    assert t[3] - t[0] <= bound
    assert ended - began <= bound + 3.0  # the process ended with its exit (and wrote its end)
