"""The cell's timing between a logged command and the process: recipe, estimated, or none.

What lies between the command a log records and the process it moves (the
serial link's latency, the robot's update tick, the logging program's own
delay) is not the process, and cells differ in it. ``--timing`` chooses where
it comes from:

* ``recipe``: the base recipe's [cell] (``link_latency_s``, ``robot_rate_hz``):
  the robot applies every ``hold``-th row's command (its tick phase is found
  from the data), as fswmpc's own cell does.
* ``estimate`` (the default): the robot tick is estimated from the log (no
  tick, or a tick of 2 .. ``MAX_TICK_S`` / period rows with its phase), kept
  only if it explains the log clearly better than no tick, and the command
  latency is fitted with the model (it shows in the coupling's timing);
  nothing is assumed about the cell that made the log.
* ``none``: the logged command reaches the process at once (a tick-free cell,
  or a log of the commands as applied).

In every mode the fitted Td_T / Td_F keep their meaning: the whole cell's
mean delay from the logged command to the revolution-averaged measurement
(what :func:`fswmpc.recipe.delays.delay_budget` splits and the controllers
face). The timing changes only the shape around that mean: the robot's
staircase, and the coupling path between T and F, which runs between the
process signals and so is shorter than Td_T + Td_F by ``io_delay_s`` (the
parts of the delay outside the process: link, mean tick wait, half the
revolution window).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fswmpc.recipe import Recipe

TIMING_MODES = ("recipe", "estimate", "none")
#: Longest robot tick period ``--timing estimate`` considers [s] (a 4 Hz robot).
MAX_TICK_S = 0.25


@dataclass(frozen=True)
class CellTiming:
    """The cell's timing as the fit sees it, for one log.

    ``period_s``: the fit's row period. ``hold``: the robot applies every
    hold-th row's command (1: at once). ``window_s``: the revolution average's
    window. ``io_delay_s``: the part of each whole-cell delay outside the
    process. ``mode``: where the timing came from (TIMING_MODES).
    ``latency_s``: the command's latency before the robot (the recipe's link
    latency, or estimated from the coupling's timing with ``estimate``).
    """

    period_s: float
    hold: int
    window_s: float
    io_delay_s: float
    mode: str = "recipe"
    latency_s: float = 0.0

    @property
    def hold_shift_s(self) -> float:
        """Mean extra wait that the explicit hold represents [s]."""
        return 0.5 * (self.hold - 1) * self.period_s

    @property
    def tick_s(self) -> float:
        """The robot's tick period [s] (the row period when there is no tick)."""
        return self.hold * self.period_s

    def with_hold(self, hold: int, latency_s: float = 0.0) -> CellTiming:
        """The same cell with a robot tick of ``hold`` rows and a command latency [s] (estimated)."""
        io = 0.5 * self.window_s + (0.5 * hold * self.period_s if hold > 1 else 0.0) + latency_s
        return CellTiming(self.period_s, hold, self.window_s, io, self.mode, latency_s)

    def as_dict(self) -> dict:
        return {
            "mode": self.mode,
            "period_s": self.period_s,
            "robot_hold": self.hold,
            "robot_tick_s": self.tick_s if self.hold > 1 else None,
            "window_s": self.window_s,
            "io_delay_s": self.io_delay_s,
            "latency_s": self.latency_s,
        }


def cell_timing(period_s: float, window_s: float, recipe: Recipe, mode: str = "recipe") -> CellTiming:
    """Timing of a log with rows every ``period_s`` and revolution window ``window_s``.

    ``mode`` ``"recipe"`` takes the robot tick and link latency from
    ``recipe``'s [cell]; ``"none"`` and ``"estimate"`` start without a tick
    (the estimate mode tries :func:`candidate_holds` in the fit).
    """
    if mode not in TIMING_MODES:
        raise ValueError(f"timing must be one of {', '.join(TIMING_MODES)}, got {mode!r}")
    if mode != "recipe":
        return CellTiming(period_s, 1, window_s, 0.5 * window_s, mode)
    cell = recipe.cell
    ratio = 1.0 / (period_s * cell.robot_rate_hz)
    whole = round(ratio) >= 1 and abs(ratio - round(ratio)) < 0.01 * ratio
    io = cell.link_latency_s + 0.5 / cell.robot_rate_hz + 0.5 * window_s
    return CellTiming(period_s, int(round(ratio)) if whole else 1, window_s, io, mode, cell.link_latency_s)


def candidate_holds(period_s: float) -> list[int]:
    """Robot ticks ``--timing estimate`` tries, in rows: none (1), then 2 .. MAX_TICK_S."""
    return [1, *range(2, max(int(MAX_TICK_S / period_s + 1e-9), 1) + 1)]


def robot_hold(u: np.ndarray, hold: int, phase: int) -> np.ndarray:
    """The commands the robot applies: every ``hold``-th one from index ``phase``, held."""
    if hold <= 1:
        return u
    k = np.arange(len(u))
    idx = phase + hold * np.floor_divide(k - phase, hold)
    return u[np.clip(idx, 0, None)]
