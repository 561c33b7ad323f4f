"""Smith predictor: internal models, anti-windup, bumpless start, gain over the paper's law."""

from __future__ import annotations

import numpy as np
import pytest

from fswmpc.controllers import make_controller
from fswmpc.controllers.smith import SmithPredictor, delay_free_model
from fswmpc.loop import simulate
from fswmpc.models.discrete import discretize
from fswmpc.recipe import SmithParams
from fswmpc.scenarios import SCENARIOS
from fswmpc.schema import ConfigError
from tests.closed_loop_runs import paper_recipe, recipe_with, run


def dc_gain(m) -> np.ndarray:
    return m.C @ np.linalg.solve(np.eye(m.nx) - m.A, m.B)


def first_response(m, inp: int, out: int) -> int:
    """Samples from a command impulse to the first nonzero output."""
    x = m.B[:, inp].copy()
    for i in range(1, 100):
        if abs((m.C @ x)[out]) > 1e-12:
            return i
        x = m.A @ x
    raise AssertionError("no response within 100 samples")


def test_delay_free_model_has_the_same_steady_state_and_one_sample_delay():
    r = paper_recipe()
    Ts = r.control_period_s
    full, fast = discretize(r.model, Ts), delay_free_model(r.model, Ts)
    # the correction y_fast - y_delayed vanishes in steady state
    np.testing.assert_allclose(dc_gain(fast), dc_gain(full), rtol=1e-9, atol=1e-9)
    # a delay of d samples: temperature (strictly proper) answers d + 1 samples later,
    # force (double zero, direct feedthrough) after exactly d samples
    assert first_response(fast, 0, 0) == 2 and first_response(fast, 1, 1) == 1
    assert first_response(full, 0, 0) == round(r.model.Td_T / Ts) + 1
    assert first_response(full, 1, 1) == round(r.model.Td_F / Ts)


def test_default_recipe_section_matches_documented_defaults():
    assert paper_recipe().controller("smith") == SmithParams()


def test_bad_decoupling_is_a_config_error():
    with pytest.raises(ConfigError, match=r"\[controller.smith\] Khat_Z"):
        recipe_with(controller={"smith": {"Khat_W": 250.0, "Khat_Z": 0.01}})
    with pytest.raises(ConfigError, match=r"\[controller.smith\] Kc_T"):
        recipe_with(controller={"smith": {"Kc_T": -1.0}})


def test_internal_models_see_the_applied_commands_and_integrators_do_not_wind_up():
    # rpm_max 2100 leaves fig29's heat loss (FIG29_HEAT_LOSS_RPM, 1150 rpm from a 1710 rpm start) far
    # from compensated: saturation
    r = recipe_with(limits={"rpm_max": 2100.0})
    ctrl = SmithPredictor(r)
    res = simulate(r, SCENARIOS["fig29"], ctrl)
    tr = res.trace
    assert res.metrics.limit_violations == 0 and res.metrics.guard_interventions == 0
    assert tr["rpm_cmd"].max() == pytest.approx(2100.0)
    # replay the applied commands through the recipe's models: same outputs as inside (the models
    # take each command at the next step, so after the run they have taken all but the last)
    Ts = r.control_period_s
    u0 = np.array([tr["rpm_applied"][0], tr["z_applied_mm"][0]])
    u = np.column_stack([tr["rpm_cmd"] - u0[0], tr["z_cmd_mm"] - u0[1]])
    models = ((discretize(r.model, Ts), ctrl.delayed), (delay_free_model(r.model, Ts), ctrl.fast))
    for m, inner in models:
        x = np.zeros(m.nx)
        for uk in u[:-1]:
            x = m.A @ x + m.B @ uk
        np.testing.assert_allclose(m.C @ x, inner.output(), rtol=1e-9, atol=1e-6)
    # anti-windup: while saturated the integrator reproduces the applied command exactly
    sat = np.flatnonzero(tr["rpm_cmd"] >= 2100.0 - 1e-9)
    assert len(sat) > 100
    g = ctrl.gains
    for k in sat:
        u_T = res.terms[k]["u_T_rpm"]
        expect = (tr["rpm_cmd"][k] - u0[0]) + g.Khat_W * (tr["z_cmd_mm"][k] - u0[1])
        assert u_T == pytest.approx(expect, abs=1e-6)


def test_bumpless_start_away_from_the_recipe_operating_point():
    res = run("fig29", "smith")  # fig29 starts at its own 1710 rpm, the recipe's point is 2000 rpm
    tr = res.trace
    assert abs(tr["rpm_cmd"][0] - tr["rpm_applied"][0]) < 5.0
    assert abs(tr["z_cmd_mm"][0] - tr["z_applied_mm"][0]) < 5e-3


def test_open_loop_follows_its_program():
    tr = run("fig22", "smith").trace  # force loop only: the spindle keeps its 2300 rpm
    assert np.all(tr["rpm_cmd"] == 2300.0)
    tr = run("fig21", "smith").trace  # temperature loop only: z* stays at 10.5 mm
    assert np.all(tr["z_cmd_mm"] == 10.5)


def test_smith_beats_the_paper_controller_on_fig21():
    paper, smith = run("fig21", "integral").metrics, run("fig21", "smith").metrics
    assert smith.phase_lag_T_deg < paper.phase_lag_T_deg - 20.0
    assert abs(smith.magnitude_ratio_T - 1.0) < abs(paper.magnitude_ratio_T - 1.0)
    assert smith.iae_T < paper.iae_T
    assert smith.max_abs_err_T < paper.max_abs_err_T


def test_smith_beats_the_paper_controller_on_fig29():
    paper, smith = run("fig29", "integral").metrics, run("fig29", "smith").metrics
    assert smith.max_abs_err_T < 0.8 * paper.max_abs_err_T
    assert smith.time_outside_T_s < paper.time_outside_T_s
    assert smith.iae_T < paper.iae_T
    assert smith.max_abs_err_F <= paper.max_abs_err_F


def test_registered_by_name():
    assert isinstance(make_controller("smith", paper_recipe()), SmithPredictor)
