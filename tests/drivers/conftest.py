"""Fixtures for the driver tests: a virtual cell per test, always stopped."""

from __future__ import annotations

import dataclasses
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from fswmpc.drivers.config import load_cell_config
from fswmpc.drivers.virtual import VirtualCell, VirtualOptions
from fswmpc.recipe import load_recipe
from fswmpc.scenarios import get_scenario


@pytest.fixture(scope="session")
def recipe():
    return load_recipe()


def _cell_args(approach_s: float, kw: dict) -> VirtualOptions:
    """The cell's options (popped from ``kw``), and its config in ``kw``: a Modbus reply may take
    more than the shipped 0.1 s on a loaded test machine."""
    cfg = kw.pop("config", None) or load_cell_config()
    kw["config"] = dataclasses.replace(cfg, spindle=dataclasses.replace(cfg.spindle, timeout_s=0.3))
    return kw.pop("options", None) or VirtualOptions(approach_s=approach_s)


@pytest.fixture
def make_cell(recipe) -> Iterator[Callable[..., VirtualCell]]:
    """Start virtual cells (fig20: steady traverse at the operating point); stops them after."""
    cells: list[VirtualCell] = []

    def make(approach_s: float = 0.0, scenario: str = "fig20", **kw) -> VirtualCell:
        opts = _cell_args(approach_s, kw)
        cell = VirtualCell(recipe, get_scenario(scenario, recipe), options=opts, **kw).start()
        cells.append(cell)
        return cell

    threads_before = set(threading.enumerate())
    fds_before = len(os.listdir("/proc/self/fd"))
    yield make
    for cell in cells:
        cell.check()
        cell.stop()
    for cell in cells:  # the Modbus server is gone with its cell
        with socket.socket() as s:
            assert s.connect_ex(("127.0.0.1", cell.spindle.port)) != 0
    # every thread the test started (devices, drivers) must be gone
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        left = [t for t in threading.enumerate() if t not in threads_before and t.is_alive()]
        if not left:
            break
        time.sleep(0.05)
    assert not left, f"threads left running: {[t.name for t in left]}"
    # and every pseudo-terminal, port and socket is closed
    assert len(os.listdir("/proc/self/fd")) <= fds_before


@pytest.fixture
def make_cell_process(recipe):
    """Start virtual cells each in its own process (as a weld runs them); stops them after and checks
    that no process is left."""
    from fswmpc.drivers.virtual.process import CellProcess

    cells: list[CellProcess] = []

    def make(approach_s: float = 0.0, scenario: str = "fig20", **kw) -> CellProcess:
        opts = _cell_args(approach_s, kw)
        cell = CellProcess(recipe, get_scenario(scenario, recipe), options=opts, **kw).start()
        cells.append(cell)
        return cell

    yield make
    for cell in cells:
        cell.stop()
        cell.check()
        assert cell.proc.poll() is not None, "a virtual cell process was left running"


def _wait_until(cond: Callable[[], bool], timeout_s: float = 2.0, step_s: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step_s)
    return cond()


@pytest.fixture
def wait_until():
    """``wait_until(cond, timeout_s)``: poll ``cond`` until true or timeout; the last result."""
    return _wait_until
