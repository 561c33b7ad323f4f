"""The safe stop (RET, SPN), the robot's own safe stop and the exit faults, through the virtual cell.

Real pseudo-terminals, the real Modbus server, the real drivers. Times the
robot program records (``retracted_at``, ``exit_log``, ...) are virtual-cell
time, on the same clock as ``cell.now_s()``; bounds allow one robot tick, the
link latency and a loaded machine.
"""

from __future__ import annotations

import math
import time

import pytest
import serial

from fswmpc.drivers.dynamometer import Dynamometer
from fswmpc.drivers.interfaces import CommandRefused, DeviceTimeout, LinkLost
from fswmpc.drivers.robot import SerialRobotLink
from fswmpc.drivers.robot_protocol import (
    LineDecoder,
    RobotNak,
    RobotState,
    encode_command,
    encode_spindle,
    parse_robot_frame,
)
from fswmpc.drivers.spindle import ModbusSpindleDrive
from fswmpc.drivers.thermocouples import ThermocoupleReceiver
from fswmpc.drivers.virtual import VirtualOptions
from fswmpc.drivers.virtual.faults import describe_faults, parse_fault

TICK_S = 0.1  # the shipped recipe's robot_rate_hz = 10
LATENCY_S = 0.01  # its link_latency_s
SLACK_S = 0.15  # a loaded 2-core machine: thread wake-ups, serial reads


def _refused(robot: SerialRobotLink, seq: int) -> str:
    try:
        robot.wait_ack(seq, timeout_s=1.0)  # (a late reply still counts here)
    except CommandRefused as exc:
        return exc.code
    return ""


def _on_ticks(cell, values: set[float], ramp) -> None:
    """Every value seen lies on the ramp at one of the robot's update ticks (a staircase)."""
    sim = cell.sim
    j0 = math.floor((ramp.t0_s - sim.tick0) / sim.Tr)
    steps = {round(ramp.value(sim.tick0 + j * sim.Tr), 3) for j in range(j0, j0 + 200)}
    assert values <= steps, sorted(values - steps)


# ----------------------------------------------------------------------------- host safe stop


