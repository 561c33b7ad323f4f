"""A controller welds through the drivers exactly as in the simulator (ControlLoop), supervised and logged."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from fswmpc.controllers import make_controller
from fswmpc.drivers.runner import DriverCell
from fswmpc.loop import plan_for
from fswmpc.runtime.log import WeldLog
from fswmpc.runtime.loop import run_weld
from fswmpc.scenarios import get_scenario


def test_integral_controller_closes_both_loops_through_the_drivers(make_cell, recipe, tmp_path):
    cell = make_cell(approach_s=0.3, scenario="recipe")
    sc = get_scenario("recipe", recipe)
    path = tmp_path / "weld.csv"
    with DriverCell(cell.cell_config()) as drivers:
        drivers.force.tare(0.2)  # in the plunge, tool out of contact
        drivers.wait_for_phase("TRAVERSE", timeout_s=10.0)
        res = run_weld(
            recipe, make_controller("integral", recipe), drivers, plan_for(sc, recipe), 2.5, log=WeldLog(path)
        )
        assert drivers.errors == []
    assert res.status == "completed" and res.hold_ticks == 0
    tr = res.trace()
    assert np.all(np.isfinite(tr["ack_ms"]))  # every command acknowledged
    assert np.nanmax(np.abs(tr["T_degC"] - 550.0)) < 5.0
    assert np.nanmax(np.abs(tr["F_N"] - 4000.0)) < 250.0
    assert np.nanmean(tr["torque_Nm"]) == pytest.approx(10.2, abs=0.5)
    # the robot applies what the loop commanded, a tick later
    assert np.allclose(tr["rpm_applied"][10:], tr["rpm_cmd"][8:-2], atol=30.0)
    with path.open() as fh:
        assert len(list(csv.DictReader(fh))) == len(res.rows) == 50


def test_a_cut_robot_link_aborts_the_weld(make_cell, recipe):
    cell = make_cell(approach_s=0.3, scenario="recipe")
    sc = get_scenario("recipe", recipe)
    with DriverCell(cell.cell_config()) as drivers:
        drivers.wait_for_phase("TRAVERSE", timeout_s=10.0)
        cell.inject("cut", "robot", after_s=0.5)
        res = run_weld(recipe, make_controller("integral", recipe), drivers, plan_for(sc, recipe), 5.0)
    assert res.status == "aborted" and "robot link lost" in res.reason
    assert res.ticks < 5.0 / recipe.control_period_s
