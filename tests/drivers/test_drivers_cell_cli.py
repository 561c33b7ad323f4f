"""``fswmpc cell`` as a program: endpoints on stdout, drivers connect, clean shutdown."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fswmpc.drivers.config import load_cell_config
from fswmpc.drivers.interfaces import LinkLost
from fswmpc.drivers.robot import SerialRobotLink
from fswmpc.drivers.spindle import ModbusSpindleDrive
from fswmpc.drivers.thermocouples import ThermocoupleReceiver

ROOT = Path(__file__).resolve().parents[2]


def _start(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "fswmpc", "cell", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


def _endpoints(proc: subprocess.Popen, n: int = 4) -> dict[str, str]:
    lines = [proc.stdout.readline() for _ in range(n)]
    out = {}
    for line in lines:
        m = re.fullmatch(r"(\w+): (\S+)\n", line)
        assert m, f"unexpected line {line!r}; stderr: {proc.stderr.read() if proc.poll() else ''}"
        out[m.group(1)] = m.group(2)
    return out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_cell_prints_endpoints_serves_and_stops_cleanly(sig):
    proc = _start("--scenario", "fig20", "--approach", "0", "--faults", "tc_open:probe@0.3")
    try:
        ep = _endpoints(proc)
        assert list(ep) == ["robot", "spindle", "thermocouples", "force"]
        assert re.fullmatch(r"/dev/pts/\d+", ep["robot"]) and re.fullmatch(r"127\.0\.0\.1:\d+", ep["spindle"])
        host, port = ep["spindle"].split(":")
        cfg = load_cell_config().with_endpoints(
            robot=ep["robot"],
            spindle=(host, int(port)),
            thermocouples=ep["thermocouples"],
            force=ep["force"],
        )
        with SerialRobotLink(cfg.robot) as robot, ModbusSpindleDrive(cfg.spindle) as drive:
            assert robot.command(2000.0, 10.5).phase == "TRAVERSE"
            assert drive.read().running
        with ThermocoupleReceiver(cfg.thermocouples) as tc:
            time.sleep(0.5)  # the fault from the command line starts at 0.3 s
            assert _probe_state(tc) == "open"
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert out == "" and "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def _probe_state(tc: ThermocoupleReceiver, timeout_s: float = 2.0) -> str:
    """The probe's state; a loaded machine may stall the other process's stream for a moment."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return tc.read(2000.0).probe.state
        except LinkLost:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def test_bad_fault_spec_is_one_line_exit_2(capsys):
    from fswmpc.cli import main

    code = main(["cell", "--faults", "tc_open:force"])  # in this process: nothing is started
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "--faults" in err and "probe, shoulder" in err