def test_retract_then_stop_the_spindle_in_the_traverse(make_cell, wait_until):
    cell = make_cell(options=VirtualOptions(approach_s=0.35, traverse_s=20.0))
    cfg = cell.cell_config()
    with (
        SerialRobotLink(cfg.robot) as robot,
        Dynamometer(cfg.force) as fs,
        ThermocoupleReceiver(cfg.thermocouples) as tc,
        ModbusSpindleDrive(cfg.spindle) as drive,
    ):
        time.sleep(0.03)
        fs.tare(0.15)  # plunge: out of contact
        assert wait_until(lambda: cell.phase(cell.now_s()) == "TRAVERSE", timeout_s=2.0)
        for _ in range(6):  # the loop commands at 20 Hz
            last = robot.command(2050.0, 10.5)
            time.sleep(0.05)
        assert last.phase == "TRAVERSE"
        assert wait_until(lambda: cell.applied() == (2050.0, 10.5), timeout_s=1.0)
        assert fs.read(2050.0).F_N == pytest.approx(4000.0, abs=150.0)
        assert drive.read().speed_rpm == 2050.0  # the drive reads what the robot applies

        # RET: leave host control, z* to the clearance at 20 mm/s, the spindle keeps turning
        tau_sent = cell.now_s()
        seq = robot.retract(0.0, 20.0)
        ack = robot.wait_ack(seq, 1.0)
        assert ack.seq == seq and ack.phase == "RETRACT" and ack.rpm_applied == 2050.0
        assert _refused(robot, robot.send(2050.0, 10.5)) == "PHASE"  # host control is over
        seen: set[float] = set()

        def retracted() -> bool:
            st = robot.state()
            seen.add(st.z_applied_mm)
            return st.z_applied_mm == 0.0

        assert wait_until(retracted, timeout_s=3.0, step_s=0.02)
        st = robot.state()
        assert st.phase == "RETRACT" and st.rpm_applied == 2050.0 and st.applied_seq == seq
        rob = cell.robot
        assert rob.exit_log == [(pytest.approx(tau_sent + LATENCY_S, abs=SLACK_S), "RET", (0.0, 20.0))]
        _on_ticks(cell, seen, rob.exit.z)  # ACK/HB frames report the staircase of the ticks
        took = rob.retracted_at - tau_sent
        assert 10.5 / 20.0 <= took <= 10.5 / 20.0 + TICK_S + LATENCY_S + SLACK_S, took
        # the tool left the plate at the tick where the applied z* crossed the surface
        assert cell.surface_z_mm == pytest.approx(2.5)
        C = cell.contact_end_s
        assert rob.exit.z.value(C) <= 2.5 < rob.exit.z.value(C - TICK_S)
        assert 0.4 <= C - cell.sim_time(rob.exit_log[0][0]) <= 0.4 + TICK_S + 1e-6
        assert wait_until(lambda: cell.now_s() > cell.options.approach_s + C + 0.1, timeout_s=2.0)
        assert abs(fs.read(2050.0).F_N) < 60.0  # zero force plus noise, tared
        assert tc.read(2050.0).probe_degC == pytest.approx(cell.options.ambient_degC, abs=4.0)

        # SPN 0: stop the spindle; z* stays at the clearance
        seq2 = robot.spindle(0.0, 10000.0)
        assert robot.wait_ack(seq2, 1.0).phase == "RETRACT"
        assert wait_until(lambda: robot.state().phase == "IDLE", timeout_s=2.0)
        st = robot.state()
        assert (st.rpm_applied, st.z_applied_mm, st.applied_seq) == (0.0, 0.0, seq2)
        r = drive.read()
        assert r.speed_rpm == 0.0 and not r.running and r.ready
        assert rob.retracted_at < rob.spindle_stopped_at  # retracted, then the spindle stopped
        assert rob.spindle_stopped_at - rob.exit_log[1][0] <= 2050.0 / 10000.0 + TICK_S + 1e-6
        assert [e[1:] for e in rob.exit_log] == [("RET", (0.0, 20.0)), ("SPN", (0.0, 10000.0))]
        assert _refused(robot, robot.send(2050.0, 10.5)) == "PHASE"
        assert rob.program_stop is None  # the host stopped the cell, not the program
        assert len(rob.received) == 6 and all(c[1:] == (2050.0, 10.5) for c in rob.received)


def test_refused_safe_stop_requests_change_nothing(make_cell):
    cell = make_cell()
    with SerialRobotLink(cell.cell_config().robot) as robot:
        robot.command(2000.0, 10.5)
        bad = [
            robot.retract(11.0, 5.0),  # deeper than the applied 10.5 mm: a retract never plunges
            robot.retract(0.0, 0.0),
            robot.retract(0.0, -5.0),
            robot.retract(0.0, 150.0),  # above the robot's 100 mm/s
            robot.spindle(3000.0, 1000.0),  # above rpm_max
            robot.spindle(-10.0, 1000.0),
            robot.spindle(0.0, 0.0),
            robot.spindle(0.0, 25000.0),  # above the robot's 20000 rpm/s
        ]
        assert [_refused(robot, s) for s in bad] == ["RANGE"] * len(bad)
        assert robot.command(2000.0, 10.5).phase == "TRAVERSE"  # still under host control
        assert cell.robot.exit is None and cell.robot.exit_log == []
        # the limits themselves are accepted
        assert robot.wait_ack(robot.retract(10.5, 100.0), 1.0).phase == "RETRACT"
        robot.wait_ack(robot.spindle(2900.0, 20000.0), 1.0)
        assert [e[1] for e in cell.robot.exit_log] == ["RET", "SPN"]
        assert robot.stats.refused == len(bad)


