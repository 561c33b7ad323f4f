"""Line protocol between the control computer (host) and the robot-side program.

ASCII lines, one frame each (docs/protocols/robot.md)::

    $<TYPE>,<field>,...*<CRC>\\r\\n

``CRC`` is four upper-case hex digits of CRC-16/CCITT-FALSE over the bytes
between ``$`` and ``*``. Host to robot: ``CMD,seq,rpm,z_mm`` (w*, z* at the
next update tick), ``HB,seq``, and the safe stop: ``RET,seq,z_mm,rate`` (leave
host control, retract z* to the clearance ``z_mm`` at ``rate`` mm/s) and
``SPN,seq,rpm,rate`` (leave host control, ramp the spindle to ``rpm`` at
``rate`` rpm/s; 0 stops it). All four share one ``seq`` counter.
Robot to host: ``ACK,seq,applied_seq,rpm,z_mm,phase,pos_mm,link``,
``HB,robot_seq,applied_seq,rpm,z_mm,phase,pos_mm,link`` and ``NAK,seq,code``.
A ``$`` always starts a new frame and a line feed ends it (the terminator is
exactly carriage return + line feed), so after garbage
the decoder is back in step at the next ``$``; lines longer than
:data:`MAX_LINE` are dropped. Parsing is strict: a frame with one corrupted
byte either fails the CRC or the grammar, it is never accepted.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from fswmpc.drivers.framing import crc16
from fswmpc.drivers.interfaces import WELD_PHASES, MalformedFrame
from fswmpc.phases import RobotPhase
from fswmpc.recipe.supervisor import RET_RATE_DECIMALS, RET_Z_DECIMALS, SPN_RATE_DECIMALS, SPN_RPM_DECIMALS
from fswmpc.schema import on_step

MAX_LINE = 96  # bytes, '$' to '\n' inclusive
SEQ_MOD = 65536
NAK_CODES = ("RANGE", "PHASE", "SYNTAX")
# Decimals of the safe stop's fields (RET z_mm and rate, SPN rpm and rate): these frames carry
# recipe values, which must arrive exactly, so the recipe owns the resolutions and its fields
# declare them as their steps; a value with more decimals is not sent.

_SEQ = r"(0|[1-9][0-9]{0,4})"
_NUM = r"(-?[0-9]{1,6}(?:\.[0-9]{1,4})?)"
_PHASE = "(" + "|".join(WELD_PHASES) + ")"
_LINE = re.compile(rb"\$([A-Z]{2,3}(?:,[-.0-9A-Z]+)*)\*([0-9A-F]{4})\r\n")
_GRAMMAR_HOST = {
    "CMD": re.compile(rf"CMD,{_SEQ},{_NUM},{_NUM}"),
    "HB": re.compile(rf"HB,{_SEQ}"),
    "RET": re.compile(rf"RET,{_SEQ},{_NUM},{_NUM}"),
    "SPN": re.compile(rf"SPN,{_SEQ},{_NUM},{_NUM}"),
}
_STATE = rf"{_SEQ},{_SEQ},{_NUM},{_NUM},{_PHASE},{_NUM},([01])"
_GRAMMAR_ROBOT = {
    "ACK": re.compile(rf"ACK,{_STATE}"),
    "HB": re.compile(rf"HB,{_STATE}"),
    "NAK": re.compile(rf"NAK,{_SEQ},(" + "|".join(NAK_CODES) + ")"),
}


# ----------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class HostCommand:
    """``CMD``: spindle speed and vertical tool position z* to apply at the next tick."""

    seq: int
    rpm: float
    z_mm: float


@dataclass(frozen=True)
class HostHeartbeat:
    """``HB`` from the host: keeps the robot's watchdog fed when no command is due."""

    seq: int


@dataclass(frozen=True)
class HostRetract:
    """``RET``: leave host control and move z* to the clearance ``z_mm`` at ``rate_mm_s``.

    The spindle keeps its speed; the robot never plunges on a retract (``z_mm``
    deeper than the applied z* is ``NAK RANGE``).
    """

    seq: int
    z_mm: float
    rate_mm_s: float


@dataclass(frozen=True)
class HostSpindle:
    """``SPN``: leave host control and ramp the spindle to ``rpm`` at ``rate_rpm_s`` (0 stops it)."""

    seq: int
    rpm: float
    rate_rpm_s: float


