"""Thermocouple receiver and dynamometer drivers against the virtual sensors on real ptys."""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import numpy as np
import pytest

from fswmpc.drivers.dynamometer import Dynamometer
from fswmpc.drivers.interfaces import LinkLost
from fswmpc.drivers.thermocouples import ThermocoupleReceiver
from fswmpc.drivers.virtual import VirtualOptions
from fswmpc.scenarios import get_scenario

RPM = 2000.0


# ----------------------------------------------------------------------------- thermocouples


def test_thermocouple_averages_match_the_plant(make_cell):
    cell = make_cell()
    with ThermocoupleReceiver(cell.cell_config().thermocouples) as tc:
        time.sleep(0.3)
        r = tc.read(RPM)
        st = tc.stats
    assert r.probe.ok and r.shoulder.ok and 8 <= r.n_samples <= 13
    op = cell.sim.op
    assert r.probe_degC == pytest.approx(op.T_degC, abs=2.5)  # ripple 6 degC, noise 0.5 degC
    assert r.shoulder_degC == pytest.approx(op.T_degC + cell.recipe.cell.shoulder_offset_degC, abs=2.5)
    assert st.frames >= 80 and st.bad_frames == 0 and st.missed_frames == 0 and st.late_frames == 0
    assert time.monotonic() - r.t_s < 0.1  # stamped on the monotonic clock


def test_thermocouple_dropped_and_corrupted_frames_are_counted(make_cell):
    cell = make_cell()
    with ThermocoupleReceiver(cell.cell_config().thermocouples) as tc:
        time.sleep(0.1)
        cell.inject("drop", "thermocouples", count=5)
        time.sleep(0.1)
        assert tc.stats.missed_frames == 5 and tc.stats.counter_gaps == 1
        cell.inject("corrupt", "thermocouples", count=7)
        time.sleep(0.1)
        st = tc.stats  # a frame whose sync byte was hit is skipped as garbage, not as a bad frame
        assert st.missed_frames == 12 and st.bad_frames >= 1 and st.garbage_bytes >= 7 * 12
        s = tc.samples(-math.inf, math.inf)
        assert np.all(np.abs(s["probe_degC"] - 550.0) < 30)  # nothing corrupt got through
        assert tc.read(RPM).probe.ok


def test_thermocouple_delay_is_late_and_stale(make_cell_process, wait_until):
    cell = make_cell_process()  # its own process: a stall of this one is not the device's delay
    # a link timeout of 0.4 s, so that the delay lies well between it and stale_after_s (0.05 s): a
    # loaded host that does not run the cell's process for a while adds to the delay, and at the
    # shipped 0.1 s a 20 ms stall would already be a lost link
    cfg = dataclasses.replace(cell.cell_config().thermocouples, link_timeout_s=0.4)
    with ThermocoupleReceiver(cfg) as tc:
        time.sleep(0.1)
        cell.inject("delay", "thermocouples", duration_s=0.3, delay_s=0.15)
        time.sleep(0.2)
        assert tc.read(RPM).probe.state == "stale"
        assert wait_until(lambda: tc.stats.late_frames > 0, timeout_s=1.0)
        time.sleep(0.6)
        assert wait_until(lambda: tc.read(RPM).probe.ok, timeout_s=1.0)
        # the frames were held 0.15 s; a stall of this host adds to the lateness it measures (a reader
        # scheduled late), it never takes from it, and the whole 0.3 s of the fault is not lateness
        assert 0.13 <= tc.stats.max_lateness_s < 0.3
        assert tc.stats.missed_frames == 0


def test_thermocouple_link_cut_and_restored(make_cell, wait_until):
    cell = make_cell()
    with ThermocoupleReceiver(cell.cell_config().thermocouples) as tc:
        time.sleep(0.1)
        cut = cell.inject("cut", "thermocouples")
        time.sleep(0.2)
        with pytest.raises(LinkLost, match="no valid frame"):
            tc.read(RPM)
        cell.restore(cut)
        assert wait_until(lambda: _ok(lambda: tc.read(RPM)), timeout_s=1.0)
        st = tc.stats
        assert st.link_losses == 1 and st.missed_frames >= 50  # the counter tells what was lost