def test_safe_stop_is_accepted_in_the_plunge_and_when_idle(make_cell, wait_until):
    cell = make_cell(approach_s=5.0)
    cfg = cell.cell_config()
    with SerialRobotLink(cfg.robot) as robot, ModbusSpindleDrive(cfg.spindle) as drive:
        assert robot.wait_ack(robot.spindle(0.0, 20000.0), 1.0).phase == "RETRACT"
        assert _refused(robot, robot.send(2000.0, 10.5)) == "PHASE"
        assert wait_until(lambda: robot.state().phase == "IDLE", timeout_s=1.0)  # z* stayed, 0 rpm
        st = robot.state()
        assert st.rpm_applied == 0.0 and st.z_applied_mm == 10.5 and st.position_mm == 0.0
        assert not drive.read().running
        ack = robot.wait_ack(robot.retract(0.0, 100.0), 1.0)  # in IDLE
        assert ack.phase == "RETRACT"
        assert wait_until(lambda: robot.state().z_applied_mm == 0.0, timeout_s=1.0)
        assert wait_until(lambda: robot.state().phase == "IDLE", timeout_s=1.0)
        assert cell.contact_end_s == 0.0  # the tool never enters the plate
        rob = cell.robot
        assert rob.spindle_stopped_at < rob.retracted_at  # the order the host asked for


# ----------------------------------------------------------------------------- acknowledgement fates


def test_ack_outcomes_report_every_command_once(make_cell, wait_until):
    cell = make_cell()
    with SerialRobotLink(cell.cell_config().robot) as robot:
        s1 = robot.send(2000.0, 10.5)
        robot.wait_ack(s1)
        drop = cell.inject("drop", "robot", duration_s=5.0)
        s2 = robot.send(2000.0, 10.5)
        with pytest.raises(DeviceTimeout):
            robot.wait_ack(s2)
        cell.restore(drop)
        with pytest.raises(DeviceTimeout):
            robot.wait_ack(s2, timeout_s=0.05)  # asked again: still one loss
        delay = cell.inject("delay", "robot", duration_s=5.0, delay_s=0.3)
        s3 = robot.send(2000.0, 10.5)
        time.sleep(0.1)
        cell.restore(delay)
        assert wait_until(lambda: robot.stats.late == 1, timeout_s=2.0)
        s4 = robot.send(5000.0, 10.5)  # above rpm_max
        assert _refused(robot, s4) == "RANGE"
        s5 = robot.retract(0.0, 20.0)
        robot.wait_ack(s5)
        time.sleep(0.25)  # heartbeats both ways: they have no outcome
        out = robot.ack_outcomes()
        assert [(o.seq, o.kind) for o in out] == [
            (s1, "ok"),
            (s2, "lost"),
            (s3, "lost"),
            (s3, "late"),
            (s4, "refused"),
            (s5, "ok"),
        ]
        ok1, lost2, lost3, late3, nak4, ok5 = out
        timeout = robot.config.ack_timeout_s
        assert 0.0 < ok1.latency_s < timeout and ok1.code == "" and 0.0 < ok5.latency_s < timeout
        assert math.isnan(lost2.latency_s) and math.isnan(lost3.latency_s)
        assert late3.t_s - lost3.t_s == pytest.approx(late3.latency_s - timeout, abs=1e-6)
        assert 0.3 < late3.latency_s < 0.3 + SLACK_S + 0.1
        assert nak4.code == "RANGE" and nak4.latency_s < timeout
        assert all(a.t_s <= b.t_s for a, b in zip(out, out[1:], strict=False))
        assert robot.stats.lost == 2 and robot.stats.late == 1 and robot.stats.refused == 1
        assert robot.ack_outcomes() == []  # each fate is reported once


# ----------------------------------------------------------------------------- the robot's own safe stop

FAST = {"retract_rate_mm_s": 50.0, "spindle_stop_rate_rpm_s": 20000.0}


