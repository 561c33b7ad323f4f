"""Driver of the robot command link over a serial line (docs/protocols/robot.md).

:meth:`SerialRobotLink.send` writes one ``CMD`` frame with the next sequence number (1..65535,
wrapping; 0 is "no command yet" in ``applied_seq``) and never resends: a command unacknowledged
within ``ack_timeout_s`` counts lost and :meth:`wait_ack` raises :class:`DeviceTimeout`.
``retract`` (``RET``) and ``spindle`` (``SPN``) send the safe stop's frames the same way.
:meth:`SerialRobotLink.ack_outcomes` reports, without blocking, the fate of every command since
the last call (ok, refused, lost, late). A reader thread decodes ACK, NAK and heartbeat frames
(resynchronising after garbage), and the host heartbeat goes out whenever nothing was sent for
``heartbeat_s``, so the robot's watchdog sees the host even between welds. No robot frame for
``link_timeout_s`` (its heartbeat is 5 Hz) is :class:`LinkLost` until frames come back.

A busy host is not a lost acknowledgement. The protocol carries no time of its own, so a reply is
judged by when it *could* have arrived, not when the host read it: every call from the control
thread first drains the port (:meth:`SerialRobotLink.drain`); a command is lost only when a look
at the port made after its deadline did not find its reply; a reply counts in time when the look
before the one that found it was made by the deadline. The reader looks at least every 20 ms (the
judgement's slack); the recorded latency is sent -> read, an upper bound.
"""

from __future__ import annotations

import math
import select
import threading
import time

import serial

from fswmpc.drivers.config import RobotConfig
from fswmpc.drivers.interfaces import (
    AckOutcome,
    CommandRefused,
    DeviceTimeout,
    LinkLost,
    RobotAck,
    RobotLink,
)
from fswmpc.drivers.robot_fates import CommandFates, RobotLinkStats
from fswmpc.drivers.robot_protocol import (
    SEQ_MOD,
    LineDecoder,
    RobotNak,
    RobotState,
    encode_command,
    encode_host_heartbeat,
    encode_retract,
    encode_spindle,
    parse_robot_frame,
)
from fswmpc.drivers.stream import open_serial, stop_reader

_WAIT_S = 0.02  # the reader thread's longest wait for bytes (the in-time judgement's slack)