def test_open_and_frozen_thermocouples_are_flagged(make_cell):
    cell = make_cell()
    with ThermocoupleReceiver(cell.cell_config().thermocouples) as tc:
        cell.inject("tc_open", "probe")
        cell.inject("freeze", "shoulder", value=500.0)
        time.sleep(0.35)
        r = tc.read(RPM)
        assert r.probe.state == "open" and math.isnan(r.probe_degC)
        assert r.shoulder.state == "frozen" and r.shoulder_degC == pytest.approx(500.0)
        assert not r.channel("probe").ok


def test_thermocouple_port_hangup_is_link_lost(make_cell, wait_until):
    cell = make_cell()
    tc = ThermocoupleReceiver(cell.cell_config().thermocouples)
    tc.open()
    try:
        time.sleep(0.05)
        cell.stop()
        assert wait_until(lambda: _raises(lambda: tc.read(RPM), LinkLost), timeout_s=1.0)
    finally:
        tc.close()


# ----------------------------------------------------------------------------- force


def test_tare_before_plunge_then_traverse_force(make_cell, wait_until):
    cell = make_cell(approach_s=0.6)
    cfg = cell.cell_config().force
    with Dynamometer(cfg) as fs:
        time.sleep(0.05)
        assert cell.phase(cell.now_s()) == "PLUNGE"
        before = fs.tare(0.3)
        off = cell.options.amplifier_offset_V
        for axis in range(3):  # what the tare removed: the amplifier's offset
            assert before[axis] == pytest.approx(off[axis] * cfg.N_per_V[axis], abs=8.0)
        assert wait_until(lambda: cell.phase(cell.now_s()) == "TRAVERSE", timeout_s=1.0)
        time.sleep(0.1)
        r = fs.read(RPM)
    assert r.ok and r.n_samples >= 70 and r.n_spikes == 0
    # one whole revolution: no ripple left; and no amplifier offset (it would be +100 N)
    assert r.F_N == pytest.approx(cell.sim.op.F_N, abs=30.0)
    assert r.xyz_N[0] == pytest.approx(cell.options.force_ratio_xy[0] * r.F_N, rel=0.05)
    assert fs.stats.missed_frames == 0 and fs.stats.bad_frames == 0


def test_force_spike_is_rejected_and_counted(make_cell, wait_until):
    cell = make_cell()
    with Dynamometer(cell.cell_config().force) as fs:
        time.sleep(0.1)
        cell.inject("spike", "force", count=4, value=15000.0)
        assert wait_until(lambda: fs.read(RPM).n_spikes == 4, timeout_s=1.0)
        r = fs.read(RPM)
        assert not r.saturated
        # 4 samples of +15 kN would move the mean by 800 N; untared: +0.05 V amplifier zero
        assert r.F_N == pytest.approx(4000.0 + 100.0, abs=40.0)
        time.sleep(0.05)  # let those spikes leave the revolution window
        cell.inject("spike", "force", count=2, value=40000.0)  # beyond the ADC range
        assert wait_until(lambda: fs.read(RPM).saturated, timeout_s=1.0)
        r = fs.read(RPM)
        assert not r.ok and r.n_spikes >= 1


def test_frozen_force_is_flagged(make_cell_process):
    cell = make_cell_process()  # its own process: a busy test host does not starve its 2500 Hz stream
    with Dynamometer(cell.cell_config().force) as fs:
        cell.inject("freeze", "force", value=5000.0)
        time.sleep(0.2)
        r = fs.read(RPM)
        assert r.axial.state == "frozen" and not r.ok
        assert r.F_N == pytest.approx(5000.0 + 100.0, abs=1.0)