@dataclass(frozen=True)
class RobotState:
    """``ACK`` (``kind="ACK"``, ``seq`` = the acknowledged command) or robot ``HB``.

    ``applied_seq``, ``rpm``, ``z_mm``: the command the robot applied at its last
    tick; ``link`` = 1 while the robot hears the host within its watchdog time.
    """

    kind: str
    seq: int
    applied_seq: int
    rpm: float
    z_mm: float
    phase: RobotPhase  # a str: the wire's text
    position_mm: float
    link: bool


@dataclass(frozen=True)
class RobotNak:
    """``NAK``: the robot refused command ``seq`` (RANGE, PHASE or SYNTAX)."""

    seq: int
    code: str


HostFrame = HostCommand | HostHeartbeat | HostRetract | HostSpindle
RobotFrame = RobotState | RobotNak


# ----------------------------------------------------------------------------- encode


def _frame(body: str) -> bytes:
    raw = body.encode("ascii")
    return b"$" + raw + b"*" + f"{crc16(raw):04X}".encode("ascii") + b"\r\n"


def _seq(seq: int) -> int:
    if not 0 <= seq < SEQ_MOD:
        raise ValueError(f"sequence number {seq} outside 0..{SEQ_MOD - 1}")
    return seq


def _num(value: float, digits: int, what: str) -> str:
    text = f"{value:.{digits}f}"
    if text in ("nan", "inf", "-inf") or len(text.lstrip("-").split(".")[0]) > 6:
        raise ValueError(f"{what} {value!r} cannot be sent (finite, at most 6 integer digits)")
    return "0." + "0" * digits if text == "-0." + "0" * digits else text


def _exact(value: float, digits: int, what: str) -> str:
    """``value`` with ``digits`` decimals, or ValueError if that is not the value itself.

    A safe-stop frame never rounds: 0.004 mm/s sent as "0.00" is a rate the robot refuses
    (or, worse, a different one); the recipe only accepts values these frames carry.
    """
    text = _num(value, digits, what)
    if not on_step(value, 10.0**-digits):
        raise ValueError(
            f"{what} {value!r} cannot be sent exactly: the frame carries {digits} decimal(s)"
            f" (it would go out as {text})"
        )
    return text


def encode_command(seq: int, rpm: float, z_mm: float) -> bytes:
    return _frame(f"CMD,{_seq(seq)},{_num(rpm, 1, 'rpm')},{_num(z_mm, 3, 'z_mm')}")


def encode_host_heartbeat(seq: int) -> bytes:
    return _frame(f"HB,{_seq(seq)}")


def encode_retract(seq: int, z_mm: float, rate_mm_s: float) -> bytes:
    """``RET,seq,z_mm,rate``: z_mm with 3 decimals, rate [mm/s] with 2, exactly (ValueError otherwise)."""
    z = _exact(z_mm, RET_Z_DECIMALS, "z_mm")
    return _frame(f"RET,{_seq(seq)},{z},{_exact(rate_mm_s, RET_RATE_DECIMALS, 'rate_mm_s')}")


def encode_spindle(seq: int, rpm: float, rate_rpm_s: float) -> bytes:
    """``SPN,seq,rpm,rate``: rpm and rate [rpm/s] with 1 decimal each, exactly (ValueError otherwise)."""
    rpm_text = _exact(rpm, SPN_RPM_DECIMALS, "rpm")
    return _frame(f"SPN,{_seq(seq)},{rpm_text},{_exact(rate_rpm_s, SPN_RATE_DECIMALS, 'rate_rpm_s')}")


def encode_state(state: RobotState) -> bytes:
    if state.kind not in ("ACK", "HB"):
        raise ValueError(f"robot state frame kind must be ACK or HB, got {state.kind!r}")
    if state.phase not in WELD_PHASES:
        raise ValueError(f"phase must be one of {WELD_PHASES}, got {state.phase!r}")
    return _frame(
        f"{state.kind},{_seq(state.seq)},{_seq(state.applied_seq)},{_num(state.rpm, 1, 'rpm')},"
        f"{_num(state.z_mm, 3, 'z_mm')},{state.phase},{_num(state.position_mm, 1, 'position_mm')},"
        f"{int(state.link)}"
    )


