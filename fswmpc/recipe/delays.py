"""How a recipe's whole-cell delays split: the delay budget.

Table 1's delays Td_T and Td_F are the whole cell's, command to measurement. The
cell's ``[cell]`` latencies take a fixed part of each (the serial link, the
robot's mean wait for its next update tick, the revolution average's lag); what
is left is the process's own transport delay, which the simulated cell puts in
front of equations (7)-(8). It is plain recipe arithmetic, so it lives with the
recipe: the recipe's validation needs it (a delay shorter than the fixed
latencies is refused) and so do the simulated cell and ``fswmpc recipe check``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fswmpc.recipe import Recipe

__all__ = ["DelayBudget", "delay_budget"]


@dataclass(frozen=True)
class DelayBudget:
    """How a whole-cell delay Td splits in the simulated cell [s]."""

    total_s: float
    link_s: float
    robot_wait_s: float
    filter_s: float
    transport_s: float

    @property
    def fixed_s(self) -> float:
        """The cell's part: link, robot wait and filter (what no controller setting can remove)."""
        return self.link_s + self.robot_wait_s + self.filter_s


def delay_budget(recipe: Recipe, loop: str, which: str = "plant", rpm: float | None = None) -> DelayBudget:
    """Split Td_T (loop ``"T"``) or Td_F (``"F"``) of the plant (or ``"model"``).

    The robot waits on average half its period for the next tick; the
    revolution average lags by half a revolution at ``rpm`` (default: the
    operating point) plus, on average, half a sample period of its sensor.
    """
    params = recipe.plant if which == "plant" else recipe.model
    total = params.Td_T if loop == "T" else params.Td_F
    rpm = recipe.operating_point.rpm if rpm is None else rpm
    cell = recipe.cell
    link = cell.link_latency_s
    robot = 0.5 / cell.robot_rate_hz
    sensor_rate = cell.tc_rate_hz if loop == "T" else cell.force_rate_hz
    filt = 0.5 * 60.0 / rpm + 0.5 / sensor_rate
    return DelayBudget(total, link, robot, filt, total - link - robot - filt)