def test_watchdog_runs_the_programs_own_safe_stop(make_cell):
    opts = VirtualOptions(approach_s=0.0, traverse_s=20.0, robot_watchdog_s=0.3, **FAST)
    cell = make_cell(options=opts)
    port = serial.Serial(cell.endpoints["robot"], 115200, timeout=0.02)
    dec = LineDecoder(parse_robot_frame)

    def read_for(seconds: float) -> list:
        out, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            out += dec.feed(port.read(256))
        return out

    try:
        # the host has never been heard: link 0, but no safe stop (nothing to stop it for)
        hb = [f for f in read_for(0.6) if isinstance(f, RobotState)]
        assert not hb[-1].link and hb[-1].phase == "TRAVERSE" and cell.robot.program_stop is None
        tau_cmd = cell.now_s()
        port.write(encode_command(1, 2000.0, 10.5))  # heard once, then silent
        frames = read_for(1.2)
        states = [f for f in frames if isinstance(f, RobotState)]
        assert states[0].kind == "ACK" and states[0].seq == 1 and states[0].phase == "TRAVERSE"
        phases = [s.phase for s in states]
        assert "RETRACT" in phases and phases[-1] == "IDLE"
        assert all(not s.link for s in states if s.phase != "TRAVERSE")
        assert (states[-1].rpm, states[-1].z_mm) == (0.0, 0.0)
        rob = cell.robot
        tau_stop, why = rob.program_stop
        assert why == "watchdog" and 0.3 <= tau_stop - tau_cmd <= 0.3 + TICK_S + SLACK_S
        assert 10.5 / 50.0 <= rob.retracted_at - tau_stop <= 10.5 / 50.0 + TICK_S + 1e-6
        # then the spindle: its ramp starts at the tick the retract is done (2000 rpm in 0.1 s)
        assert rob.spindle_stopped_at - rob.retracted_at == pytest.approx(2000.0 / 20000.0, abs=1e-6)
        assert rob.exit_log == []  # the program's own, not the host's
        # the host comes back: link 1, the program stays in its exit
        port.write(encode_command(2, 2000.0, 10.5))
        frames = read_for(0.25)  # (one heartbeat, within the 0.3 s watchdog)
        assert RobotNak(2, "PHASE") in frames
        hb = [f for f in frames if isinstance(f, RobotState)]
        assert hb and all(f.link and f.phase == "IDLE" for f in hb)
    finally:
        port.close()


def test_watchdog_finishes_a_stop_the_host_began(make_cell, wait_until):
    """The host ramps the spindle down (SPN to 1700 rpm) and falls silent: the robot retracts and stops."""
    opts = VirtualOptions(approach_s=0.0, traverse_s=20.0, robot_watchdog_s=0.3, **FAST)
    cell = make_cell(options=opts)
    port = serial.Serial(cell.endpoints["robot"], 115200, timeout=0.02)
    try:
        port.write(encode_spindle(1, 1700.0, 1000.0))  # heard once, then silent
        assert wait_until(lambda: cell.robot.spindle_stopped_at is not None, 3.0)
        rob = cell.robot
        assert rob.program_stop is not None and rob.program_stop[1] == "watchdog"
        assert rob.retracted_at is not None and rob.retracted_at <= rob.spindle_stopped_at
        assert [k for _, k, _ in rob.exit_log] == ["SPN"]  # the host's only request
    finally:
        port.close()


def test_end_of_traverse_runs_the_programs_own_safe_stop(make_cell, wait_until):
    cell = make_cell(options=VirtualOptions(approach_s=0.0, traverse_s=0.6, **FAST))
    cfg = cell.cell_config()
    with SerialRobotLink(cfg.robot) as robot, ModbusSpindleDrive(cfg.spindle) as drive:
        phases = []

        def idle() -> bool:
            try:
                phases.append(robot.state().phase)
            except DeviceTimeout:  # no heartbeat yet
                return False
            return phases[-1] == "IDLE"

        assert wait_until(idle, timeout_s=3.0, step_s=0.02)
        order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
        assert order == ["TRAVERSE", "RETRACT", "IDLE"]
        rob = cell.robot
        tau_stop, why = rob.program_stop
        assert why == "end of traverse" and tau_stop == pytest.approx(0.6)
        assert 10.5 / 50.0 <= rob.retracted_at - tau_stop <= 10.5 / 50.0 + TICK_S + 1e-6
        assert rob.retracted_at < rob.spindle_stopped_at
        st = robot.state()
        assert (st.rpm_applied, st.z_applied_mm) == (0.0, 0.0) and st.host_link_ok
        r = drive.read()  # after the plant stopped advancing, the drive still reads the robot
        assert r.speed_rpm == 0.0 and not r.running
        assert _refused(robot, robot.send(2000.0, 10.5)) == "PHASE"


