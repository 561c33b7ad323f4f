"""Cell configuration file, register map coding and the fault SPEC grammar."""

from __future__ import annotations

import copy
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fswmpc.drivers.config import (
    DEFAULT_REGISTERS,
    RegisterSpec,
    cell_config_from_dict,
    default_cell_path,
    load_cell_config,
)
from fswmpc.drivers.spindle import decode_register
from fswmpc.drivers.virtual.faults import Fault, parse_fault, parse_faults
from fswmpc.drivers.virtual.spindle import encode_register
from fswmpc.schema import ConfigError, load_toml


def test_shipped_cell_file_is_complete_and_valid():
    cfg = load_cell_config()
    assert cfg.source == str(default_cell_path())
    raw = load_toml(default_cell_path())
    # the shipped file spells out every register (an integrator edits it, nothing hidden)
    assert set(raw["spindle"]["registers"]) == set(DEFAULT_REGISTERS)
    assert cfg.force.rate_hz == 2500.0 and cfg.thermocouples.rate_hz == 333.0
    assert cfg.force.axial_index == 2
    moved = cfg.with_endpoints(robot="/dev/pts/9", spindle=("127.0.0.1", 1502))
    assert moved.robot.port == "/dev/pts/9" and moved.spindle.tcp_port == 1502
    assert moved.force == cfg.force


@pytest.mark.parametrize(
    "data,where,words",
    [
        ({"robot": {"parity": "X"}}, "[robot] parity", "one of"),
        ({"robot": {"baudrate": 0}}, "[robot] baudrate", "> 0"),
        ({"robot": {"speed": 1}}, "[robot] speed", "unknown key"),
        ({"plc": {}}, "[plc]", "unknown section"),
        ({"spindle": {"transport": "udp"}}, "[spindle] transport", "'tcp'"),
        (
            {"spindle": {"registers": {"power": {}}}},
            "[spindle.registers.power]",
            "unknown register",
        ),
        (
            {"spindle": {"registers": {"torque": {"type": "float"}}}},
            "[spindle.registers.torque] type",
            "int16",
        ),
        (
            {"spindle": {"registers": {"torque": {"scale": 0.0}}}},
            "[spindle.registers.torque] scale",
            "zero",
        ),
        ({"spindle": {"status_bits": {"tripped": 40}}}, "[spindle.status_bits] tripped", "<= 31"),
        ({"force": {"N_per_V": [1.0, 2.0]}}, "[force] N_per_V", "3 values"),
        ({"force": {"N_per_V": [1.0, 0.0, 2.0]}}, "[force] N_per_V", "y sensitivity"),
        ({"force": {"offset_V": [0.0, 0.0, 12.0]}}, "[force] offset_V", "full_scale_V"),
        ({"force": {"axial_axis": "w"}}, "[force] axial_axis", "'z'"),
        (
            {"thermocouples": {"stale_after_s": 0.5}},
            "[thermocouples] stale_after_s",
            "link_timeout_s",
        ),
    ],
)
def test_bad_cell_values_name_the_field(data, where, words):
    with pytest.raises(ConfigError) as info:
        cell_config_from_dict(_shipped_with(data), "cell.toml")
    assert info.value.source == "cell.toml"
    assert info.value.where == where
    assert words in info.value.problem


def _shipped_with(changes: dict, base: dict | None = None) -> dict:
    """The shipped cell file with ``changes`` merged in table by table; a value None deletes the key."""
    out = copy.deepcopy(load_toml(default_cell_path()) if base is None else base)
    for key, value in changes.items():
        if value is None:
            out.pop(key, None)
        elif isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _shipped_with(value, out[key])
        else:
            out[key] = value
    return out


def _regs(**changes) -> dict:
    return {"spindle": {"registers": changes}}


