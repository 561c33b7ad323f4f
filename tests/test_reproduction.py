"""The simulated paper controller reproduces the paper's own simulation (ripple and noise included)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from fswmpc.analysis import (
    Tracking,
    analyze_loop,
    analyze_paper_controller,
    closed_loop_response,
    combined_response,
    crossover_map,
    integral_loops,
    machine_points,
    solve_for,
)
from fswmpc.loop import simulate
from fswmpc.plots.crossover_map import plot_crossover_map
from fswmpc.plots.runs import plot_runs
from fswmpc.recipe import default_recipe_path, load_recipe
from fswmpc.scenarios import FIG29_HEAT_LOSS_RPM, FIG29_INTERFACE_S, FIG29_ONSET_S, SCENARIOS, backing_plate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "studies"))
from reproduction import fig29, time_domain  # noqa: E402


@pytest.mark.parametrize("seed", [1, 7])
def test_fig21_temperature_tracking(recipe, seed):
    m = simulate(recipe, SCENARIOS["fig21"], "integral", seed=seed).metrics
    assert m.phase_lag_T_deg == pytest.approx(83.0, abs=5.0)
    assert m.magnitude_ratio_T == pytest.approx(0.74, abs=0.05)


def test_fig26_combined_sinusoids(recipe):
    m = simulate(recipe, SCENARIOS["fig26"], "integral").metrics
    assert m.phase_lag_T_deg == pytest.approx(44.0, abs=6.0)
    assert m.phase_lag_F_deg == pytest.approx(53.0, abs=8.0)
    assert m.limit_hits == 0


def test_fig29_follows_from_its_inputs(recipe):
    """What fig29 derives (its dip is calibrated, so not asserted): the open-loop fall is the plate's loss
    plus the ramp's lost heat, the integral loop cancels the steady loss one for one, a faster onset digs a
    deeper dip, and the spindle range caps the heat loss at (rpm_max - rpm_min) Kp_T."""
    sc = SCENARIOS["fig29"]
    fall = fig29.open_loop_fall(recipe, simulate(recipe, sc.with_loops("none"), "integral"))
    assert fall.vs_titanium == pytest.approx(fall.plate + fall.ramp, abs=2.0)
    closed = simulate(recipe, sc, "integral")
    rise = np.mean(closed.trace["rpm_cmd"][-20:]) - sc.op_rpm
    assert rise == pytest.approx(-sc.heat_rpm.value(sc.duration_s), rel=0.03)
    fast, slow = (simulate(recipe, fig29.variant(onset_s=o), "integral").metrics for o in (0.5, 4.0))
    assert fast.max_abs_err_T > closed.metrics.max_abs_err_T > slow.max_abs_err_T
    assert fig29.compensable_degC(recipe) == pytest.approx(48.0)
    assert closed.metrics.rpm_cmd_max < recipe.limits.rpm_max  # the shipped loss is compensable
    assert closed.metrics.max_abs_err_F < 250.0


def test_fig26_lags_are_the_linear_closed_loop(recipe):
    """The simulated cell's lags match the 2x2 closed loop of eq. (7)-(8) with the decoupling, exact delays."""
    m = simulate(recipe, SCENARIOS["fig26"], "integral").metrics
    H = combined_response(recipe.model, recipe.controller("integral"), 0.1)
    T_lag = Tracking.of((H[0, 0] * 15.0 + H[0, 1] * 500.0j) / 15.0).lag_deg
    assert m.phase_lag_T_deg == pytest.approx(T_lag, abs=1.5)
    assert m.phase_lag_F_deg == pytest.approx(Tracking.of(H[1, 1]).lag_deg, abs=1.5)
    assert Tracking.of(H[0, 0]).lag_deg == pytest.approx(44.0, abs=1.0)  # the paper's single-loop 44 deg


