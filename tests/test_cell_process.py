"""The virtual cell in its own process: ``fswmpc weld`` starts it, and nothing outlives the weld.

Real programs and signals: ``python -m fswmpc weld`` against its child-process virtual cell,
killed with SIGKILL mid-traverse (no handler, no exit sequence of its own): the child sees its
host gone, its robot runs its own safe stop (retract, then spindle stop), and it exits; no
process is left behind. And an ordinary weld leaves none either.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

if not sys.platform.startswith("linux"):
    pytest.skip("reads /proc for the weld's children", allow_module_level=True)


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _weld(tmp_path: Path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "fswmpc", "weld", "--quiet", "--log", str(tmp_path / "w.csv"), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
    )


def _wait_rows(log: Path, n: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log.exists() and log.read_text().count("\n") > n:
            return
        time.sleep(0.1)
    raise AssertionError(f"the weld did not log {n} periods within {timeout_s} s")


def test_kill_9_of_the_weld_leaves_no_process_and_the_robot_stops_itself(tmp_path):
    weld = _weld(tmp_path, "--duration", "30")
    try:
        _wait_rows(tmp_path / "w.csv", 20, 60.0)  # a second of traverse under closed-loop control
        kids = _children(weld.pid)
        assert len(kids) == 1, kids  # the virtual cell
        cell = kids[0]
        assert "fswmpc.drivers.virtual.process" in Path(f"/proc/{cell}/cmdline").read_text()
        weld.send_signal(signal.SIGKILL)
        # the weld's stderr is also the cell's: it reaches EOF once the cell has exited too
        _, err = weld.communicate(timeout=60)
    finally:
        if weld.poll() is None:
            weld.kill()
            weld.wait()
    assert weld.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 5.0
    while _alive(cell) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(cell), "the virtual cell outlived its weld"
    assert "its host is gone; the robot runs its own safe stop" in err, err
    m = re.search(r"robot safe stop done \(watchdog\): retracted at ([0-9.]+) s, spindle stopped at ([0-9.]+) s", err)
    assert m, err
    retracted, stopped = float(m.group(1)), float(m.group(2))
    assert retracted <= stopped  # tool out of the plate first, then the spindle stops


def test_a_weld_that_ends_leaves_no_process(tmp_path):
    weld = _weld(tmp_path, "--duration", "1", "--scenario", "fig20")
    seen: set[int] = set()
    deadline = time.monotonic() + 120
    while weld.poll() is None and time.monotonic() < deadline:
        seen.update(_children(weld.pid))
        time.sleep(0.1)
    out, err = weld.communicate(timeout=30)
    assert weld.returncode == 0, (out, err)
    assert seen, "the virtual cell was not a child process"
    assert not [p for p in seen if _alive(p)]


def test_a_burst_of_stop_signals_still_ends_the_cell():
    """The parent's death arrives as SIGTERM (PR_SET_PDEATHSIG) while the cell may itself be
    noting its host gone: a handler that took a lock there deadlocked, and the cell outlived its
    weld. SIGTERM after SIGTERM, in the middle of whatever the cell does: it still ends."""
    from fswmpc.drivers.virtual import VirtualOptions
    from fswmpc.drivers.virtual.process import CellProcess
    from fswmpc.recipe import load_recipe
    from fswmpc.scenarios import get_scenario

    recipe = load_recipe()
    cell = CellProcess(recipe, get_scenario("fig20", recipe), options=VirtualOptions(approach_s=0.0)).start()
    try:
        end = time.monotonic() + 2.0  # a flood: some land while the handler of the one before runs
        while time.monotonic() < end and cell.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(cell.pid, signal.SIGTERM)
        cell.proc.wait(timeout=30)
    finally:
        if cell.proc.poll() is None:
            cell.proc.kill()
            cell.proc.wait()
            raise AssertionError("the virtual cell hung on its stop signals")
    assert cell.proc.returncode == 0


def test_a_cell_the_host_does_not_run_records_the_stall():
    """Stopped by the host for 0.2 s (SIGSTOP, as a starved process is), the cell reports one stall
    of about that length and when it began: a sensor that fell silent then was silent for real."""
    from fswmpc.drivers.virtual import VirtualOptions
    from fswmpc.drivers.virtual.process import CellProcess
    from fswmpc.recipe import load_recipe
    from fswmpc.scenarios import get_scenario

    recipe = load_recipe()
    with CellProcess(recipe, get_scenario("fig20", recipe), options=VirtualOptions(approach_s=0.0)) as cell:
        time.sleep(0.3)
        t_stop = time.monotonic()
        os.kill(cell.pid, signal.SIGSTOP)
        time.sleep(0.2)
        os.kill(cell.pid, signal.SIGCONT)
        time.sleep(0.2)
        cell.stop()
    long = [(cell.t0 + tau, gap) for tau, gap in cell.stalls if gap > 0.15]
    assert len(long) == 1, cell.stalls
    start, gap = long[0]
    assert t_stop - 0.02 <= start <= t_stop + 0.01 and 0.19 <= gap <= 0.5, (start - t_stop, gap)
