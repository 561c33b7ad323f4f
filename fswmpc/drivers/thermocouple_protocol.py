"""Binary frame of the tool-thermocouple receiver (docs/protocols/sensors.md).

One 12-byte frame per sample (333 Hz), big-endian::

    offset  size  field
    0       2     sync 0xA5 0x5A
    2       2     counter, uint16, +1 per sample, wraps at 65536
    4       2     shoulder temperature, int16, 0.1 degC per count
    6       2     probe temperature, int16, 0.1 degC per count
    8       1     flags: bit0 shoulder open, bit1 probe open, bits 2-7 reserved (0, ignored)
    9       1     rotation index, uint8: tool angle of the sample in 1/256 revolution
    10      2     CRC-16/CCITT-FALSE of bytes 0-9

A channel flagged open carries no temperature (its field is sent as 0x7FFF).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from fswmpc.drivers.framing import FixedFrameDecoder, check_sealed, seal
from fswmpc.drivers.interfaces import MalformedFrame

TC_SYNC = b"\xa5\x5a"
TC_FRAME_LEN = 12
TC_SCALE_DEGC = 0.1  # degC per count
FLAG_SHOULDER_OPEN = 0x01
FLAG_PROBE_OPEN = 0x02
OPEN_RAW = 0x7FFF
_BODY = struct.Struct(">2sHhhBB")


@dataclass(frozen=True)
class TcFrame:
    """One decoded thermocouple frame (raw fields and engineering units)."""

    counter: int
    shoulder_raw: int
    probe_raw: int
    flags: int
    rotation_index: int

    @property
    def shoulder_open(self) -> bool:
        return bool(self.flags & FLAG_SHOULDER_OPEN)

    @property
    def probe_open(self) -> bool:
        return bool(self.flags & FLAG_PROBE_OPEN)

    @property
    def shoulder_degC(self) -> float:
        return math.nan if self.shoulder_open else self.shoulder_raw * TC_SCALE_DEGC

    @property
    def probe_degC(self) -> float:
        return math.nan if self.probe_open else self.probe_raw * TC_SCALE_DEGC

    @property
    def angle_rad(self) -> float:
        return self.rotation_index * (2.0 * math.pi / 256.0)


def to_raw_degC(value_degC: float) -> int:
    """Temperature to counts, clipped to the int16 range (below the open marker)."""
    return int(max(-32768, min(OPEN_RAW - 1, round(value_degC / TC_SCALE_DEGC))))


def encode_tc_frame(
    counter: int,
    shoulder_degC: float,
    probe_degC: float,
    angle_rad: float,
    shoulder_open: bool = False,
    probe_open: bool = False,
) -> bytes:
    """Build one frame (used by the virtual receiver and the tests)."""
    flags = (FLAG_SHOULDER_OPEN if shoulder_open else 0) | (FLAG_PROBE_OPEN if probe_open else 0)
    s = OPEN_RAW if shoulder_open else to_raw_degC(shoulder_degC)
    p = OPEN_RAW if probe_open else to_raw_degC(probe_degC)
    idx = int(math.floor((angle_rad % (2.0 * math.pi)) * 256.0 / (2.0 * math.pi))) & 0xFF
    return seal(_BODY.pack(TC_SYNC, counter & 0xFFFF, s, p, flags, idx))


def decode_tc_frame(frame: bytes) -> TcFrame:
    """Parse one 12-byte frame; :class:`MalformedFrame` if sync, length or CRC is wrong."""
    body = check_sealed(frame, TC_SYNC, TC_FRAME_LEN, "thermocouple frame")
    _, counter, s, p, flags, idx = _BODY.unpack(body)
    if not flags & FLAG_SHOULDER_OPEN and s == OPEN_RAW:
        raise MalformedFrame("thermocouple frame: shoulder carries the open marker without its flag")
    if not flags & FLAG_PROBE_OPEN and p == OPEN_RAW:
        raise MalformedFrame("thermocouple frame: probe carries the open marker without its flag")
    return TcFrame(counter, s, p, flags, idx)


def tc_stream_decoder() -> FixedFrameDecoder[TcFrame]:
    """A resynchronising decoder of the receiver's byte stream."""
    return FixedFrameDecoder(TC_SYNC, TC_FRAME_LEN, decode_tc_frame)
