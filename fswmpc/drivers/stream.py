"""Machinery shared by the streaming sensor drivers (thermocouples, force).

* :func:`open_serial` -- a pyserial port from the cell file's serial settings.
* :class:`SampleBuffer` -- the last ``buffer_s`` of samples, time-ordered, for
  windowed reads (the revolution average) from the control thread.
* :class:`FrameClock` -- host timestamps from the device's frame counter: the
  sample of counter n is stamped ``anchor + n / rate``, with ``anchor`` the
  earliest arrival seen (a lower envelope, allowed to creep up by 100 ppm for
  clock drift). Bursty USB/serial delivery does not smear the timestamps,
  gaps are counted from the counter, and a frame later than ``late_after_s``
  behind its slot is counted late.
* :class:`StreamDriver` -- a reader thread that drains the port continuously
  (a 2500 Hz stream cannot wait for the control loop), decodes, stamps and
  buffers the frames, and supervises the link: no valid frame for
  ``link_timeout_s`` raises :class:`LinkLost` on every read until frames come
  back (each episode counted); a failed port raises it until reopened. Every
  read from the control thread first drains the port itself
  (:meth:`StreamDriver.drain`): when the host stalled (a garbage collection, a
  loaded machine) and the reader thread has not run since, the frames waiting
  unread are taken then, stamped by their counters, so a busy host is not a
  stale or a silent sensor; what is still stale after that is the device's.
"""

from __future__ import annotations

import math
import select
import threading
import time

import numpy as np
import serial

from fswmpc.drivers.config import SerialSettings, StreamConfig
from fswmpc.drivers.interfaces import LinkLost, LinkStats

DRIFT_PPM = 100.0
_WAIT_S = 0.02  # the reader thread's longest wait for bytes (also how soon it sees a stop)
_FULL_CHUNK = 3072  # a read this large may have emptied a full line buffer: look for more behind it
_MORE_CHUNKS = 64  # at most this many more reads per drain (256 kB)
_MORE_WAIT_S = 0.002  # for the kernel to move the next queued chunk into the line buffer


def open_serial(settings: SerialSettings, timeout_s: float = 0.02) -> serial.Serial:
    """Open the configured port; a missing or busy port is :class:`LinkLost`."""
    try:
        port = serial.Serial(
            settings.port,
            baudrate=settings.baudrate,
            bytesize=settings.bytesize,
            parity=settings.parity,
            stopbits=settings.stopbits,
            timeout=timeout_s,
            write_timeout=0.5,
        )
    except (serial.SerialException, OSError, ValueError) as exc:
        raise LinkLost(f"cannot open serial port {settings.port!r}: {exc}") from exc
    port.reset_input_buffer()
    return port


def read_chunk(port: serial.Serial, what: str, port_name: str) -> bytes:
    """What the port holds (at least one byte, or nothing after its read timeout).

    A failing port is :class:`LinkLost` naming the device and the port.
    """
    try:
        return port.read(max(1, port.in_waiting))
    except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
        raise LinkLost(f"{what}: serial port {port_name!r} failed: {exc}") from exc


def stop_reader(stop: threading.Event, port: serial.Serial | None, thread: threading.Thread | None) -> None:
    """Stop a port's reader thread and close the port; errors of an already broken port are moot."""
    stop.set()
    if port is not None:
        try:
            port.cancel_read()
        except Exception:
            pass
    if thread is not None:
        thread.join(timeout=2.0)
    if port is not None:
        try:
            port.close()
        except Exception:
            pass


