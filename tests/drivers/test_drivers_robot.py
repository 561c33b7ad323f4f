"""Robot link driver against the virtual robot over a real pseudo-terminal."""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from fswmpc.drivers.interfaces import CommandRefused, DeviceTimeout, LinkLost
from fswmpc.drivers.robot import SerialRobotLink
from fswmpc.drivers.robot_protocol import LineDecoder, RobotState, parse_robot_frame
from fswmpc.drivers.virtual import VirtualOptions


def test_commands_are_acknowledged_with_what_the_robot_applies(make_cell):
    cell = make_cell()
    with SerialRobotLink(cell.cell_config().robot) as robot:
        first = robot.command(2100.0, 10.6)
        assert first.seq == 1 and first.phase == "TRAVERSE" and first.host_link_ok
        # applied at the robot's next 10 Hz tick: the ACK shows it only if a tick came first
        assert (first.applied_seq, first.rpm_applied) in ((0, 2000.0), (1, 2100.0))
        assert 0.005 < first.latency_s < 0.1  # includes the robot's 10 ms serial latency
        time.sleep(0.2)  # two robot ticks later the command is applied
        ack = robot.command(2100.0, 10.6)
        assert ack.applied_seq >= 1 and ack.rpm_applied == 2100.0 and ack.z_applied_mm == 10.6
        assert ack.position_mm == pytest.approx(cell.position_mm(cell.now_s()), abs=0.5)
        with cell.lock:
            assert cell.sim.applied == (2100.0, 10.6)
        assert robot.state().t_s >= ack.t_s


def test_three_second_round_trip_at_20_hz_loses_nothing(make_cell):
    """The short version of benchmarks/cell_roundtrip.py (30 s)."""
    cell = make_cell()
    with SerialRobotLink(cell.cell_config().robot) as robot:
        t_next = time.monotonic()
        acks = []
        for k in range(60):
            t_next += 0.05
            acks.append(robot.command(2000.0 + k, 10.5))
            time.sleep(max(0.0, t_next - time.monotonic()))
        assert [a.seq for a in acks] == list(range(1, 61))
        assert robot.stats.lost == 0 and robot.stats.acked == 60 and robot.stats.bad_frames == 0
        assert np.percentile(robot.latencies_s, 99) < robot.config.ack_timeout_s
        # the robot applied the commands at its own ticks, in order
        applied = [a.applied_seq for a in acks]
        assert applied == sorted(applied) and applied[-1] >= 57


def test_phase_and_range_refusals(make_cell, wait_until):
    cell = make_cell(approach_s=5.0)  # still in the plunge
    with SerialRobotLink(cell.cell_config().robot) as robot:
        with pytest.raises(CommandRefused) as info:
            robot.command(2000.0, 10.5)
        assert info.value.code == "PHASE"
        assert wait_until(lambda: robot.stats.heartbeats_received > 0, timeout_s=1.0)
        assert robot.state().phase == "PLUNGE" and robot.state().seq is None
    cell2 = make_cell()
    with SerialRobotLink(cell2.cell_config().robot) as robot:
        with pytest.raises(CommandRefused, match="RANGE"):
            robot.command(5000.0, 10.5)  # above the recipe's rpm_max
        assert robot.stats.refused == 1


def test_dropped_and_corrupted_acks_time_out_and_are_counted(make_cell):
    cell = make_cell()
    with SerialRobotLink(cell.cell_config().robot) as robot:
        robot.command(2000.0, 10.5)
        cell.inject("drop", "robot", count=1)
        with pytest.raises(DeviceTimeout):
            robot.command(2000.0, 10.5)
        cell.inject("corrupt", "robot", count=1)
        with pytest.raises(DeviceTimeout):
            robot.command(2000.0, 10.5)
        assert robot.stats.bad_frames >= 1  # the corrupted ACK was seen and rejected
        ok = robot.command(2000.0, 10.5)  # no retry happened behind our back
        assert ok.seq == robot.stats.sent and robot.stats.lost == 2


def test_delayed_acks(make_cell):
    cell = make_cell()
    with SerialRobotLink(cell.cell_config().robot) as robot:
        cell.inject("delay", "robot", count=1, delay_s=0.3)
        seq = robot.send(2000.0, 10.5)
        with pytest.raises(DeviceTimeout):
            robot.wait_ack(seq)
        late = robot.wait_ack(seq, timeout_s=1.0)  # it does arrive, late
        assert late.latency_s > 0.3


