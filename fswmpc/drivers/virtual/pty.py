"""An OS pseudo-terminal as the device end of a serial line.

The emulated device keeps the master side; drivers open the slave path
(``/dev/pts/N``) with pyserial exactly as they open a real serial port. The
slave is put in raw mode at once (no echo, no line editing) and held open by
the emulator, so the terminal survives drivers opening and closing it. Writes
never block: when the slave's input buffer is full the bytes are dropped and
counted, as a UART overrun would lose them.
"""

from __future__ import annotations

import os
import tty


class PtyPort:
    """Master side of one pseudo-terminal; ``path`` is what a driver opens."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.dropped_bytes = 0
        self.closed = False

    def fileno(self) -> int:
        return self.master

    def write(self, data: bytes) -> int:
        """Write what fits; the rest is dropped (counted in ``dropped_bytes``)."""
        if self.closed or not data:
            return 0
        try:
            n = os.write(self.master, data)
        except BlockingIOError:
            n = 0
        except OSError:
            n = 0
        self.dropped_bytes += len(data) - n
        return n

    def read(self, n: int = 4096) -> bytes:
        if self.closed:
            return b""
        try:
            return os.read(self.master, n)
        except (BlockingIOError, OSError):
            return b""

    def close(self) -> None:
        """Hang up: drivers on the slave side see the port fail."""
        if self.closed:
            return
        self.closed = True
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
