"""The runtime's one place to take the cell I/O from: the contract (:mod:`fswmpc.cellio`) and the
simulated cell behind it (:class:`~fswmpc.models.io.SimulatedIO`)."""

from __future__ import annotations

from fswmpc.cellio import CellIO, CellNotReady, Clock, StopRequest, VirtualClock, WallClock
from fswmpc.models.io import SimulatedIO

__all__ = ["CellIO", "CellNotReady", "Clock", "SimulatedIO", "StopRequest", "VirtualClock", "WallClock"]