@pytest.mark.parametrize(
    "changes,where,words",
    [
        # an ACK timeout must be shorter than the link timeout
        ({"robot": {"ack_timeout_s": 1.0}}, "[robot] ack_timeout_s", "not shorter than link_timeout_s"),
        ({"robot": {"ack_timeout_s": 1.5, "link_timeout_s": 1.2}}, "[robot] ack_timeout_s", "< 1.2 s"),
        # upper bounds of timeouts and rates
        ({"spindle": {"timeout_s": 5.5}}, "[spindle] timeout_s", "<= 5"),
        ({"robot": {"link_timeout_s": 60.0}}, "[robot] link_timeout_s", "<= 10"),
        ({"robot": {"baudrate": 10**12}}, "[robot] baudrate", "<= 1.2e+07"),
        ({"force": {"rate_hz": 1e9}}, "[force] rate_hz", "<= 20000"),
        ({"thermocouples": {"buffer_s": 600.0}}, "[thermocouples] buffer_s", "<= 60"),
        # every register spelled out, nothing filled in from the placeholder map
        (_regs(status=None), "[spindle.registers.status]", "missing required register"),
        (_regs(trip_code=None), "[spindle.registers.trip_code]", "missing required register"),
        ({"spindle": {"registers": None}}, "[spindle.registers.speed]", "missing required register"),
        ({"spindle": None}, "[spindle.registers.speed]", "missing required register"),
        (_regs(speed={"address": None}), "[spindle.registers.speed] address", "missing required key"),
        (_regs(torque={"scale": None}), "[spindle.registers.torque] scale", "missing required key"),
        (_regs(status={"type": None}), "[spindle.registers.status] type", "missing required key"),
        (_regs(status={"scale": 0.1}), "[spindle.registers.status] scale", "not scaled"),
        # overlapping registers in one table (32-bit registers take two words)
        (_regs(torque={"address": 0}), "[spindle.registers.torque] address", "overlaps [spindle.registers.speed]"),
        (_regs(speed={"type": "int32"}), "[spindle.registers.torque] address", "two registers"),
        (
            _regs(trip_code={"address": 1, "table": "holding"}, torque={"type": "uint32", "address": 2}),
            "[spindle.registers.status] address",
            "overlaps [spindle.registers.torque]",
        ),
        (_regs(speed={"type": "uint32", "address": 65535}), "[spindle.registers.speed] address", "past 65535"),
        # status bits: each its own, inside the status word
        ({"spindle": {"status_bits": {"tripped": 0}}}, "[spindle.status_bits] tripped", "already the 'ready' bit"),
        ({"spindle": {"status_bits": {"running": 0}}}, "[spindle.status_bits] running", "already the 'ready' bit"),
        ({"spindle": {"status_bits": {"tripped": 20}}}, "[spindle.status_bits] tripped", "16-bit status register"),
        ({"spindle": 5}, "[spindle]", "expected a table"),
    ],
)
def test_cell_cross_checks(changes, where, words):
    with pytest.raises(ConfigError) as info:
        cell_config_from_dict(_shipped_with(changes), "cell.toml")
    assert info.value.where == where, str(info.value)
    assert words in info.value.problem, str(info.value)


def test_cell_registers_that_do_not_overlap_are_accepted():
    # another table may reuse an address; a 32-bit register whose next word is free is fine
    regs = _regs(speed={"type": "int32", "address": 10, "table": "holding"}, torque={"address": 0})
    cfg = cell_config_from_dict(_shipped_with(regs), "cell.toml")
    assert cfg.spindle.registers["speed"].n_registers == 2
    # a 32-bit status word has bits up to 31
    bits32 = {"spindle": {"registers": {"status": {"type": "uint32", "address": 4}}, "status_bits": {"tripped": 31}}}
    assert cell_config_from_dict(_shipped_with(bits32), "cell.toml").spindle.status_bits.tripped == 31


def test_shipped_cell_file_keeps_within_the_new_bounds():
    cfg = load_cell_config()
    assert cfg.robot.ack_timeout_s < cfg.robot.link_timeout_s
    assert cfg.spindle.timeout_s <= 5.0


def test_missing_cell_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_cell_config(tmp_path / "nope.toml")


specs = st.builds(
    RegisterSpec,
    table=st.sampled_from(["input", "holding"]),
    address=st.integers(0, 100),
    type=st.sampled_from(["int16", "uint16", "int32", "uint32"]),
    word_order=st.sampled_from(["big", "little"]),
    scale=st.sampled_from([1.0, 0.1, 0.01, 2.0]),
)


@given(specs, st.floats(-1e6, 1e6))
def test_register_coding_round_trip(spec, value):
    words = encode_register(spec, value)
    assert len(words) == spec.n_registers and all(0 <= w <= 0xFFFF for w in words)
    bits = 32 if spec.type.endswith("32") else 16
    lo = -(2 ** (bits - 1)) if spec.type.startswith("int") else 0
    hi = 2 ** (bits - 1) - 1 if spec.type.startswith("int") else 2**bits - 1
    expected = min(max(round(value / spec.scale), lo), hi) * spec.scale  # saturates like a drive
    assert decode_register(spec, words) == pytest.approx(expected)


def test_fault_spec_grammar():
    faults = parse_faults("drop:force@2+0.5; tc_open:probe@3 ;modbus_exception:spindle@1,n=3,code=6")
    assert faults == [
        Fault("drop", "force", 2.0, 0.5),
        Fault("tc_open", "probe", 3.0),
        Fault("modbus_exception", "spindle", 1.0, count=3, code=6),
    ]
    assert parse_fault("delay:robot+2,delay=0.3") == Fault("delay", "robot", 0.0, 2.0, delay_s=0.3)
    spike = parse_fault("spike:force@1,value=15000")
    assert spike.duration_s == 0.004 and spike.value == 15000.0
    assert parse_fault("freeze:probe").duration_s == math.inf
    assert parse_faults("") == [] and parse_faults(None) == []


@pytest.mark.parametrize(
    "spec,words",
    [
        ("explode:force", "unknown fault kind"),
        ("tc_open:force", "applies to probe, shoulder"),
        ("drop", "expected KIND:TARGET"),
        ("drop:force@x", "not a number"),
        ("drop:force,n=1.5", "integer"),
        ("drop:force,speed=3", "unknown key"),
        ("drop:force+0", "duration > 0"),
        ("modbus_exception:spindle,code=9", "not a Modbus exception code"),
    ],
)
def test_bad_fault_specs(spec, words):
    with pytest.raises(ValueError, match=words):
        parse_faults(spec)
