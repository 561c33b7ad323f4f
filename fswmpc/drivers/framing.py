"""Framing shared by the binary sensor streams: CRC-16 and a resynchronising decoder.

The thermocouple receiver and the force ADC send fixed-length frames that
start with two sync bytes and end with a CRC-16 of everything before it. A
fixed length (no length byte) means a corrupted byte can never make the
decoder check the CRC over the wrong span, and CRC-16 detects every error of
up to 16 consecutive bits, so a frame with any single corrupted byte is never
accepted. The decoder is pure (bytes in, frames out) and never raises: what
it cannot use it skips and counts.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from fswmpc.drivers.interfaces import MalformedFrame

F = TypeVar("F")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xor-out).

    Check value: ``crc16(b"123456789") == 0x29B1``.
    """
    return binascii.crc_hqx(data, 0xFFFF)


def seal(body: bytes) -> bytes:
    """``body`` followed by its CRC-16, big-endian."""
    return body + struct.pack(">H", crc16(body))


def check_sealed(frame: bytes, sync: bytes, length: int, what: str) -> bytes:
    """Validate length, sync bytes and CRC of one frame; returns the body (without CRC).

    Raises :class:`MalformedFrame` saying which check failed.
    """
    if not isinstance(frame, bytes | bytearray | memoryview):
        raise MalformedFrame(f"{what}: expected bytes, got {type(frame).__name__}")
    frame = bytes(frame)
    if len(frame) != length:
        raise MalformedFrame(f"{what}: {len(frame)} bytes, a frame has {length}")
    if frame[: len(sync)] != sync:
        raise MalformedFrame(f"{what}: bad sync bytes {frame[: len(sync)].hex()} (expected {sync.hex()})")
    body, (crc,) = frame[:-2], struct.unpack(">H", frame[-2:])
    if crc16(body) != crc:
        raise MalformedFrame(f"{what}: CRC mismatch (frame {crc:#06x}, computed {crc16(body):#06x})")
    return body


@dataclass
class DecodeCounts:
    """What a stream decoder has seen so far."""

    frames: int = 0
    bad_frames: int = 0  # sync found, CRC or fields wrong
    garbage_bytes: int = 0  # bytes skipped looking for sync


class FixedFrameDecoder(Generic[F]):
    """Cuts a byte stream into fixed-length frames, resynchronising on the sync bytes.

    ``parse(frame_bytes) -> F`` validates one frame and raises MalformedFrame;
    a candidate that fails is skipped one byte at a time, so a lost or corrupted
    byte costs at most the frames it touches.
    """

    def __init__(self, sync: bytes, length: int, parse: Callable[[bytes], F]):
        if len(sync) < 1 or length <= len(sync) + 2:
            raise ValueError("frame must hold the sync bytes, a body and a CRC-16")
        self.sync = sync
        self.length = length
        self.parse = parse
        self.buf = bytearray()
        self.counts = DecodeCounts()

    def feed(self, data: bytes) -> list[F]:
        """Decode what ``data`` completes; keeps an incomplete tail for the next call."""
        self.buf += data
        out: list[F] = []
        buf, sync, n = self.buf, self.sync, self.length
        i = 0
        while True:
            j = buf.find(sync, i)
            if j < 0:
                # keep a possible partial sync at the end
                keep = len(sync) - 1
                while keep and not sync.startswith(bytes(buf[len(buf) - keep :])):
                    keep -= 1
                skip = max(len(buf) - keep, i)
                self.counts.garbage_bytes += skip - i
                i = skip
                break
            self.counts.garbage_bytes += j - i
            if j + n > len(buf):
                i = j
                break
            try:
                frame = self.parse(bytes(buf[j : j + n]))
            except MalformedFrame:
                self.counts.bad_frames += 1
                self.counts.garbage_bytes += 1
                i = j + 1
                continue
            out.append(frame)
            self.counts.frames += 1
            i = j + n
        del buf[:i]
        return out