def test_force_frame_faults(make_cell, wait_until):
    cell = make_cell()
    with Dynamometer(cell.cell_config().force) as fs:
        time.sleep(0.05)
        cell.inject("drop", "force", count=25)
        cell.inject("corrupt", "force", after_s=0.05, count=10)
        time.sleep(0.15)
        st = fs.stats
        assert st.missed_frames == 35 and st.bad_frames >= 1 and st.garbage_bytes >= 10 * 13
        # later than late_after_s (0.02 s), shorter than the link timeout (0.05 s)
        cell.inject("delay", "force", duration_s=0.1, delay_s=0.03)
        assert wait_until(lambda: fs.stats.late_frames > 0, timeout_s=1.0)
        cut = cell.inject("cut", "force", after_s=0.3)
        time.sleep(0.4)
        with pytest.raises(LinkLost):
            fs.read(RPM)
        cell.restore(cut)
        assert wait_until(lambda: _ok(lambda: fs.read(RPM)), timeout_s=1.0)
        # (a loaded machine may stall the 2500 Hz stream past its 50 ms timeout once more)
        assert fs.stats.link_losses >= 1


def test_a_stalled_host_reads_what_arrived_meanwhile(recipe):
    """The host process stops for 0.25 s (5x the link timeout, as in a long garbage collection),
    while the ADC, in its own process as real hardware is, goes on streaming: the first read after
    the stall takes what arrived meanwhile, stamped by the frame counter, so it is fresh, not a
    stale reading and not a lost link, and no frame is missed."""
    from fswmpc.drivers.virtual.process import CellProcess

    with CellProcess(recipe, get_scenario("fig20", recipe), options=VirtualOptions(approach_s=0.0)) as cell:
        with Dynamometer(cell.cell_config().force) as fs:
            time.sleep(0.2)
            assert fs.read(RPM).ok
            interval = sys.getswitchinterval()
            sys.setswitchinterval(5.0)  # no other thread of this process runs until this one blocks
            try:
                t_end = time.monotonic() + 0.25
                while time.monotonic() < t_end:
                    pass
                t_read = time.monotonic()
                r = fs.read(RPM)
            finally:
                sys.setswitchinterval(interval)
            assert r.ok, (r.axial, t_read - r.t_s)
            assert t_read - r.t_s < fs.config.stale_after_s  # the newest sample is as fresh as the stream
            assert fs.stats.missed_frames == 0 and fs.stats.link_losses == 0


def test_a_stalled_in_process_device_is_stale_or_silent_not_fresh(make_cell, wait_until):
    """Against the in-process virtual cell, whose ADC stops with the host (one interpreter), the same
    stall leaves no fresh sample: the read says so (stale or a lost link), it never reads as fresh."""
    cell = make_cell()
    with Dynamometer(cell.cell_config().force) as fs:
        # fresh first (the in-process device's thread shares this interpreter: on a loaded host it may
        # take a while to run), then the stall
        assert wait_until(lambda: _fresh(fs), timeout_s=2.0)
        interval = sys.getswitchinterval()
        sys.setswitchinterval(5.0)
        try:
            t_end = time.monotonic() + 0.25
            while time.monotonic() < t_end:
                pass
            try:
                r = fs.read(RPM)
                fresh = r.ok
            except LinkLost:
                fresh = False
        finally:
            sys.setswitchinterval(interval)
        assert not fresh
        # fresh again once the device runs (on a busy host its thread may take a while to)
        assert wait_until(lambda: _fresh(fs), timeout_s=2.0)


def _raises(fn, exc) -> bool:
    try:
        fn()
    except exc:
        return True
    return False


def _fresh(fs) -> bool:
    """A fresh force reading now (not stale, not silent)."""
    try:
        return fs.read(RPM).ok
    except LinkLost:
        return False


def _ok(fn) -> bool:
    try:
        fn()
    except LinkLost:
        return False
    return True