def test_a_deaf_or_hung_up_robot_stops_the_cell_by_its_watchdog(make_cell, wait_until):
    opts = VirtualOptions(approach_s=0.0, traverse_s=20.0, robot_watchdog_s=0.3, **FAST)
    cell = make_cell(options=opts)
    with SerialRobotLink(cell.cell_config().robot) as robot:
        robot.command(2000.0, 10.5)
        cell.inject("deaf", "robot")  # the robot's frames still come: no LinkLost on the host
        assert wait_until(lambda: robot.state().phase == "IDLE", timeout_s=2.0)
        assert not robot.state().host_link_ok and cell.robot.program_stop[1] == "watchdog"
    cell2 = make_cell(options=opts)
    with SerialRobotLink(cell2.cell_config().robot) as robot:
        robot.command(2000.0, 10.5)
        cell2.robot_port.close()  # the cable is pulled at the robot
        assert wait_until(lambda: cell2.robot.spindle_stopped_at is not None, timeout_s=2.0)
        assert cell2.robot.retracted_at < cell2.robot.spindle_stopped_at
        assert wait_until(lambda: _raises_link_lost(robot), timeout_s=2.0)
        cell2.check()  # the emulated program survived its port


def _raises_link_lost(robot) -> bool:
    try:
        robot.send(2000.0, 10.5)
    except LinkLost:
        return True
    return False


# ----------------------------------------------------------------------------- stall and slip


def test_stalled_robot_acknowledges_but_applies_nothing(make_cell, wait_until):
    cell = make_cell()
    cfg = cell.cell_config()
    with SerialRobotLink(cfg.robot) as robot, ModbusSpindleDrive(cfg.spindle) as drive:
        for _ in range(3):
            robot.send(2100.0, 10.6)
            time.sleep(0.05)
        last = robot.command(2100.0, 10.6).seq
        time.sleep(0.25)  # applied at the next tick; nothing in flight
        stall = cell.inject("stall", "robot")
        acks = []
        for _ in range(8):
            acks.append(robot.command(2300.0, 11.0))  # acknowledged ...
            time.sleep(0.05)
        time.sleep(0.15)
        acks.append(robot.state())
        assert {(a.rpm_applied, a.z_applied_mm, a.applied_seq) for a in acks} == {(2100.0, 10.6, last)}
        assert drive.read().speed_rpm == 2100.0  # ... but not applied
        assert cell.robot.received[-1][1:] == (2300.0, 11.0)
        cell.restore(stall)
        for _ in range(3):
            robot.command(2300.0, 11.0)
            time.sleep(0.05)
        assert wait_until(lambda: robot.command(2300.0, 11.0).rpm_applied == 2300.0, timeout_s=1.0)
        cell.inject("stall", "robot")
        robot.wait_ack(robot.retract(5.0, 50.0), 1.0)  # the safe stop still works
        assert wait_until(lambda: robot.state().z_applied_mm == 5.0, timeout_s=1.0)


def test_slipping_spindle_reads_below_the_applied_speed(make_cell):
    cell = make_cell()
    with ModbusSpindleDrive(cell.cell_config().spindle) as drive:
        assert drive.read().speed_rpm == 2000.0
        slip = cell.inject("slip", "spindle")
        r = drive.read()
        assert r.speed_rpm == 1700.0 and r.running  # default 300 rpm
        cell.restore(slip)
        cell.inject("slip", "spindle", value=450.0)
        assert drive.read().speed_rpm == 1550.0
    assert cell.applied()[0] == 2000.0  # the robot applies what it did


def test_exit_fault_kinds_parse_and_are_described():
    assert parse_fault("stall:robot@2+1").duration_s == 1.0
    assert parse_fault("slip:spindle@3,value=250").value == 250.0
    assert parse_fault("deaf:robot@1.2").start_s == 1.2
    text = describe_faults()
    assert "stall: robot" in text and "slip: spindle" in text and "deaf: robot" in text
    with pytest.raises(ValueError, match="robot"):
        parse_fault("stall:spindle")
