"""What wall-clock work asks of this Python process: no long garbage-collector pauses.

A full collection stops every thread of the process (the loop, the drivers' reader threads) while
it scans every object the process holds. In a fresh ``fswmpc weld`` process with the MPC built and
the drivers loaded that is about 97 000 objects and 26-35 ms, longer than the force stream's
``stale_after_s`` (20 ms); in a process that has done much else first (the test session) it
reached 350 ms, longer than the sensor links' timeouts. Either is a hold or an abort
the cell did not cause.

:class:`FrozenHeap` moves everything that exists when the weld starts into the collector's
permanent generation (``gc.freeze``), which no collection scans. Garbage made during the weld is
still collected, young and quickly; what was frozen goes back (``gc.unfreeze``) when the last weld
of the process ends, so nothing is kept for good. Welds and virtual cells that run at once in one
process (the virtual cell's safety tests) share the freeze: it lasts until the last of them
releases it. The virtual cell holds it while it serves: in the ``fswmpc cell`` process a full
collection scans about 43 000 objects in 10-19 ms, and its force stream is sent at 2500 Hz.
"""

from __future__ import annotations

import gc
import threading


class FrozenHeap:
    """Keep the garbage collector off the objects that exist now, until :meth:`release`."""

    _lock = threading.Lock()
    _holders = 0

    def __init__(self) -> None:
        with FrozenHeap._lock:
            gc.freeze()  # a later weld freezes what it set up too; O(1), nothing is scanned
            FrozenHeap._holders += 1
        self._held = True

    def release(self) -> None:
        """Give the frozen objects back to the collector once no weld holds them (idempotent)."""
        with FrozenHeap._lock:
            if not self._held:
                return
            self._held = False
            FrozenHeap._holders -= 1
            if FrozenHeap._holders == 0:
                gc.unfreeze()
