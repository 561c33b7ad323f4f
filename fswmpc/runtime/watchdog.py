"""The loop watchdog: an independent thread that runs the exit sequence if the loop stops beating.

The control loop beats once per completed period; if no beat comes for
``timeout_s`` of wall time (a controller or a driver call stuck, the process
starved), the watchdog calls ``on_trip`` from its own thread (safety rule
S05). It is the host's half of the watchdog pair: the robot's program watches
the host's frames the other way (docs/protocols/robot.md).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class LoopWatchdog:
    def __init__(self, timeout_s: float, on_trip: Callable[[float], None], poll_s: float = 0.02):
        self.timeout_s = timeout_s
        self.on_trip = on_trip  # called with the silence [s]
        self.poll_s = poll_s
        self.tripped = False
        self._last = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="loop-watchdog", daemon=True)

    def start(self) -> LoopWatchdog:
        self._last = time.monotonic()
        self._thread.start()
        return self

    def beat(self) -> None:
        self._last = time.monotonic()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=30.0)

    def _run(self) -> None:
        while not self._stop.wait(self.poll_s):
            silent = time.monotonic() - self._last
            if silent > self.timeout_s:
                self.tripped = True
                self.on_trip(silent)
                return