def test_cnc_mill_recipe_carries_the_papers_85_ms_and_fig32_draws_it_there(tmp_path):
    cnc = load_recipe(default_recipe_path().with_name("cnc_mill.toml"))
    assert cnc.model.Td_T == pytest.approx(0.085)  # paper, section 5.2
    assert cnc.model.Td_F == pytest.approx(0.085)
    paper = load_recipe()
    points = dict((label, (d, fn)) for label, d, fn in machine_points(paper))
    assert points["CNC mill"] == pytest.approx((0.085, cnc.model.fn_hz))
    cm = crossover_map(paper.model, np.array([0.0, 0.15, 0.3]), np.array([0.5, 1.5, 4.0]))
    drawn = plot_crossover_map(cm, machine_points(paper), str(tmp_path / "fig32.png"))
    assert drawn["CNC mill"] == pytest.approx((0.085, cnc.model.fn_hz))
    assert drawn["robot"] == pytest.approx((paper.model.Td_F, paper.model.fn_hz))
    assert (tmp_path / "fig32.png").stat().st_size > 10_000


def test_cnc_mill_fig21_is_the_exact_closed_loop():
    """Section 5.2's experiment on the mill's recipe: the simulated cell gives the exact closed loop's lag."""
    cnc = load_recipe(default_recipe_path().with_name("cnc_mill.toml"))
    m = simulate(cnc, SCENARIOS["fig21"], "integral").metrics
    L = integral_loops(cnc.model, cnc.controller("integral"))["temperature"]
    exact = Tracking.of(closed_loop_response(L, 0.2)[0])
    assert m.phase_lag_T_deg == pytest.approx(exact.lag_deg, abs=2.0)
    assert m.magnitude_ratio_T == pytest.approx(exact.ratio, abs=0.03)


def test_force_gain_margin_candidates_reach_7_db(recipe):
    g = recipe.controller("integral")
    zeta = solve_for(
        lambda z: analyze_loop(integral_loops(recipe.model.replace(zeta=z), g)["force"]).gain_margin_db, 7.0, 0.02, 0.2
    )
    assert zeta == pytest.approx(0.134, abs=0.001)
    assert analyze_paper_controller(recipe)["force"].gain_margin_db == pytest.approx(9.65, abs=0.01)


def test_fig20_open_loop_z_step(recipe):
    dF, dT = time_domain.step_response_fig20(simulate(recipe, SCENARIOS["fig20"], "integral"))
    assert dF == pytest.approx(250.0, rel=0.02)  # 0.5 mm at 500 N/mm
    assert dT == pytest.approx(5.0, rel=0.05)  # through Kp_W: 250 N -> 125 rpm-eq -> 5 degC


def test_fig29_plate_is_the_public_backing_plate_helper():
    """The study varies fig29 through scenarios.backing_plate; the shipped scenario is that helper's output."""
    shipped = SCENARIOS["fig29"].heat_rpm
    again = backing_plate(FIG29_INTERFACE_S, FIG29_ONSET_S, FIG29_HEAT_LOSS_RPM, SCENARIOS["fig29"].duration_s)
    times = np.linspace(0.0, 40.0, 161)
    assert [shipped.value(t) for t in times] == [again.value(t) for t in times]
    assert shipped.value(FIG29_INTERFACE_S - 2.0) == 0.0  # the loss starts 2 s before the interface (paper)
    assert shipped.value(FIG29_INTERFACE_S - 2.0 + FIG29_ONSET_S) == pytest.approx(-0.85 * FIG29_HEAT_LOSS_RPM)


def test_open_loops_are_labelled_no_control_without_set_points(recipe, tmp_path):
    """A loop that is open is 'no control' in the legend and gets no set-point line; runs stay distinct."""
    single = simulate(recipe, SCENARIOS["fig20"].with_duration(6.0), "integral")
    labels = plot_runs([single], str(tmp_path / "fig20.png"))
    assert not any("desired" in lab for lab in labels["T"] + labels["F"])
    assert "probe, no control, revolution average" in labels["T"]
    assert "no control, revolution average" in labels["F"]
    assert labels["rpm"] == labels["z"] == ["no control"]
    sc = SCENARIOS["fig23a"].with_duration(6.0)
    runs = [simulate(recipe, sc.with_loops("none"), "integral"), simulate(recipe, sc, "integral")]
    labels = plot_runs(runs, str(tmp_path / "fig23a.png"))
    assert labels["T"] == ["probe, no control", "probe, integral (paper): no temperature control"]
    assert labels["F"] == ["no control", "integral (paper)", "desired", "quality window ±250 N"]
    assert labels["rpm"] == ["no control", "integral (paper): no temperature control"]
    assert (tmp_path / "fig23a.png").stat().st_size > 10_000
