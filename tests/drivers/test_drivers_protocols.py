"""Frame parsers and encoders: round trips, corrupt frames, resynchronisation (property-based)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fswmpc.drivers.force_protocol import (
    FORCE_FRAME_LEN,
    decode_force_frame,
    encode_force_frame,
    force_stream_decoder,
)
from fswmpc.drivers.framing import crc16
from fswmpc.drivers.interfaces import WELD_PHASES, MalformedFrame
from fswmpc.drivers.robot_protocol import (
    MAX_LINE,
    NAK_CODES,
    HostCommand,
    HostHeartbeat,
    HostRetract,
    HostSpindle,
    LineDecoder,
    RobotNak,
    RobotState,
    encode_command,
    encode_host_heartbeat,
    encode_nak,
    encode_retract,
    encode_spindle,
    encode_state,
    parse_host_frame,
    parse_robot_frame,
)
from fswmpc.drivers.thermocouple_protocol import (
    TC_FRAME_LEN,
    decode_tc_frame,
    encode_tc_frame,
    tc_stream_decoder,
)

seqs = st.integers(0, 65535)
rpms = st.floats(0, 99999, allow_nan=False).map(lambda v: round(v, 1))
zs = st.floats(-999, 999, allow_nan=False).map(lambda v: round(v, 3))
retract_rates = st.floats(-999, 999, allow_nan=False).map(lambda v: round(v, 2))
spindle_rates = st.floats(-99999, 99999, allow_nan=False).map(lambda v: round(v, 1))
states = st.builds(
    RobotState,
    kind=st.sampled_from(["ACK", "HB"]),
    seq=seqs,
    applied_seq=seqs,
    rpm=rpms,
    z_mm=zs,
    phase=st.sampled_from(WELD_PHASES),
    position_mm=st.floats(0, 99999, allow_nan=False).map(lambda v: round(v, 1)),
    link=st.booleans(),
)
host_frames = st.one_of(
    st.builds(encode_command, seqs, rpms, zs),
    st.builds(encode_host_heartbeat, seqs),
    st.builds(encode_retract, seqs, zs, retract_rates),
    st.builds(encode_spindle, seqs, rpms, spindle_rates),
)
robot_frames = st.one_of(states.map(encode_state), st.builds(encode_nak, seqs, st.sampled_from(NAK_CODES)))
tc_frames = st.builds(
    encode_tc_frame,
    st.integers(0, 65535),
    st.floats(-200, 1300),
    st.floats(-200, 1300),
    st.floats(0, 6.28),
    st.booleans(),
    st.booleans(),
)
force_frames = st.builds(
    encode_force_frame,
    st.integers(0, 65535),
    st.tuples(*[st.integers(-32768, 32767)] * 3),
    st.integers(0, 7),
)
PARSERS = {
    "host": (parse_host_frame, host_frames),
    "robot": (parse_robot_frame, robot_frames),
    "tc": (decode_tc_frame, tc_frames),
    "force": (decode_force_frame, force_frames),
}


def test_crc16_check_value():
    assert crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE catalogue check value


# ----------------------------------------------------------------------------- round trips


@given(seqs, rpms, zs)
def test_command_round_trip(seq, rpm, z):
    assert parse_host_frame(encode_command(seq, rpm, z)) == HostCommand(seq, rpm, z)


@given(seqs, zs, retract_rates)
def test_retract_round_trip(seq, z, rate):
    assert parse_host_frame(encode_retract(seq, z, rate)) == HostRetract(seq, z, rate)


@given(seqs, rpms, spindle_rates)
def test_spindle_round_trip(seq, rpm, rate):
    assert parse_host_frame(encode_spindle(seq, rpm, rate)) == HostSpindle(seq, rpm, rate)


def test_safe_stop_frames_on_the_wire():
    assert encode_retract(57, 0.0, 5.0) == b"$RET,57,0.000,5.00*D726\r\n"
    assert encode_spindle(71, 0.0, 1000.0) == b"$SPN,71,0.0,1000.0*024C\r\n"
    assert encode_spindle(3, -0.0, 0.0) == b"$SPN,3,0.0,0.0*7533\r\n"  # no "-0.0"
    # the safe stop carries recipe values: sent exactly (3 and 2, 1 and 1 decimals) or not at all
    for value_error in (
        lambda: encode_retract(3, 2.3456, 12.35),
        lambda: encode_retract(3, 2.346, 12.345),
        lambda: encode_retract(3, 10.49, 0.004),  # would go out as a rate of 0.00
        lambda: encode_spindle(3, -0.01, 1000.0),
        lambda: encode_spindle(3, 0.0, 0.01),  # would go out as a rate of 0.0
    ):
        with pytest.raises(ValueError, match="cannot be sent exactly"):
            value_error()


@given(states)
def test_robot_state_round_trip(state):
    assert parse_robot_frame(encode_state(state)) == state


@given(seqs, st.sampled_from(NAK_CODES))
def test_nak_round_trip(seq, code):
    assert parse_robot_frame(encode_nak(seq, code)) == RobotNak(seq, code)


@given(st.integers(0, 65535), st.floats(-3000, 3000), st.floats(-3000, 3000), st.floats(0, 6.28))
def test_tc_round_trip(counter, shoulder, probe, angle):
    f = decode_tc_frame(encode_tc_frame(counter, shoulder, probe, angle))
    assert f.counter == counter
    assert abs(f.shoulder_degC - shoulder) <= 0.05 + 1e-9
    assert abs(f.probe_degC - probe) <= 0.05 + 1e-9
    assert abs((f.angle_rad - angle + math.pi) % (2 * math.pi) - math.pi) <= 2 * math.pi / 256


def test_tc_open_channel_has_no_value():
    f = decode_tc_frame(encode_tc_frame(7, 500.0, 520.0, 1.0, probe_open=True))
    assert f.probe_open and math.isnan(f.probe_degC)
    assert not f.shoulder_open and f.shoulder_degC == pytest.approx(500.0)


@given(st.integers(0, 65535), st.tuples(*[st.integers(-32768, 32767)] * 3), st.integers(0, 7))
def test_force_round_trip(counter, counts, status):
    f = decode_force_frame(encode_force_frame(counter, counts, status))
    assert (f.counter, f.counts, f.status) == (counter, counts, status)


# ----------------------------------------------------------------------------- robustness


@pytest.mark.parametrize("kind", PARSERS)
@given(data=st.binary(max_size=120))
def test_arbitrary_bytes_raise_only_malformed_frame(kind, data):
    parse, _ = PARSERS[kind]
    try:
        parse(data)
    except MalformedFrame:
        pass


@pytest.mark.parametrize("kind", PARSERS)
@given(data=st.data())
def test_any_single_corrupted_byte_is_rejected(kind, data):
    parse, frames = PARSERS[kind]
    frame = bytearray(data.draw(frames))
    i = data.draw(st.integers(0, len(frame) - 1))
    frame[i] ^= data.draw(st.integers(1, 255))
    with pytest.raises(MalformedFrame):
        parse(bytes(frame))


STREAMS = {
    "host": (lambda: LineDecoder(parse_host_frame), host_frames),
    "robot": (lambda: LineDecoder(parse_robot_frame), robot_frames),
    "tc": (tc_stream_decoder, tc_frames),
    "force": (force_stream_decoder, force_frames),
}


@pytest.mark.parametrize("kind", STREAMS)
@given(data=st.data())
@settings(max_examples=60)
def test_stream_resynchronises_and_never_accepts_a_corrupted_frame(kind, data):
    make, frames = STREAMS[kind]
    parse = PARSERS[kind][0]
    before = data.draw(st.lists(frames, max_size=3))
    after = data.draw(st.lists(frames, min_size=1, max_size=3))
    bad = bytearray(data.draw(frames))
    i = data.draw(st.integers(0, len(bad) - 1))
    bad[i] ^= data.draw(st.integers(1, 255))
    garbage = data.draw(st.binary(max_size=40))
    stream = garbage + b"".join(before) + bytes(bad) + b"".join(after)
    decoder = make()
    cut = data.draw(st.integers(0, len(stream)))  # arbitrary chunking
    out = decoder.feed(stream[:cut]) + decoder.feed(stream[cut:])
    expected = [parse(f) for f in before + after]
    # every clean frame after the corrupted one is recovered, and nothing else is accepted
    # beyond what the leading garbage could itself contain
    assert out[len(out) - len(after) :] == expected[len(before) :]
    assert all(f in expected for f in out[len(out) - len(expected) :])
    assert len(out) <= len(expected) + len(garbage) // 12


@pytest.mark.parametrize("kind", STREAMS)
@given(data=st.binary(max_size=400), chunks=st.lists(st.integers(1, 50), max_size=10))
def test_stream_decoder_never_raises(kind, data, chunks):
    decoder = STREAMS[kind][0]()
    pos = 0
    for n in chunks + [len(data)]:
        decoder.feed(data[pos : pos + n])
        pos += n


# ----------------------------------------------------------------------------- table-driven

GOOD_CMD = encode_command(12, 2000.0, 10.5)
GOOD_RET = encode_retract(13, 0.0, 5.0)
GOOD_SPN = encode_spindle(14, 0.0, 1000.0)
GOOD_ACK = encode_state(RobotState("ACK", 12, 11, 2000.0, 10.5, "TRAVERSE", 12.5, True))
GOOD_TC = encode_tc_frame(3, 525.0, 550.0, 1.0)
GOOD_FORCE = encode_force_frame(3, (100, -200, 4000), 0)


def _swap_crc(frame: bytes) -> bytes:
    star = frame.index(b"*")
    return frame[: star + 1] + b"0000\r\n"


def _sealed(body: bytes) -> bytes:
    """A frame with a correct CRC around any body (so only the grammar can reject it)."""
    return b"$" + body + b"*" + f"{crc16(body):04X}".encode() + b"\r\n"


CORRUPT_ROBOT = [
    ("empty", b"", parse_host_frame),
    ("no terminator", GOOD_CMD[:-2], parse_host_frame),
    ("LF only", GOOD_CMD[:-2] + b"\n", parse_host_frame),
    (
        "lower-case CRC",
        GOOD_CMD.replace(GOOD_CMD[-6:-2], GOOD_CMD[-6:-2].lower()),
        parse_host_frame,
    ),
    ("wrong CRC", _swap_crc(GOOD_CMD), parse_host_frame),
    ("missing field", encode_host_heartbeat(3).replace(b"HB,3", b"CMD,3"), parse_host_frame),
    ("robot frame sent to robot", GOOD_ACK, parse_host_frame),
    ("host frame sent to host", GOOD_CMD, parse_robot_frame),
    (
        "seq out of range",
        b"$HB,70000*" + f"{crc16(b'HB,70000'):04X}".encode() + b"\r\n",
        parse_host_frame,
    ),
    (
        "unknown phase",
        b"$ACK,1,1,1.0,1.000,WELD,1.0,1*" + f"{crc16(b'ACK,1,1,1.0,1.000,WELD,1.0,1'):04X}".encode() + b"\r\n",
        parse_robot_frame,
    ),
    ("too long", b"$HB," + b"1" * MAX_LINE + b"*0000\r\n", parse_host_frame),
    ("not bytes", "CMD,1,1,1", parse_host_frame),
    ("RET wrong CRC", _swap_crc(GOOD_RET), parse_host_frame),
    ("SPN wrong CRC", _swap_crc(GOOD_SPN), parse_host_frame),
    ("RET no terminator", GOOD_RET[:-2], parse_host_frame),
    ("RET lower-case CRC", GOOD_RET.replace(GOOD_RET[-6:-2], GOOD_RET[-6:-2].lower()), parse_host_frame),
    ("RET missing rate", _sealed(b"RET,13,0.000"), parse_host_frame),
    ("RET extra field", _sealed(b"RET,13,0.000,5.00,1"), parse_host_frame),
    ("SPN missing rate", _sealed(b"SPN,14,0.0"), parse_host_frame),
    ("SPN word for a number", _sealed(b"SPN,14,STOP,1000.0"), parse_host_frame),
    ("RET five decimals", _sealed(b"RET,13,0.00000,5.00"), parse_host_frame),
    ("RET empty field", _sealed(b"RET,13,,5.00"), parse_host_frame),
    ("SPN seq out of range", _sealed(b"SPN,65536,0.0,1000.0"), parse_host_frame),
    ("SPN seq leading zero", _sealed(b"SPN,014,0.0,1000.0"), parse_host_frame),
    ("lower-case type", _sealed(b"ret,13,0.000,5.00"), parse_host_frame),
    ("RET with a space", _sealed(b"RET,13, 0.000,5.00"), parse_host_frame),
    ("RET sent to host", GOOD_RET, parse_robot_frame),
    ("SPN sent to host", GOOD_SPN, parse_robot_frame),
]


@pytest.mark.parametrize("name,frame,parse", CORRUPT_ROBOT, ids=[c[0] for c in CORRUPT_ROBOT])
def test_corrupt_robot_frames(name, frame, parse):
    with pytest.raises(MalformedFrame):
        parse(frame)


CORRUPT_BINARY = [
    ("tc short", GOOD_TC[:-1], decode_tc_frame),
    ("tc long", GOOD_TC + b"\x00", decode_tc_frame),
    ("tc bad sync", b"\x00" + GOOD_TC[1:], decode_tc_frame),
    ("tc crc", GOOD_TC[:-1] + bytes([GOOD_TC[-1] ^ 1]), decode_tc_frame),
    ("tc force frame", GOOD_FORCE[:TC_FRAME_LEN], decode_tc_frame),
    ("force short", GOOD_FORCE[:-1], decode_force_frame),
    ("force bad sync", GOOD_FORCE[:1] + b"\x00" + GOOD_FORCE[2:], decode_force_frame),
    ("force crc", GOOD_FORCE[:-2] + b"\x00\x00", decode_force_frame),
    ("force tc frame", GOOD_TC + b"\x00", decode_force_frame),
]


@pytest.mark.parametrize("name,frame,parse", CORRUPT_BINARY, ids=[c[0] for c in CORRUPT_BINARY])
def test_corrupt_binary_frames(name, frame, parse):
    with pytest.raises(MalformedFrame):
        parse(frame)


def test_tc_open_marker_without_flag_is_malformed():
    from fswmpc.drivers.framing import seal

    body = bytearray(GOOD_TC[:-2])
    body[6:8] = b"\x7f\xff"  # probe field = open marker, flag clear
    with pytest.raises(MalformedFrame, match="open marker"):
        decode_tc_frame(seal(bytes(body)))


def test_decoders_count_what_they_skip():
    d = tc_stream_decoder()
    bad = bytearray(GOOD_TC)
    bad[5] ^= 0x10
    assert d.feed(b"junk" + bytes(bad) + GOOD_TC) == [decode_tc_frame(GOOD_TC)]
    assert d.counts.frames == 1 and d.counts.bad_frames >= 1 and d.counts.garbage_bytes >= 4 + TC_FRAME_LEN
    f = force_stream_decoder()
    assert f.feed(GOOD_FORCE[:5]) == [] and f.feed(GOOD_FORCE[5:]) == [decode_force_frame(GOOD_FORCE)]
    assert len(GOOD_FORCE) == FORCE_FRAME_LEN
    line = LineDecoder(parse_host_frame)
    out = line.feed(b"garbage$CMD,1,2" + GOOD_CMD + b"$HB,1*00" + encode_host_heartbeat(4))
    assert out == [HostCommand(12, 2000.0, 10.5), HostHeartbeat(4)]
    assert line.bad_frames == 2 and line.frames == 2
    out = line.feed(b"$RET,13,0.0" + GOOD_RET + GOOD_SPN[:9] + b"\x00\r\n" + GOOD_SPN)
    assert out == [HostRetract(13, 0.0, 5.0), HostSpindle(14, 0.0, 1000.0)]
    assert line.bad_frames == 4 and line.frames == 4


def test_encoders_refuse_unsendable_values():
    with pytest.raises(ValueError, match="rpm"):
        encode_command(1, math.nan, 10.0)
    with pytest.raises(ValueError, match="sequence"):
        encode_command(65536, 2000.0, 10.0)
    with pytest.raises(ValueError, match="phase"):
        encode_state(RobotState("ACK", 1, 1, 1.0, 1.0, "WELDING", 0.0, True))
    assert encode_command(1, 2000.0, -0.0001) == encode_command(1, 2000.0, 0.0)  # no "-0.000"
    with pytest.raises(ValueError, match="rate_mm_s"):
        encode_retract(1, 0.0, math.inf)
    with pytest.raises(ValueError, match="z_mm"):
        encode_retract(1, math.nan, 5.0)
    with pytest.raises(ValueError, match="rate_rpm_s"):
        encode_spindle(1, 0.0, 1e7)  # more than 6 integer digits
    with pytest.raises(ValueError, match="sequence"):
        encode_spindle(-1, 0.0, 1000.0)
