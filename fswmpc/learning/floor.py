"""What no table read by position can remove: the error left by a part that sits off its place.

A table learned for the disturbance at its usual place along the seam meets, on a weld where the
part sits ``shift_mm`` further on, the residual heat input r(t) = h(t - s) - h(t) (h the
scenario's heat-input disturbance in rpm-equivalent, s the shift in seam time). Whatever the
controller does, it learns of the residual only from the measured temperature (the table is the
same on both welds and tells nothing), and a correction it decides then reaches the measurement
one whole-cell delay Td_T later (however Td_T splits into actuation and sensing): so the measured
error that follows the first Td_T of the residual is the plant's open-loop response to it (gain
Kp_T, lag tau_T), whatever the controller. Its peak is a lower bound of the weld's largest
temperature error for any causal controller with a table that cancels the disturbance where it
was learned (sensor noise aside), :func:`misalignment_floor_degC`; ``tests/test_learning_floor.py``
checks it against the simulated cell.
"""

from __future__ import annotations

import math

import numpy as np

from fswmpc.recipe import Recipe
from fswmpc.scenarios import Scenario

#: Time step of the floor's evaluation [s] (the profiles are piecewise linear: fine enough).
_DT_S = 1e-3


def misalignment_floor_degC(scenario: Scenario, recipe: Recipe, shift_mm: float) -> float:
    """Lower bound [degC] of the largest |T* - T| of a weld whose disturbance sits ``shift_mm`` off
    the place its table was learned for (the true plant's Kp_T, tau_T, Td_T; see the module)."""
    p = recipe.plant
    s = shift_mm / (scenario.travel_mm_min / 60.0)
    t = np.arange(0.0, scenario.duration_s, _DT_S)
    h = scenario.heat_rpm
    r = h(t - s) - h(t)
    moving = np.flatnonzero(np.abs(r) > 1e-9 * max(1.0, float(np.max(np.abs(h(t))))))
    if len(moving) == 0:
        return 0.0
    k0 = moving[0]
    window = r[k0 : k0 + int(math.ceil(p.Td_T / _DT_S)) + 1]
    a = math.exp(-_DT_S / p.tau_T) if p.tau_T > 0 else 0.0
    y, peak = 0.0, 0.0
    for v in window:  # the first-order lag, exactly for a piecewise-constant input
        y = a * y + (1.0 - a) * v
        peak = max(peak, abs(y))
    return float(p.Kp_T * peak)