def test_link_cut_is_link_lost_until_restored(make_cell, wait_until):
    # the robot's watchdog would run its safe stop after 1 s of silence in the traverse (and then
    # refuse CMD with PHASE, tests/drivers/test_drivers_exit.py); here it is the host side that counts
    cell = make_cell(options=VirtualOptions(approach_s=0.0, robot_watchdog_s=30.0))
    with SerialRobotLink(cell.cell_config().robot) as robot:
        robot.command(2000.0, 10.5)
        cut = cell.inject("cut", "robot")
        with pytest.raises(DeviceTimeout):
            robot.command(2000.0, 10.5)
        assert wait_until(lambda: _raises(robot.state, LinkLost), timeout_s=2.0)
        with pytest.raises(LinkLost):
            robot.send(2000.0, 10.5)
        cell.restore(cut)
        assert wait_until(lambda: not _raises(robot.state, LinkLost), timeout_s=1.0)
        assert robot.command(2000.0, 10.5).phase == "TRAVERSE"
        assert robot.stats.link_losses == 1


def test_port_hangup_is_link_lost(make_cell, wait_until):
    cell = make_cell()
    robot = SerialRobotLink(cell.cell_config().robot)
    robot.open()
    try:
        robot.command(2000.0, 10.5)
        cell.stop()
        assert wait_until(lambda: _raises(lambda: robot.send(2000.0, 10.5), LinkLost), timeout_s=2.0)
    finally:
        robot.close()


def test_robot_heartbeat_and_watchdog(make_cell):
    """Without host frames the robot keeps its heartbeat and flags the host link lost."""
    cell = make_cell()
    port = serial.Serial(cell.endpoints["robot"], 115200, timeout=0.05)
    try:
        dec = LineDecoder(parse_robot_frame)
        frames: list[RobotState] = []
        deadline = time.monotonic() + cell.options.robot_watchdog_s + 0.5
        while time.monotonic() < deadline:
            frames += dec.feed(port.read(256))
        hb = [f for f in frames if f.kind == "HB"]
        assert len(hb) >= 5 and [f.seq for f in hb] == sorted(f.seq for f in hb)
        assert hb[0].link and not hb[-1].link
    finally:
        port.close()


def test_open_missing_port_is_link_lost(make_cell):
    from dataclasses import replace

    cfg = make_cell().cell_config().robot
    with pytest.raises(LinkLost, match="cannot open"):
        SerialRobotLink(replace(cfg, port="/dev/does-not-exist")).open()


def _raises(fn, exc) -> bool:
    try:
        fn()
    except exc:
        return True
    return False


def test_host_heartbeat_keeps_the_robot_watchdog_fed(make_cell):
    cell = make_cell()
    with SerialRobotLink(cell.cell_config().robot) as robot:
        time.sleep(cell.options.robot_watchdog_s + 0.3)  # no command at all
        state = robot.state()
        assert state.seq is None and state.host_link_ok  # a robot heartbeat, host heard
        assert robot.stats.heartbeats_sent >= 5 and robot.stats.heartbeats_received >= 5
        assert robot.stats.sent == 0


def _hold_the_interpreter(seconds: float) -> None:
    """Keep this thread running Python for ``seconds`` without letting another thread in (a busy
    host as a reader thread sees it: woken, but not scheduled)."""
    import sys

    interval = sys.getswitchinterval()
    sys.setswitchinterval(10.0)
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pass
    finally:
        sys.setswitchinterval(interval)


def test_a_reply_read_late_by_a_starved_host_is_not_lost(make_cell_process):
    """The robot (its own process) acknowledges at once; the host's reader cannot run for 0.4 s,
    far past the 0.15 s deadline. The reply waited in the port in time: ok, not lost or late."""
    cell = make_cell_process()
    with SerialRobotLink(cell.cell_config().robot) as robot:
        robot.command(2000.0, 10.5)
        robot.ack_outcomes()
        seq = robot.send(2000.0, 10.5)
        _hold_the_interpreter(0.4)
        outcomes = robot.ack_outcomes()
        assert [(o.seq, o.kind) for o in outcomes] == [(seq, "ok")]
        assert outcomes[0].latency_s > robot.config.ack_timeout_s  # read that late, yet in time
        assert robot.wait_ack(seq).seq == seq
        assert robot.stats.lost == 0 and robot.stats.late == 0


def test_a_reply_that_truly_came_late_is_still_lost(make_cell_process):
    """The same starved host, and a robot that really answers 0.3 s late: lost, then late."""
    cell = make_cell_process()
    with SerialRobotLink(cell.cell_config().robot) as robot:
        robot.command(2000.0, 10.5)
        robot.ack_outcomes()
        cell.inject("delay", "robot", count=1, delay_s=0.3)
        seq = robot.send(2000.0, 10.5)
        time.sleep(0.2)  # the host looks at the port past the deadline: nothing there
        with pytest.raises(DeviceTimeout):
            robot.wait_ack(seq)
        _hold_the_interpreter(0.3)  # the reply comes meanwhile, read only after
        kinds = [o.kind for o in robot.ack_outcomes() if o.seq == seq]
        assert kinds == ["lost", "late"]
        assert robot.stats.lost == 1 and robot.stats.late == 1
