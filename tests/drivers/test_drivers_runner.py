"""A controller runs against the drivers exactly as against the simulator (ControlLoop)."""

from __future__ import annotations

import numpy as np
import pytest

from fswmpc.drivers.runner import DriverCell, run_controller
from fswmpc.scenarios import get_scenario


def test_integral_controller_closes_both_loops_through_the_drivers(make_cell, recipe):
    cell = make_cell(approach_s=0.3, scenario="recipe")
    with DriverCell(cell.cell_config()) as drivers:
        drivers.force.tare(0.2)  # in the plunge, tool out of contact
        run = run_controller(
            recipe, get_scenario("recipe", recipe), drivers, "integral", duration_s=2.5
        )
    tr = run.trace
    assert set(run.statuses) <= {"ok", "limited"}
    assert np.all(tr["tc_ok"] == 1) and np.all(tr["force_ok"] == 1)
    assert np.all(np.isfinite(tr["ack_latency_s"]))  # every command acknowledged
    assert np.nanmax(np.abs(tr["T_degC"] - 550.0)) < 5.0
    assert np.nanmax(np.abs(tr["F_N"] - 4000.0)) < 250.0
    assert np.nanmean(tr["torque_Nm"]) == pytest.approx(10.2, abs=0.5)
    # the robot applies what the loop commanded, a tick later
    assert np.allclose(tr["rpm_applied"][10:], tr["rpm_cmd"][8:-2], atol=30.0)
