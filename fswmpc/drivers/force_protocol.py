"""Binary frame of the dynamometer's streaming ADC (docs/protocols/sensors.md).

One 13-byte frame per sample (2500 Hz), big-endian::

    offset  size  field
    0       2     sync 0xC3 0x3C
    2       2     counter, uint16, +1 per sample, wraps at 65536
    4       2     channel x, int16 ADC counts
    6       2     channel y, int16 ADC counts
    8       2     channel z (axial), int16 ADC counts
    10      1     status: bit0/1/2 amplifier overload on x/y/z, bits 3-7 reserved (0, ignored)
    11      2     CRC-16/CCITT-FALSE of bytes 0-10

Counts are volts at the ADC input: ``V = counts * full_scale_V / 32768``; the
driver turns volts into newtons with the calibration of the cell file.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from fswmpc.drivers.framing import FixedFrameDecoder, check_sealed, seal

FORCE_SYNC = b"\xc3\x3c"
FORCE_FRAME_LEN = 13
ADC_FULL_COUNTS = 32768
_BODY = struct.Struct(">2sHhhhB")


@dataclass(frozen=True)
class ForceFrame:
    """One decoded ADC frame (raw counts of the three axes)."""

    counter: int
    counts: tuple[int, int, int]  # x, y, z
    status: int

    @property
    def overload(self) -> tuple[bool, bool, bool]:
        return bool(self.status & 1), bool(self.status & 2), bool(self.status & 4)

    @property
    def saturated(self) -> bool:
        """Overload flagged, or any channel at the end of the ADC range."""
        return bool(self.status & 7) or any(c >= ADC_FULL_COUNTS - 1 or c <= -ADC_FULL_COUNTS for c in self.counts)


def volts_to_counts(volts: float, full_scale_V: float) -> int:
    """ADC conversion with clipping at the range ends (as the converter does)."""
    c = round(volts / full_scale_V * ADC_FULL_COUNTS)
    return int(max(-ADC_FULL_COUNTS, min(ADC_FULL_COUNTS - 1, c)))


def encode_force_frame(counter: int, counts: tuple[int, int, int], status: int = 0) -> bytes:
    """Build one frame (used by the virtual ADC and the tests)."""
    return seal(_BODY.pack(FORCE_SYNC, counter & 0xFFFF, *counts, status & 0xFF))


def decode_force_frame(frame: bytes) -> ForceFrame:
    """Parse one 13-byte frame; :class:`MalformedFrame` if sync, length or CRC is wrong."""
    body = check_sealed(frame, FORCE_SYNC, FORCE_FRAME_LEN, "force frame")
    _, counter, x, y, z, status = _BODY.unpack(body)
    return ForceFrame(counter, (x, y, z), status)


def force_stream_decoder() -> FixedFrameDecoder[ForceFrame]:
    """A resynchronising decoder of the ADC's byte stream."""
    return FixedFrameDecoder(FORCE_SYNC, FORCE_FRAME_LEN, decode_force_frame)