def encode_nak(seq: int, code: str) -> bytes:
    if code not in NAK_CODES:
        raise ValueError(f"NAK code must be one of {NAK_CODES}, got {code!r}")
    return _frame(f"NAK,{_seq(seq)},{code}")


# ----------------------------------------------------------------------------- parse


def _checked_body(line: bytes) -> str:
    if not isinstance(line, bytes | bytearray):
        raise MalformedFrame(f"robot frame: expected bytes, got {type(line).__name__}")
    if len(line) > MAX_LINE:
        raise MalformedFrame(f"robot frame: {len(line)} bytes, longer than {MAX_LINE}")
    m = _LINE.fullmatch(bytes(line))
    if m is None:
        raise MalformedFrame(f"robot frame: not of the form $BODY*CRC16\\r\\n: {bytes(line)[:40]!r}")
    body, crc = m.group(1), int(m.group(2), 16)
    if crc16(body) != crc:
        raise MalformedFrame(f"robot frame: CRC mismatch (frame {crc:04X}, computed {crc16(body):04X})")
    return body.decode("ascii")


def _int_seq(text: str) -> int:
    value = int(text)
    if value >= SEQ_MOD:
        raise MalformedFrame(f"robot frame: sequence number {value} outside 0..{SEQ_MOD - 1}")
    return value


def parse_host_frame(line: bytes) -> HostFrame:
    """A frame the robot receives; :class:`MalformedFrame` on any error."""
    body = _checked_body(line)
    kind = body.split(",", 1)[0]
    gram = _GRAMMAR_HOST.get(kind)
    m = gram.fullmatch(body) if gram else None
    if m is None:
        raise MalformedFrame(
            f"robot frame: {body!r} is not a host frame (CMD,seq,rpm,z_mm; HB,seq; RET,seq,z_mm,rate; SPN,seq,rpm,rate)"
        )
    if kind == "HB":
        return HostHeartbeat(_int_seq(m.group(1)))
    seq, a, b = _int_seq(m.group(1)), float(m.group(2)), float(m.group(3))
    if kind == "CMD":
        return HostCommand(seq, a, b)
    if kind == "RET":
        return HostRetract(seq, a, b)
    return HostSpindle(seq, a, b)


def parse_robot_frame(line: bytes) -> RobotFrame:
    """A frame the host receives; :class:`MalformedFrame` on any error."""
    body = _checked_body(line)
    kind = body.split(",", 1)[0]
    gram = _GRAMMAR_ROBOT.get(kind)
    m = gram.fullmatch(body) if gram else None
    if m is None:
        raise MalformedFrame(f"robot frame: {body!r} is not a robot frame (ACK, HB or NAK)")
    if kind == "NAK":
        return RobotNak(_int_seq(m.group(1)), m.group(2))
    seq, applied, rpm, z, phase, pos, link = m.groups()
    seqs = _int_seq(seq), _int_seq(applied)
    return RobotState(kind, *seqs, float(rpm), float(z), RobotPhase(phase), float(pos), link == "1")


class LineDecoder:
    """Cuts a byte stream into frames; resynchronises on ``$``; never raises.

    ``parse`` is :func:`parse_host_frame` (robot side) or :func:`parse_robot_frame` (host side).
    """

    def __init__(self, parse):
        self.parse = parse
        self.buf = bytearray()
        self.frames = 0
        self.bad_frames = 0
        self.garbage_bytes = 0

    def feed(self, data: bytes) -> list:
        self.buf += data
        out = []
        buf = self.buf
        while True:
            start = buf.find(b"$")
            if start < 0:
                self.garbage_bytes += len(buf)
                buf.clear()
                break
            if start:
                self.garbage_bytes += start
                del buf[:start]
            end = buf.find(b"\n")
            restart = buf.find(b"$", 1, end if end >= 0 else len(buf))
            if restart > 0:  # a new frame began before this one ended
                self.bad_frames += 1
                self.garbage_bytes += restart
                del buf[:restart]
                continue
            if end < 0:
                if len(buf) >= MAX_LINE:
                    self.bad_frames += 1
                    self.garbage_bytes += len(buf)
                    buf.clear()
                break
            line = bytes(buf[: end + 1])
            del buf[: end + 1]
            try:
                out.append(self.parse(line))
                self.frames += 1
            except MalformedFrame:
                self.bad_frames += 1
                self.garbage_bytes += len(line)
        return out
