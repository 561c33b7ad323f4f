"""Learning from repeated welds: the [feedforward] table, how every controller applies it, the ILC
update and its stopping rule, repeated welds in simulation, fswmpc learn, and a live virtual weld
that reads the table by the robot's reported position."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from fswmpc.cli import main
from fswmpc.learning.ilc import LearningParams, learn
from fswmpc.learning.record import record_from_trace
from fswmpc.learning.repeat import repeat_welds, varied, with_feedforward
from fswmpc.loop import simulate
from fswmpc.recipe import FeedforwardParams, load_recipe, recipe_from_dict
from fswmpc.scenarios import SCENARIOS
from fswmpc.schema import ConfigError, load_toml
from tests.closed_loop_runs import paper_recipe, recipe_with
from tests.test_mismatch import CORNERS

FIG29 = SCENARIOS["fig29"].with_duration(30.0)  # the backing plate at 22-26 s; shorter welds


def _ff(points, rpm, z=None) -> dict:
    return {"position_mm": list(points), "rpm": list(rpm), "z_mm": list(z if z is not None else [0.0] * len(rpm))}


def _with_table(table: dict):
    return recipe_with(feedforward=table)


# ----------------------------------------------------------------------------- the recipe section


def test_feedforward_section_loads_and_interpolates_by_position():
    r = _with_table(_ff([0.0, 10.0, 20.0], [0.0, 100.0, 100.0], [0.0, 0.0, -0.5]))
    ff = r.feedforward
    assert ff.at(5.0) == (50.0, 0.0)
    assert ff.at(15.0) == (100.0, -0.25)
    assert ff.at(-3.0) == (0.0, 0.0) and ff.at(99.0) == (100.0, -0.5)  # ends held
    assert paper_recipe().feedforward is None


@pytest.mark.parametrize(
    "table, where",
    [
        (_ff([0.0, 5.0, 5.0], [0, 0, 0]), "[feedforward] position_mm[2]"),
        (_ff([0.0], [0.0]), "[feedforward] position_mm"),
        ({"position_mm": [0.0, 1.0], "rpm": [0.0], "z_mm": [0.0, 0.0]}, "[feedforward] rpm"),
        (_ff([0.0, 1.0], [0.0, 5000.0]), "[feedforward] rpm[1]"),
        (_ff([0.0, 1.0], [0.0, 0.0], [0.0, 20.0]), "[feedforward] z_mm[1]"),
        ({**_ff([0.0, 1.0], [0.0, 0.0]), "best_error": 0.1}, "[feedforward] best_error"),
        ({**_ff([0.0, 1.0], [0.0, 0.0]), "errors": [-1.0]}, "[feedforward] errors[0]"),
        ({**_ff([0.0, 1.0], [0.0, 0.0]), "gain": 1.0}, "[feedforward] gain"),
    ],
)
def test_bad_feedforward_names_the_key(table, where):
    with pytest.raises(ConfigError) as exc:
        _with_table(table)
    assert exc.value.where == where and "<test recipe>" in str(exc.value)


# ----------------------------------------------------------------------------- applied by every controller

STEP_AT_MM = 30.0  # +600 rpm between 30.0 and 30.1 mm: faster than the 1000 rpm/s rate limit
STEP_TABLE = _ff([0.0, STEP_AT_MM, STEP_AT_MM + 0.1, 200.0], [0.0, 0.0, 600.0, 600.0])
SHORT = dataclasses.replace(SCENARIOS["fig25"], name="ff-step", duration_s=10.0)


@pytest.fixture(scope="module")
def step_runs():
    r = _with_table(STEP_TABLE)
    return {c: (simulate(r, SHORT, c), simulate(paper_recipe(), SHORT, c)) for c in ("integral", "smith", "mpc")}


@pytest.mark.parametrize("controller", ["integral", "smith", "mpc"])
def test_every_controller_applies_the_table_through_the_limits(step_runs, controller):
    with_ff, without = step_runs[controller]
    tr = with_ff.trace
    table = with_ff.recipe.feedforward
    rpm_ff, _ = table.along(tr["position_mm"])
    steady = np.abs(tr["t_s"] - STEP_AT_MM / (SHORT.travel_mm_min / 60.0) - 0.3) > 0.35  # not while ramping
    np.testing.assert_allclose(tr["rpm_ff"][steady], rpm_ff[steady], atol=1e-9)  # read at the reported position
    assert np.all(np.abs(np.diff(tr["rpm_ff"])) <= paper_recipe().limits.rpm_rate * 0.05 + 1e-9) or controller == "mpc"
    np.testing.assert_allclose(tr["position_mm"], tr["t_s"] * SHORT.travel_mm_min / 60.0, atol=1e-9)
    assert with_ff.metrics.limit_violations == 0 and with_ff.metrics.guard_interventions == 0
    assert tr["rpm_cmd"][0] == without.trace["rpm_cmd"][0]  # bumpless start
    # the offset goes out at once: one whole-cell delay Td_T after the step, before the feedback can
    # have seen what the step does to T, most of it is applied (400 rpm at the rate limit). Later the
    # feedback answers the heat this table adds with no disturbance behind it: the MPC takes about
    # 170 rpm back by 0.65 s (with OSQP it did not, only because OSQP hit its iteration limit on those
    # periods and the paper's law, the fallback, answers slower; DAQP's answer is the QP's optimum).
    t_after = STEP_AT_MM / (SHORT.travel_mm_min / 60.0) + paper_recipe().model.Td_T
    assert np.interp(t_after, tr["t_s"], tr["rpm_cmd"] - without.trace["rpm_cmd"]) > 250.0
    assert with_ff.metrics.fallback_steps == 0  # every period the controller's own answer


def test_the_mpc_moves_ahead_of_a_previewed_offset_the_rate_limit_would_delay(step_runs):
    t_step = STEP_AT_MM / (SHORT.travel_mm_min / 60.0)
    rise = {}
    for c in ("integral", "mpc"):
        with_ff, without = step_runs[c]
        t = with_ff.trace["t_s"]
        extra = with_ff.trace["rpm_cmd"] - without.trace["rpm_cmd"]
        rise[c] = float(np.interp(t_step, t, extra))
    assert rise["integral"] < 60.0  # it can only start once the tool is there, at 1000 rpm/s
    assert rise["mpc"] > 150.0  # it knew the offset over its horizon and started early


# ----------------------------------------------------------------------------- the update and the stopping rule


@pytest.fixture(scope="module")
def fig29_mpc_series():
    r = paper_recipe()
    return repeat_welds(r, FIG29, "mpc", 4, jitter_mm=0.0, plate_degC=0.0, params=LearningParams(patience=5))


def test_learning_removes_the_fig29_dip_without_limit_violations(fig29_mpc_series):
    its = fig29_mpc_series.iterations
    dips = [it.metrics.max_abs_err_T for it in its]
    assert dips[0] > 10.0  # the MPC alone: the delay bound
    assert dips[-1] < 3.0 and dips[-1] < 0.3 * dips[0]
    assert all(it.metrics.limit_violations == 0 and it.metrics.guard_interventions == 0 for it in its)
    errs = [it.error for it in its]
    assert errs[1] < errs[0] and errs[2] < errs[1]
    ff = fig29_mpc_series.feedforward
    L = paper_recipe().limits
    u0 = its[0].trace["rpm_cmd"][0]
    room = LearningParams().headroom * (L.rpm_max - L.rpm_min)
    assert u0 + max(ff.rpm) <= L.rpm_max - room + 1e-6  # inside the headroom left for the feedback


def test_each_update_is_bounded():
    r = paper_recipe()
    rec = record_from_trace(simulate(r, FIG29, "integral").trace)
    step = learn(None, [rec], r, LearningParams(max_step=0.2))
    span = r.limits.rpm_max - r.limits.rpm_min
    assert step.learned and max(abs(v) for v in step.feedforward.rpm) <= 0.2 * span + 1e-6
    assert max(abs(v) for v in step.feedforward.rpm) > 0.19 * span  # the whole step, shrunk, not clipped away
    full = learn(None, [rec], r)
    shape = np.array(full.feedforward.rpm) / max(full.feedforward.rpm)
    np.testing.assert_allclose(np.array(step.feedforward.rpm) / max(step.feedforward.rpm), shape, atol=1e-6)


def test_learning_stops_and_goes_back_to_the_best_table_when_a_weld_is_much_worse():
    r = paper_recipe()
    rec = record_from_trace(simulate(r, FIG29, "integral").trace)
    best = FeedforwardParams([0.0, 200.0], [0.0, 50.0], [0.0, 0.1])
    ff = dataclasses.replace(
        best, rpm=[0.0, 400.0], errors=[0.02], best_error=0.02, best_rpm=[0.0, 50.0], best_z_mm=[0.0, 0.1]
    )
    step = learn(ff, [rec], r)
    assert step.stopped and not step.learned and "above the best" in step.message
    assert step.feedforward.rpm == [0.0, 50.0] and step.feedforward.stopped
    again = learn(step.feedforward, [rec], r)  # stays stopped until a restart
    assert again.stopped and not again.learned and again.feedforward.rpm == [0.0, 50.0]
    assert learn(step.feedforward, [rec], r, restart=True).learned


def test_on_a_plant_off_its_model_learning_converges_or_stops_itself():
    r = recipe_with(plant=CORNERS["worst"])
    res = repeat_welds(r, FIG29, "integral", 5, jitter_mm=0.0, plate_degC=0.0)
    errs = [it.error for it in res.iterations]
    assert min(errs[1:]) < 0.6 * errs[0]  # it learned
    assert max(errs[1:]) < errs[0]  # and no learned weld was worse than welding without the table
    assert all(it.metrics.limit_violations == 0 for it in res.iterations)


def test_repeated_welds_vary_from_weld_to_weld():
    r = paper_recipe()
    v = dataclasses.replace(_variation(), jitter_mm=1.0, plate_degC=1.0)
    sc = varied(FIG29, r, v)
    dt = 1.0 / (FIG29.travel_mm_min / 60.0)
    assert sc.heat_rpm(23.0 + dt) == pytest.approx(FIG29.heat_rpm(23.0))  # the plate 1 mm later
    assert sc.heat_rpm(0.0) == pytest.approx(1.0 / r.plant.Kp_T)  # a warmer plate at the start ...
    assert sc.heat_rpm(12.0) == pytest.approx(FIG29.heat_rpm(12.0 - dt))  # ... fading along the seam


def _variation():
    from fswmpc.learning.repeat import draw_variations

    vs = draw_variations(3, 7)
    assert [v.seed for v in vs] == [7, 8, 9] and all(abs(v.jitter_mm) <= 1.0 for v in vs)
    return vs[0]


# ----------------------------------------------------------------------------- command line


def test_simulate_repeat_learn_json(capsys, tmp_path):
    png = tmp_path / "conv.png"
    code = main(
        ["simulate", "--scenario", "fig29", "--controller", "integral", "--duration", "30", "--repeat", "2",
         "--learn", "--json", "--plot", str(png)]
    )  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and png.stat().st_size > 10_000
    its = out["iterations"]
    assert len(its) == 2 and its[1]["metrics"]["max_abs_err_T"] < its[0]["metrics"]["max_abs_err_T"]
    assert its[0]["learned"] and "jitter_mm" in its[0]["variation"]


def test_simulate_learn_needs_repeat(capsys):
    assert main(["simulate", "--scenario", "fig29", "--learn"]) == 2
    assert "--learn needs --repeat" in capsys.readouterr().err


def test_learn_from_a_weld_log_writes_a_recipe_that_loads(capsys, tmp_path):
    log = tmp_path / "weld1.csv"
    assert main(["simulate", "--scenario", "fig29", "--duration", "30", "--log", str(log)]) == 0
    out = tmp_path / "learned.toml"
    assert main(["learn", str(log), "--recipe", str(_paper_path()), "--out", str(out)]) == 2
    assert "--scenario" in capsys.readouterr().err  # no manifest beside a simulation's log: say which part
    assert main(["learn", str(log), "--recipe", str(_paper_path()), "--out", str(out), "--scenario", "fig29"]) == 0
    assert "learned from 1 weld" in capsys.readouterr().out
    r2 = load_recipe(out)
    assert max(r2.feedforward.rpm) > 500.0 and len(r2.feedforward.errors) == 1
    assert load_toml(out)["model"] == load_toml(_paper_path())["model"]
    assert main(["learn", str(log), "--recipe", str(out), "--out", str(out), "--scenario", "fig29"]) == 2
    assert "exists" in capsys.readouterr().err


def _paper_path():
    from fswmpc.recipe import default_recipe_path

    return default_recipe_path()


# ----------------------------------------------------------------------------- live virtual weld


def test_live_virtual_weld_reads_the_table_by_the_robots_reported_position(tmp_path):
    """The robot reports positions from where the traverse starts; shifting the start shifts the offsets."""
    from fswmpc.controllers import make_controller
    from fswmpc.drivers.runner import DriverCell
    from fswmpc.drivers.virtual import VirtualOptions
    from fswmpc.drivers.virtual.process import CellProcess
    from fswmpc.runtime.control import plan_for
    from fswmpc.runtime.log import WeldLogWriter
    from fswmpc.runtime.run import run_weld
    from fswmpc.trace import Trace
    from tests.cell_stalls import monotonic_stalls, unexplained_holds

    start_mm = 100.0
    table = _ff([0.0, 100.0, 130.0], [0.0, 0.0, 90.0])  # 3 rpm per mm beyond 100 mm
    data = load_toml(_paper_path())
    data["feedforward"] = table
    data["supervisor"].update(retract_rate_mm_s=50.0, spindle_stop_rate_rpm_s=20000.0)  # a quick exit
    recipe = recipe_from_dict(data, "<live test>")
    sc = SCENARIOS["fig25"].with_duration(4.0)
    opts = VirtualOptions(approach_s=0.8, traverse_s=5.0, start_mm=start_mm)
    path = tmp_path / "live.csv"
    with CellProcess(recipe, sc, options=opts) as vcell:  # its own process, as a real cell is
        with WeldLogWriter(path) as log, DriverCell(vcell.cell_config(), settle_s=0.1) as cell:
            res = run_weld(recipe, make_controller("integral", recipe), cell, plan_for(sc, recipe), 3.0, log=log)
    assert res.status == "completed", res.reason
    # a loaded host may stall the cell's process past a sensor's staleness: those periods hold (the
    # controller does not step, so they have no feedforward); no other period holds
    assert not unexplained_holds(res.rows, res.clock_t0, monotonic_stalls(vcell), recipe.control_period_s)
    tr = Trace.from_log(path, sc, recipe)
    pos, ff = tr["position_mm"], tr["rpm_ff"]
    stepped = np.array([r["action"] != "hold" for r in res.rows])
    assert len(stepped) == len(pos)
    ok = np.isfinite(pos) & stepped
    assert ok.mean() > 0.9
    assert abs(pos[ok][0] - start_mm) < 1.5 and pos[ok][-1] > start_mm + 10.0  # the robot's positions
    np.testing.assert_allclose(ff[ok], recipe.feedforward.along(pos[ok])[0], atol=1e-6)
    assert ff[ok][-1] > 25.0  # nominal positions (from 0 mm) would have read 0 rpm here
    assert not math.isnan(float(np.nanmax(tr["rpm_cmd"])))


def test_with_feedforward_keeps_the_rest_of_the_recipe():
    r = paper_recipe()
    ff = FeedforwardParams([0.0, 1.0], [0.0, 1.0], [0.0, 0.0])
    r2 = with_feedforward(r, ff)
    assert r2.feedforward is ff and r2.raw["feedforward"]["rpm"] == [0.0, 1.0] and r2.model == r.model
