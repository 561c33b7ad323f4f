"""What the virtual cell's devices are handed of it: :class:`CellState`, and the sample grid.

The robot program, the spindle drive and the sensor streams each serve one protocol, and
all three read and move one simulated weld. :class:`fswmpc.drivers.virtual.cell.VirtualCell`
owns it and passes itself in as this state; the devices know the state, never the cell's
class, so the cell imports its devices and no device imports the cell.
"""

from __future__ import annotations

import math
import threading
from typing import TYPE_CHECKING, Protocol

import numpy as np

from fswmpc.models.simulated_cell import WARMUP_S

if TYPE_CHECKING:
    from fswmpc.drivers.config import CellConfig
    from fswmpc.drivers.virtual.faults import FaultSet
    from fswmpc.models.simulated_cell import SimulatedCell
    from fswmpc.recipe import Recipe

__all__ = ["CellState", "stream_grid"]


class CellState(Protocol):
    """The one simulated weld the devices share; ``lock`` guards ``sim``, ``contact_end_s`` and the
    robot program. Times ``tau`` are virtual-cell time (0 at the start of the traverse)."""

    recipe: Recipe
    config: CellConfig
    options: object  # VirtualOptions
    faults: FaultSet
    sim: SimulatedCell
    lock: threading.RLock
    rng: np.random.Generator
    traverse_s: float
    contact_end_s: float
    surface_z_mm: float
    spindle: object  # the VirtualSpindleDrive
    stop_event: threading.Event

    def now_s(self) -> float: ...
    def sim_time(self, tau: float) -> float: ...
    def position_mm(self, tau: float) -> float: ...
    def applied(self, tau: float | None = None) -> tuple[float, float]: ...
    def advance(self, tau: float) -> float: ...
    def true_force_N(self) -> float: ...


def stream_grid(t0: float, t1: float, rate_hz: float) -> np.ndarray:
    """The simulator's sample times ``j / rate - warm-up`` that lie in (t0, t1], any integer j."""
    j0 = math.floor((t0 + WARMUP_S) * rate_hz + 1e-9) + 1
    j1 = math.floor((t1 + WARMUP_S) * rate_hz + 1e-9)
    return np.arange(j0, j1 + 1) / rate_hz - WARMUP_S
