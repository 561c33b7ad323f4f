"""Sensors that lie plausibly, as the virtual cell emulates them through the real drivers.

A thermocouple stuck with its noise still on it and a drifting dynamometer pass every check a
driver can make on its own stream (open, stale, frozen counts): the readings look alive. Only the
supervisor's analytical redundancy (``fswmpc/runtime/redundancy.py``) sees them.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from fswmpc.drivers.dynamometer import Dynamometer
from fswmpc.drivers.thermocouples import ThermocoupleReceiver
from fswmpc.drivers.virtual.faults import describe_faults, parse_fault


def test_the_lying_fault_kinds_parse_and_are_described():
    f = parse_fault("freeze:probe@4,value=540,noise=1")
    assert (f.start_s, f.value, f.noise) == (4.0, 540.0, 1.0)
    assert parse_fault("drift:force@3,value=-400").value == -400.0
    assert "drift: probe, shoulder, force" in describe_faults()
    with pytest.raises(ValueError, match="noise"):
        parse_fault("freeze:probe,noise=-1")
    with pytest.raises(ValueError, match="drift"):
        parse_fault("drift:robot")


def test_a_probe_stuck_with_noise_reads_alive_through_the_driver(make_cell_process):
    cell = make_cell_process()  # its own process, as a receiver is: a busy test host does not starve it
    with ThermocoupleReceiver(cell.cell_config().thermocouples) as tc:
        time.sleep(0.3)
        cell.inject("freeze", "probe", value=540.0, noise=1.0)
        time.sleep(0.2)
        readings = []
        for _ in range(10):
            time.sleep(0.05)
            readings.append(tc.read(2000.0))
    probe = np.array([r.probe_degC for r in readings])
    assert np.all(np.abs(probe - 540.0) < 1.5) and np.ptp(probe) > 0  # stuck, yet never bit-identical
    assert all(r.probe.ok for r in readings)  # not open, not stale, not frozen to the driver
    shoulder = np.array([r.shoulder_degC for r in readings])
    assert np.all(np.abs(shoulder - 525.0) < 10.0)  # the shoulder still follows the tool (550 - 25 degC)


def test_a_drifting_dynamometer_reads_alive_through_the_driver(make_cell_process):
    cell = make_cell_process(approach_s=0.5)  # its own process, as a dynamometer is

    def now_s() -> float:  # the cell's clock: the child shares this host's monotonic clock
        return time.monotonic() - cell.t0

    with Dynamometer(cell.cell_config().force) as fs:
        time.sleep(0.03)
        fs.tare(0.15)  # plunge: out of contact
        time.sleep(max(0.0, 0.5 - now_s()) + 0.2)  # in the traverse
        t0 = now_s()
        cell.inject("drift", "force", value=-400.0)
        time.sleep(1.0)
        r = fs.read(2000.0)
        elapsed = now_s() - t0
    assert r.ok
    # fig20 holds the force at 4000 N; the reading has drifted by -400 N/s since the fault began
    assert r.F_N == pytest.approx(4000.0 - 400.0 * elapsed, abs=250.0)
