"""Spindle drive driver against the virtual drive: a real pymodbus server on 127.0.0.1."""

from __future__ import annotations

import dataclasses
import socket

import pytest

from fswmpc.drivers.interfaces import DeviceTimeout, LinkLost, ModbusExceptionReply
from fswmpc.drivers.spindle import ModbusSpindleDrive


def test_reads_speed_torque_and_status_over_tcp(make_cell):
    cell = make_cell()
    with ModbusSpindleDrive(cell.cell_config().spindle) as drive:
        r = drive.read()
    o = cell.options
    F = cell.sim.op.F_N
    emulated = o.idle_torque_Nm + 2 / 3 * o.friction_coeff * F * o.shoulder_radius_mm * 1e-3
    assert r.torque_Nm == pytest.approx(emulated, abs=0.02)
    assert r.speed_rpm == cell.sim.op.rpm
    assert r.ready and r.running and not r.tripped and r.trip_code == 0


def test_int32_little_endian_holding_register_map(make_cell):
    """The virtual drive serves whatever map the cell file gives; the driver decodes it."""
    from fswmpc.drivers.config import RegisterSpec, load_cell_config

    base = load_cell_config()
    regs = dict(base.spindle.registers)
    regs["speed"] = RegisterSpec(table="holding", address=10, type="int32", word_order="little", scale=0.1)
    regs["torque"] = RegisterSpec(table="holding", address=20, type="int32", scale=0.001)
    cfg = dataclasses.replace(base, spindle=dataclasses.replace(base.spindle, registers=regs))
    cell = make_cell(config=cfg)
    with ModbusSpindleDrive(cell.cell_config().spindle) as drive:
        r = drive.read()
        assert drive._blocks == [("input", 2, 2), ("holding", 10, 12)]
    assert r.speed_rpm == pytest.approx(2000.0) and r.torque_Nm == pytest.approx(10.2, abs=0.01)


def test_modbus_exception_reply_is_typed(make_cell):
    cell = make_cell()
    with ModbusSpindleDrive(cell.cell_config().spindle) as drive:
        cell.inject("modbus_exception", "spindle", count=1, code=6)
        with pytest.raises(ModbusExceptionReply) as info:
            drive.read()
        assert info.value.exception_code == 6 and info.value.function_code == 4
        assert "busy" in str(info.value)
        assert drive.read().running  # the next request is answered again


def test_no_reply_is_a_timeout_and_the_link_recovers(make_cell):
    cell = make_cell()
    with ModbusSpindleDrive(cell.cell_config().spindle) as drive:
        fault = cell.inject("modbus_timeout", "spindle")
        with pytest.raises(DeviceTimeout):
            drive.read()
        cell.restore(fault)
        assert drive.read().running
        cut = cell.inject("cut", "spindle")
        with pytest.raises(DeviceTimeout):
            drive.read()
        cell.restore(cut)
        assert drive.read().running and drive.timeouts == 2


def test_trip_and_frozen_torque_are_reported(make_cell):
    cell = make_cell()
    with ModbusSpindleDrive(cell.cell_config().spindle) as drive:
        trip = cell.inject("trip", "spindle", code=17)
        r = drive.read()
        assert r.tripped and not r.ready and r.trip_code == 17
        cell.restore(trip)
        cell.inject("freeze", "torque", value=3.5)
        assert drive.read().torque_Nm == pytest.approx(3.5)


def test_server_gone_is_link_lost(make_cell):
    cell = make_cell()
    cfg = cell.cell_config().spindle
    drive = ModbusSpindleDrive(cfg)
    drive.open()
    try:
        drive.read()
        cell.stop()
        with pytest.raises(LinkLost):
            drive.read()
        with pytest.raises(LinkLost):  # the next read tries once to connect, and says so
            drive.read()
        assert drive.link_losses == 2
    finally:
        drive.close()
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()[1]
    with pytest.raises(LinkLost, match="cannot connect"):
        ModbusSpindleDrive(dataclasses.replace(cfg, tcp_port=free)).open()


def test_rtu_over_a_pseudo_terminal(make_cell):
    cell = make_cell(spindle_rtu=True)
    cfg = cell.cell_config(rtu=True).spindle
    assert cfg.transport == "rtu" and cfg.serial_port == cell.endpoints["spindle_rtu"]
    with ModbusSpindleDrive(cfg) as drive:
        assert drive.read().torque_Nm == pytest.approx(10.2, abs=0.02)
        cell.inject("modbus_exception", "spindle", count=1, code=4)
        with pytest.raises(ModbusExceptionReply, match="server device failure"):
            drive.read()
