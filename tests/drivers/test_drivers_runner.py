"""A controller welds through the drivers exactly as in the simulator (ControlLoop), supervised and logged."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from fswmpc.controllers import make_controller
from fswmpc.drivers.runner import DriverCell
from fswmpc.recipe import recipe_from_dict
from fswmpc.runtime.control import plan_for
from fswmpc.runtime.log import WeldLogWriter
from fswmpc.runtime.run import run_weld
from fswmpc.scenarios import get_scenario
from tests.cell_stalls import monotonic_stalls, unexplained_holds


@pytest.fixture(scope="module")
def recipe(recipe_data):
    """The paper's recipe with the fastest exit it allows (the exit's ramps are not what is shown here)."""
    sup = {**recipe_data.get("supervisor", {}), "retract_rate_mm_s": 50.0, "spindle_stop_rate_rpm_s": 20000.0}
    return recipe_from_dict({**recipe_data, "supervisor": sup}, "<fast exit>")


def test_integral_controller_closes_both_loops_through_the_drivers(make_cell_process, recipe, tmp_path):
    cell = make_cell_process(approach_s=0.8, scenario="recipe")  # its own process, as a real cell is
    sc = get_scenario("recipe", recipe)
    path = tmp_path / "weld.csv"
    with DriverCell(cell.cell_config(), tare_s=0.2) as drivers:  # prepare: tare in the plunge, wait for TRAVERSE
        res = run_weld(
            recipe, make_controller("integral", recipe), drivers, plan_for(sc, recipe), 2.5, log=WeldLogWriter(path)
        )
        assert drivers.errors == []
    cell.stop()
    stalls = monotonic_stalls(cell)
    held = [(r["t_s"], r["event"]) for r in res.rows if r["action"] == "hold" and r["event"]]
    assert res.status == "completed", res.reason
    # no hold but where the cell's own process stalled (its sensors then really fell silent)
    assert not unexplained_holds(res.rows, res.clock_t0, stalls, recipe.control_period_s), (held, stalls)
    tr = res.trace()
    assert np.all(np.isfinite(tr["ack_ms"][1:]))  # every command acknowledged (the row shows the last ACK)
    assert np.nanmax(np.abs(tr["T_degC"] - 550.0)) < 5.0
    assert np.nanmax(np.abs(tr["F_N"] - 4000.0)) < 250.0
    assert np.nanmean(tr["torque_Nm"]) == pytest.approx(10.2, abs=0.5)
    # the robot applies what the loop commanded, a tick later
    assert np.allclose(tr["rpm_applied"][10:], tr["rpm_cmd"][8:-2], atol=30.0)
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    # every period logged; one a busy host made late is skipped and counted (C03)
    assert len([r for r in rows if r["action"] not in ("exit", "end")]) == len(res.rows)
    assert len(res.rows) + res.skipped == 50
    assert res.exit_ok and rows[-1]["action"] == "end"


def test_a_cut_robot_link_aborts_the_weld(make_cell_process, recipe):
    cell = make_cell_process(approach_s=0.8, scenario="recipe")
    sc = get_scenario("recipe", recipe)
    with DriverCell(cell.cell_config()) as drivers:
        cell.inject("cut", "robot", after_s=1.8, duration_s=1.0)  # about 1 s into the traverse
        res = run_weld(recipe, make_controller("integral", recipe), drivers, plan_for(sc, recipe), 5.0)
    # the acknowledgements stop first: held, then aborted (R04); the exit sequence's retract request is
    # resent until the link is back, and the cell is stopped
    assert res.status == "aborted" and res.reason.startswith("R04")
    assert res.ticks < 5.0 / recipe.control_period_s
    assert [s.name for s in res.exit_steps][-2:] == ["retract", "stop_spindle"]
    cell.stop(wait_safe_stop_s=3.0)
    assert cell.robot.retracted_at is not None and cell.robot.spindle_stopped_at is not None


def test_a_serving_virtual_cell_keeps_the_collector_off_its_setup(make_cell):
    """The emulated devices stream from threads of this process: while the cell serves, what
    existed when it started is out of the collector's scans; stopped, it is given back."""
    import gc

    assert gc.get_freeze_count() == 0
    cell = make_cell()
    assert cell.running and gc.get_freeze_count() > 0
    cell.stop()
    cell.stop()  # idempotent: released once
    assert gc.get_freeze_count() == 0