class SampleBuffer:
    """Time-ordered samples (t, columns) of the last ``capacity`` samples; thread-safe."""

    def __init__(self, capacity: int, n_columns: int):
        self.capacity = capacity
        self.t = np.zeros(2 * capacity)
        self.x = np.zeros((2 * capacity, n_columns))
        self.lo = 0
        self.hi = 0
        self.lock = threading.Lock()

    def extend(self, t: np.ndarray, x: np.ndarray) -> None:
        n = len(t)
        if n == 0:
            return
        with self.lock:
            if n >= self.capacity:
                t, x, n = t[-self.capacity :], x[-self.capacity :], self.capacity
            if self.hi + n > len(self.t):
                keep = min(self.hi - self.lo, self.capacity - n)
                self.t[:keep] = self.t[self.hi - keep : self.hi]
                self.x[:keep] = self.x[self.hi - keep : self.hi]
                self.lo, self.hi = 0, keep
            self.t[self.hi : self.hi + n] = t
            self.x[self.hi : self.hi + n] = x
            self.hi += n
            if self.hi - self.lo > self.capacity:
                self.lo = self.hi - self.capacity

    def window(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the samples with t in (t0, t1]."""
        with self.lock:
            t = self.t[self.lo : self.hi]
            j0 = int(np.searchsorted(t, t0, side="right"))
            j1 = int(np.searchsorted(t, t1, side="right"))
            return t[j0:j1].copy(), self.x[self.lo + j0 : self.lo + j1].copy()

    def latest_t(self) -> float:
        with self.lock:
            return float(self.t[self.hi - 1]) if self.hi > self.lo else -math.inf

    def __len__(self) -> int:
        return self.hi - self.lo


class FrameClock:
    """Counter unwrapping, gap counting and host timestamps of one stream (see module doc)."""

    def __init__(self, rate_hz: float, late_after_s: float, stats: LinkStats):
        self.period = 1.0 / rate_hz
        self.late_after_s = late_after_s
        self.stats = stats
        self.out_of_order = 0  # repeated or reordered counters (dropped)
        self.t_last = -math.inf  # timestamps never go backwards, even across a reset
        self.reset()

    def reset(self) -> None:
        """Forget the stream (the next frame starts a new count and a new anchor)."""
        self.n = -1  # unwrapped counter of the last frame
        self.last_counter = -1
        self.anchor = math.inf
        self.t_anchor = 0.0
        self._rejected_in_row = 0

    def stamp(self, counter: int, t_recv: float) -> float | None:
        """Host time of frame ``counter`` received at ``t_recv``; None if repeated/out of order."""
        st = self.stats
        if self.last_counter < 0:
            self.n = 0
        else:
            d = (counter - self.last_counter) % 65536
            if d == 0 or d > 32768:
                self.out_of_order += 1
                self._rejected_in_row += 1
                if self._rejected_in_row > 8:  # the device restarted its counter
                    self.reset()
                return None
            if d > 1:
                st.counter_gaps += 1
                st.missed_frames += d - 1
            self.n += d
        self._rejected_in_row = 0
        self.last_counter = counter
        offset = t_recv - self.n * self.period
        if offset < self.anchor:
            self.anchor = offset
        else:
            self.anchor = min(offset, self.anchor + DRIFT_PPM * 1e-6 * max(t_recv - self.t_anchor, 0.0))
        self.t_anchor = t_recv
        late = offset - self.anchor
        if late > self.late_after_s:
            st.late_frames += 1
        st.max_lateness_s = max(st.max_lateness_s, late)
        t = max(self.anchor + self.n * self.period, self.t_last + 1e-9)
        self.t_last = t
        return t


class StreamDriver:
    """Reader thread + supervision of one streaming device (subclasses decode and buffer)."""

    name = "stream"

    def __init__(self, config: StreamConfig, n_columns: int):
        self.config = config
        self._stats = LinkStats()
        self.clock = FrameClock(config.rate_hz, config.late_after_s, self._stats)
        capacity = max(16, int(math.ceil(config.buffer_s * config.rate_hz)))
        self.buffer = SampleBuffer(capacity, n_columns)
        self._port: serial.Serial | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._failure: LinkLost | None = None
        self._last_rx = 0.0  # when the reader last got a valid frame
        self._last_look = 0.0  # when the reader last looked at the port
        self._opened_at = 0.0
        self._silent = False
        self._rx_lock = threading.Lock()  # one reader of the port at a time: the thread or a read
        self._decoder = self._make_decoder()

    # ------------------------------------------------------------------ subclass hooks
    def _make_decoder(self):
        raise NotImplementedError

    def _ingest(self, frames: list, t_recv: float) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ life cycle
    def open(self) -> None:
        if self.is_open:
            return
        self._decoder.buf.clear()
        self.clock.reset()
        self._failure = None
        self._silent = False
        self._port = open_serial(self.config)
        self._opened_at = self._last_rx = self._last_look = time.monotonic()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-reader", daemon=True)
        self._thread.start()

    def close(self) -> None:
        stop_reader(self._stop, self._port, self._thread)
        self._port = None
        self._thread = None

    @property
    def is_open(self) -> bool:
        return self._port is not None and self._thread is not None and self._thread.is_alive()

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def stats(self) -> LinkStats:
        """Counters since construction (frames, bad frames, garbage, gaps, late, link losses)."""
        c, st = self._decoder.counts, self._stats
        st.frames, st.garbage_bytes = c.frames, c.garbage_bytes
        st.bad_frames = c.bad_frames + self.clock.out_of_order
        return st

    # ------------------------------------------------------------------ reading the port
    def _run(self) -> None:
        """The reader thread: wait for bytes at the port, then take what it holds (:meth:`drain`)."""
        port = self._port
        try:
            fd = port.fileno()
        except Exception as exc:
            self._failure = LinkLost(f"{self.name}: serial port {self.config.port!r} failed: {exc}")
            return
        while not self._stop.is_set():
            try:
                select.select([fd], [], [], _WAIT_S)
            except (OSError, ValueError) as exc:  # closed under us
                if not self._stop.is_set():
                    self._failure = LinkLost(f"{self.name}: serial port {self.config.port!r} failed: {exc}")
                return
            try:
                self.drain(block=True)
            except LinkLost as exc:
                if not self._stop.is_set():
                    self._failure = exc
                return

    def drain(self, block: bool = False) -> None:
        """Decode, stamp and buffer every byte the port holds now; never waits for more.

        The reader thread calls it whenever the port is readable, and every read from the control
        thread calls it first: after a late wake-up of the reader (a loaded host, a collection),
        what arrived meanwhile is taken then, stamped by the device's frame counter
        (:class:`FrameClock`), so lateness of the host is never read as a stale sensor.
        ``block`` (the reader thread): a port readable with nothing in its buffer is read, so a
        hung-up port fails here. :class:`LinkLost` when the port failed.
        """
        port = self._port
        if port is None or self._failure is not None:
            return
        with self._rx_lock:
            data = b""
            try:
                n = port.in_waiting
                if n:
                    data = port.read(n)
                    # a terminal's line buffer holds 4 kB (0.12 s of the force stream); behind it the
                    # kernel queues more, moved in as the buffer empties: take that too
                    for _ in range(_MORE_CHUNKS):
                        if n < _FULL_CHUNK or not select.select([port.fileno()], [], [], _MORE_WAIT_S)[0]:
                            break
                        n = port.in_waiting
                        if not n:
                            break
                        data += port.read(n)
                elif block and select.select([port.fileno()], [], [], 0)[0]:
                    data = port.read(1)  # readable yet empty: a hang-up raises here
            except (serial.SerialException, OSError, TypeError, AttributeError, ValueError) as exc:
                if self._stop.is_set():
                    return
                raise LinkLost(f"{self.name}: serial port {self.config.port!r} failed: {exc}") from exc
            t = time.monotonic()
            if data:
                frames = self._decoder.feed(data)
                if frames:
                    # after a silent link the counter still tells what was missed
                    # and keeps the device's time base; a restarted device resets it
                    self._silent = False
                    self._ingest(frames, t)
                    self._last_rx = t
            self._last_look = t
            if not self._silent and t - self._last_rx > self.config.link_timeout_s:
                self._silent = True
                self._stats.link_losses += 1

    def check_link(self, now: float | None = None) -> None:
        """Raise :class:`LinkLost` if the port failed or the stream is silent."""
        if self._failure is not None:
            raise self._failure
        if self._port is None:
            raise LinkLost(f"{self.name}: not open")
        try:
            self.drain()  # what arrived while the reader thread waited for the CPU
        except LinkLost as exc:
            self._failure = exc
            raise
        if self._thread is None or not self._thread.is_alive():
            raise LinkLost(f"{self.name}: the reader of {self.config.port!r} stopped")
        now = time.monotonic() if now is None else now
        silent_s = now - self._last_rx
        # silent as the reader saw it: not past its last look at the port (see module docstring)
        if silent_s > self.config.link_timeout_s and self._last_look - self._last_rx > self.config.link_timeout_s:
            raise LinkLost(
                f"{self.name}: no valid frame for {silent_s:.3f} s (link timeout {self.config.link_timeout_s} s)"
            )
