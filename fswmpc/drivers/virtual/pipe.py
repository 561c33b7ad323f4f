"""The pipes between :class:`~fswmpc.drivers.virtual.process.CellProcess` and its child.

Each message is one pickle behind its length (4 bytes, network order): requests on the child's
stdin, answers on its stdout. Both sides read with a deadline, so a side that hangs or dies
is a :class:`TimeoutError` or an :class:`EOFError`, never a wait without end.
"""

from __future__ import annotations

import os
import pickle
import select
import struct
import time
from typing import Any, BinaryIO

#: How long the parent waits for the child to report its endpoints [s] (imports on a loaded host).
START_TIMEOUT_S = 60.0
#: How long a request waits for its answer [s].
REQUEST_TIMEOUT_S = 10.0

_HEADER = struct.Struct("!I")


def send(fh: BinaryIO, msg: Any) -> None:
    data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    fh.write(_HEADER.pack(len(data)) + data)
    fh.flush()


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes:
    out = bytearray()
    while len(out) < n:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from the virtual cell process")
            r, _, _ = select.select([fd], [], [], left)
            if not r:
                continue
        chunk = os.read(fd, n - len(out))
        if not chunk:
            raise EOFError("the virtual cell process closed its pipe")
        out += chunk
    return bytes(out)


def recv(fd: int, timeout_s: float | None = None) -> Any:
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    (n,) = _HEADER.unpack(_read_exact(fd, _HEADER.size, deadline))
    return pickle.loads(_read_exact(fd, n, deadline))
