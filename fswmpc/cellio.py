"""The cell I/O contract: what the weld loop needs from a cell, its clocks, the operator's stop request.

:class:`CellIO` is implemented by the drivers' :class:`fswmpc.drivers.runner.DriverCell`
(the real or the virtual cell) and by :class:`fswmpc.models.io.SimulatedIO` (the
simulator in virtual time), so the same loop, supervisor and exit sequence run on both.
It sits below the drivers and the runtime, so each side reads the contract and neither
imports the other. No method blocks a control period: measurements and the cell status
come from the devices' reader threads; commands are sent without waiting for their
acknowledgement (its fate shows in a later :meth:`CellIO.status`). Only the exit
sequence's :meth:`CellIO.retract` and :meth:`CellIO.spindle` wait, for their
acknowledgement, because the loops no longer run then.
"""

from __future__ import annotations

import time
from typing import Protocol

from fswmpc.measurement import CellStatus, Measurement

__all__ = ["CellIO", "CellNotReady", "Clock", "StopRequest", "VirtualClock", "WallClock"]


class Clock(Protocol):
    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class WallClock:
    """The monotonic wall clock; sleeps until each control instant."""

    wall = True

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        dt = t - time.monotonic()
        if dt > 0:
            time.sleep(dt)


class VirtualClock:
    """Time that jumps to each instant asked for (tests and offline replays: no waiting)."""

    wall = False

    def __init__(self, t0: float = 0.0):
        self.t = t0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)

    def advance(self, dt: float) -> None:
        """Let time pass without the loop (e.g. a period whose work took ``dt``)."""
        self.t += dt


class StopRequest:
    """The operator's stop: set from a signal handler, read by the loop once a period.

    Setting it is a plain attribute assignment: safe in a signal handler (no
    lock, unlike ``threading.Event.set``, which can deadlock when the handler
    interrupts the thread that holds the event's lock).
    """

    def __init__(self) -> None:
        self.reason = ""

    def request(self, reason: str = "operator stop") -> None:
        if not self.reason:
            self.reason = reason

    @property
    def requested(self) -> bool:
        return bool(self.reason)


class CellNotReady(RuntimeError):
    """The cell did not reach the state in which the loops may close (rule S01)."""


class CellIO(Protocol):
    """What the weld loop needs from a cell."""

    def prepare(self, stop: StopRequest, clock: Clock) -> None:
        """Bring the cell to where the loops can close (e.g. wait for the traverse, tare)."""

    def measure(self, t_s: float) -> Measurement: ...

    def status(self) -> CellStatus: ...

    def send(self, t_s: float, rpm: float, z_mm: float) -> None: ...

    def retract(self, z_mm: float, rate_mm_s: float, timeout_s: float) -> str:
        """Ask the robot to retract to ``z_mm``; '' once acknowledged, else what failed."""

    def spindle(self, rpm: float, rate_rpm_s: float, timeout_s: float) -> str:
        """Ask the robot to ramp the spindle to ``rpm``; '' once acknowledged, else what failed."""