class SerialRobotLink(RobotLink):
    """The robot link on a pyserial port (see module docstring)."""

    def __init__(self, config: RobotConfig):
        self.config = config
        self.stats = RobotLinkStats()
        self._port: serial.Serial | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._tx_lock = threading.Lock()
        self._seq = 0
        self._fates = CommandFates(config, self.stats)  # the fate of each command; touched under _cond
        self._latest: RobotAck | None = None
        self._failure: LinkLost | None = None
        self._last_rx = 0.0  # when the latest valid frame was read
        self._last_tx = 0.0
        self._looked_at = 0.0  # every byte that arrived before this had been read and decoded
        self._silent = False
        self._rx_lock = threading.Lock()  # one reader of the port at a time; taken before _cond
        self._decoder = LineDecoder(parse_robot_frame)

    # ------------------------------------------------------------------ life cycle
    def open(self) -> None:
        if self.is_open:
            return
        self._port = open_serial(self.config)
        self._failure = None
        self._silent = False
        self._decoder.buf.clear()
        self._last_rx = self._last_tx = self._looked_at = time.monotonic()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="robot-link", daemon=True)
        self._thread.start()

    def close(self) -> None:
        stop_reader(self._stop, self._port, self._thread)
        self._port = None
        self._thread = None
        with self._cond:
            self._cond.notify_all()

    @property
    def is_open(self) -> bool:
        return self._port is not None and self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------------ link state
    def check_link(self) -> None:
        """Raise :class:`LinkLost` if the port failed or the robot has been silent too long."""
        if self._failure is not None:
            raise self._failure
        if self._port is None:
            raise LinkLost("robot: link not open")
        self.drain()
        if self._failure is not None:
            raise self._failure
        # silent as the port was seen: what waits unread because the host was late is not silence
        silent = self._looked_at - self._last_rx
        if silent > self.config.link_timeout_s:
            raise LinkLost(f"robot: no frame for {silent:.3f} s (link timeout {self.config.link_timeout_s} s)")

    # ------------------------------------------------------------------ commands
    def _write(self, frame: bytes) -> None:
        try:
            with self._tx_lock:
                self._port.write(frame)
                self._last_tx = time.monotonic()
        except (serial.SerialException, OSError) as exc:
            self._failure = LinkLost(f"robot: write to {self.config.port!r} failed: {exc}")
            raise self._failure from exc

    def _send_frame(self, encode) -> int:
        """Write ``encode(seq)`` with the next sequence number; returns it (no wait, no resend)."""
        self.check_link()
        with self._cond:
            seq = self._seq % (SEQ_MOD - 1) + 1
            frame = encode(seq)  # ValueError for an unsendable value: nothing consumed
            self._seq = seq
            self._fates.sent(seq, time.monotonic())
        try:
            self._write(frame)
        except LinkLost:
            with self._cond:
                self._fates.unsent(seq)
            raise
        self.stats.sent += 1
        return seq

    def send(self, rpm: float, z_mm: float) -> int:
        """Send one command (w* rpm, z* mm); returns its sequence number."""
        if not (math.isfinite(rpm) and math.isfinite(z_mm)):
            raise ValueError(f"robot command must be finite, got rpm={rpm}, z_mm={z_mm}")
        return self._send_frame(lambda seq: encode_command(seq, rpm, z_mm))

    def retract(self, z_mm: float, rate_mm_s: float) -> int:
        """Send ``RET``: leave host control, z* to ``z_mm`` at ``rate_mm_s``; returns its seq."""
        if not (math.isfinite(z_mm) and math.isfinite(rate_mm_s)):
            raise ValueError(f"robot retract must be finite, got z_mm={z_mm}, rate_mm_s={rate_mm_s}")
        return self._send_frame(lambda seq: encode_retract(seq, z_mm, rate_mm_s))

    def spindle(self, rpm: float, rate_rpm_s: float) -> int:
        """Send ``SPN``: leave host control, spindle to ``rpm`` at ``rate_rpm_s``; returns its seq."""
        if not (math.isfinite(rpm) and math.isfinite(rate_rpm_s)):
            raise ValueError(f"robot spindle ramp must be finite, got rpm={rpm}, rate_rpm_s={rate_rpm_s}")
        return self._send_frame(lambda seq: encode_spindle(seq, rpm, rate_rpm_s))

    def wait_ack(self, seq: int, timeout_s: float | None = None) -> RobotAck:
        """The acknowledgement of ``seq``: DeviceTimeout, CommandRefused or LinkLost otherwise.

        ``timeout_s`` (default ``ack_timeout_s``) only bounds the wait: the command
        counts lost (once) when ``ack_timeout_s`` has passed without an acknowledgement.
        """
        timeout = self.config.ack_timeout_s if timeout_s is None else timeout_s
        deadline = self._fates.sent_at.get(seq, time.monotonic()) + timeout
        while True:
            with self._cond:
                reply = self._reply_to(seq)
                if reply is not None:
                    return reply
                if self._failure is not None:
                    raise self._failure
                left = deadline - time.monotonic()
                if left > 0:
                    self._cond.wait(min(left, 0.05))
                    continue
            # past the wait: the reply may be waiting unread (a late reader); look before deciding
            self.check_link()  # drains the port
            with self._cond:
                reply = self._reply_to(seq)
                if reply is not None:
                    return reply
                self._fates.sweep(self._looked_at)
                raise DeviceTimeout(f"robot: no acknowledgement of command {seq} within {timeout} s")

    def _reply_to(self, seq: int) -> RobotAck | None:
        """The acknowledgement of ``seq`` if one came (hold ``_cond``); a NAK is CommandRefused."""
        reply = self._fates.replies.get(seq)
        if isinstance(reply, RobotNak):
            raise CommandRefused(seq, reply.code)
        return reply

    def ack_outcomes(self) -> list[AckOutcome]:
        """The fates that became known since the previous call, in time order; never blocks.

        One :class:`AckOutcome` per command (``CMD``, ``RET``, ``SPN``): ``ok``,
        ``refused``, ``lost`` (deadline ``sent + ack_timeout_s`` passed; counted in
        ``stats.lost`` once, whether found here, by the reader or by :meth:`wait_ack`)
        and ``late`` for a reply to a command already reported lost. The newest
        4096 uncollected outcomes are kept.
        """
        self.drain()  # replies waiting unread are taken first
        with self._cond:
            out = self._fates.collect(self._looked_at)
        return sorted(out, key=lambda o: o.t_s)

    def state(self) -> RobotAck:
        """The latest acknowledgement or heartbeat (robot phase, position, applied command)."""
        self.check_link()
        if self._latest is None:
            raise DeviceTimeout("robot: no acknowledgement or heartbeat received yet")
        return self._latest

    @property
    def latencies_s(self) -> list[float]:
        return list(self.stats.latencies_s)

    # ------------------------------------------------------------------ reader thread
    def _run(self) -> None:
        """The reader thread: wait for bytes (at most 20 ms), take them, keep the host heartbeat."""
        port = self._port
        try:
            fd = port.fileno()
        except Exception as exc:
            self._failure = LinkLost(f"robot: serial port {self.config.port!r} failed: {exc}")
            return
        while not self._stop.is_set():
            try:
                readable = bool(select.select([fd], [], [], _WAIT_S)[0])
                self.drain(block=readable)
            except (OSError, ValueError) as exc:  # closed under us
                if not self._stop.is_set() and self._failure is None:
                    self._failure = LinkLost(f"robot: serial port {self.config.port!r} failed: {exc}")
            if self._failure is not None:
                with self._cond:
                    self._cond.notify_all()
                return
            if time.monotonic() - self._last_tx >= self.config.heartbeat_s:
                with self._cond:
                    self._seq = self._seq % (SEQ_MOD - 1) + 1
                    seq = self._seq
                try:
                    self._write(encode_host_heartbeat(seq))
                except LinkLost:
                    with self._cond:
                        self._cond.notify_all()
                    return
                self.stats.heartbeats_sent += 1

    def drain(self, block: bool = False) -> None:
        """Decode every byte the port holds now and settle the fates it tells; never waits.

        The reader thread calls it whenever it wakes, and every call from the control thread
        calls it first, so replies that waited unread while the host was busy are taken and
        judged by when they could have arrived (module docstring). ``block`` (the reader
        thread): a port readable with nothing in its buffer is read, so a hung-up port fails.
        A failed port sets the link's failure (:class:`LinkLost` on every call).
        """
        port = self._port
        if port is None or self._failure is not None:
            return
        with self._rx_lock:
            since = self._looked_at
            t_look = time.monotonic()
            try:
                n = port.in_waiting
                data = port.read(n) if n else (port.read(1) if block else b"")
            except (serial.SerialException, OSError, TypeError, AttributeError, ValueError) as exc:
                if not self._stop.is_set():
                    self._failure = LinkLost(f"robot: serial port {self.config.port!r} failed: {exc}")
                return
            t = time.monotonic()
            if data:
                frames = self._decoder.feed(data)
                d = self._decoder
                self.stats.frames, self.stats.bad_frames, self.stats.garbage_bytes = (
                    d.frames,
                    d.bad_frames,
                    d.garbage_bytes,
                )
                if frames:
                    self._last_rx = t
                    self._silent = False
                    self._on_frames(frames, t, since)
            # every byte that was there at t_look is now read (a blocking 1-byte read: none was)
            self._looked_at = t_look
            if self._fates.pending:
                with self._cond:
                    self._fates.sweep(self._looked_at)
            if not self._silent and self._looked_at - self._last_rx > self.config.link_timeout_s:
                self._silent = True
                self.stats.link_losses += 1

    def _on_frames(self, frames: list, t: float, since: float) -> None:
        with self._cond:
            for fr in frames:
                if isinstance(fr, RobotNak):
                    self._fates.reply(fr.seq, fr, t, since)  # a repeated reply finds no command left
                    self.stats.refused += 1
                    continue
                assert isinstance(fr, RobotState)
                is_ack = fr.kind == "ACK"
                sent = self._fates.sent_at.get(fr.seq) if is_ack else None
                ack = RobotAck(
                    t_s=t,
                    seq=fr.seq if is_ack else None,
                    applied_seq=fr.applied_seq,
                    rpm_applied=fr.rpm,
                    z_applied_mm=fr.z_mm,
                    phase=fr.phase,
                    position_mm=fr.position_mm,
                    host_link_ok=fr.link,
                    latency_s=(t - sent) if sent is not None else math.nan,
                )
                self._latest = ack
                if is_ack:
                    if sent is not None and fr.seq not in self._fates.replies:
                        self.stats.acked += 1
                        self.stats.latencies_s.append(t - sent)
                    self._fates.reply(fr.seq, ack, t, since)
                else:
                    self.stats.heartbeats_received += 1
            self._fates.trim()
            self._cond.notify_all()
