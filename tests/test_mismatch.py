"""Every controller stays stable and inside the limits when the plant differs from its model.

The recipe's ``[plant]`` section changes the simulated plant only; the
controllers keep the paper's model. Corners: process gains +-30 % (Kp_T and
K_F together), delays +-25 % (Td_T and Td_F), natural frequency +-30 %, and
the hardest combination found by the linear closed-loop sweep
(``benchmarks/mismatch_sweep.py``): higher gains, longer delays, a softer,
slower resonance. Scenario: Fig. 25 (both loops, force steps down and up,
then a temperature step), judged on its last 8 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from fswmpc.loop import simulate
from fswmpc.scenarios import SCENARIOS
from tests.closed_loop_runs import paper_recipe, recipe_with

M = paper_recipe().model
CORNERS = {
    "gains+30": {"Kp_T": 1.3 * M.Kp_T, "K_F": 1.3 * M.K_F},
    "gains-30": {"Kp_T": 0.7 * M.Kp_T, "K_F": 0.7 * M.K_F},
    "delays+25": {"Td_T": 1.25 * M.Td_T, "Td_F": 1.25 * M.Td_F},
    "delays-25": {"Td_T": 0.75 * M.Td_T, "Td_F": 0.75 * M.Td_F},
    "fn+30": {"fn_hz": 1.3 * M.fn_hz},
    "fn-30": {"fn_hz": 0.7 * M.fn_hz},
    "worst": {
        "Kp_T": 1.3 * M.Kp_T,
        "K_F": 1.3 * M.K_F,
        "Td_T": 1.25 * M.Td_T,
        "Td_F": 1.25 * M.Td_F,
        "fn_hz": 0.7 * M.fn_hz,
    },
}


@pytest.mark.parametrize("controller", ["integral", "smith", "mpc"])
@pytest.mark.parametrize("corner", list(CORNERS))
def test_stable_and_inside_limits_with_plant_mismatch(corner, controller):
    r = recipe_with(plant=CORNERS[corner])
    assert r.model == M and r.plant != M
    res = simulate(r, SCENARIOS["fig25"], controller)
    m = res.metrics
    assert m.limit_violations == 0
    assert m.guard_interventions == 0
    tr = res.trace
    end = tr["t_s"] >= tr["t_s"][-1] - 8.0
    e_T = (tr["T_ref_degC"] - tr["T_degC"])[end]
    e_F = (tr["F_ref_N"] - tr["F_N"])[end]
    # settled: errors at noise level, commands not cycling
    assert np.sqrt(np.mean(e_T**2)) < 1.5
    assert np.sqrt(np.mean(e_F**2)) < 50.0
    assert np.mean(np.abs(np.diff(tr["rpm_cmd"][end]))) < 5.0
    assert np.mean(np.abs(np.diff(tr["z_cmd_mm"][end]))) < 5e-3
