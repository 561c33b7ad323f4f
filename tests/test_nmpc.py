"""The nonlinear MPC: the cell's softening in its prediction, the linear MPC below the onset, no
runaway where the linear MPC runs away, a force held below the ceiling, the safe answer."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fswmpc.controllers import make_controller
from fswmpc.controllers.mpc import build_qp
from fswmpc.controllers.mpc.handover import SofteningRule, SofteningWatch
from fswmpc.controllers.nmpc import build_problem, softening_of
from fswmpc.controllers.qp_solver import QPAnswer
from fswmpc.loop import simulate
from fswmpc.models.simulated_cell import softening_factor
from fswmpc.recipe import default_recipe_path, load_recipe, recipe_from_dict
from fswmpc.scenarios import SCENARIOS
from fswmpc.schema import ConfigError, load_toml
from fswmpc.signals import Profile

#: the plant of the runaway: hotter, stiffer and slower than Table 1
HOT_PLANT = {"Kp_T": 0.06, "K_F": 700.0, "fn_hz": 0.5}


def _recipe(plant: dict | None = None, nmpc: dict | None = None):
    table = load_toml(default_recipe_path())
    if plant:
        table["plant"] = plant
    if nmpc:
        table.setdefault("controller", {})["nmpc"] = nmpc
    return recipe_from_dict(table, "test")


def test_the_prediction_softens_the_force_as_the_cell_does():
    """The problem's CasADi softening is the simulator's ``softening_factor`` (one description)."""
    r = load_recipe()
    prob = build_problem(r.model, r.controller("nmpc"), r.limits, r.control_period_s, False, True, softening_of(r))
    c = r.material
    T = np.linspace(c.soften_onset_degC - 10, c.solidus_degC + 10, prob.layout.Ny)
    origin = np.array([550.0, 4000.0, 4000.0])
    yF = np.linspace(-300.0, 600.0, prob.layout.Ny)
    F, dT, dF = (np.asarray(a).ravel() for a in prob.soften(T - 550.0, yF, origin))
    s = softening_factor(T, c.soften_onset_degC, c.solidus_degC, c.soften_depth)
    np.testing.assert_allclose(F, s * (4000.0 + yF) - 4000.0, atol=1e-9)
    np.testing.assert_allclose(dF, s, atol=1e-12)
    h = 1e-4  # the temperature derivative against a difference of the cell's own factor
    s_h = softening_factor(T + h, c.soften_onset_degC, c.solidus_degC, c.soften_depth)
    np.testing.assert_allclose(dT, (s_h - s) / h * (4000.0 + yF), rtol=1e-3, atol=1e-3)
    assert dT.min() < -100.0  # past the onset a hotter tool loses force: the sign change


@pytest.mark.parametrize("loops", [(False, True)])
def test_below_the_onset_the_cost_is_the_linear_mpcs(loops):
    """s = 1 and s' = 0 below the onset: the Gauss-Newton Hessian over the moves is the linear MPC's
    (whose unconstrained law the linear analysis uses)."""
    r = load_recipe()
    prm = dataclasses.replace(r.controller("nmpc"), F_ramp_N_s=0.0)
    prob = build_problem(r.model, prm, r.limits, r.control_period_s, *loops, softening_of(r))
    qp = build_qp(r.model, prm, r.limits, r.control_period_s, *loops)
    P = qp.P.toarray()
    P = P + np.triu(P, 1).T
    Ny = prob.layout.Ny
    H = prob.H_lin + prob.w_F**2 * prob.G[Ny:].T @ prob.G[Ny:]
    moves = prob.slack[0]
    assert P.shape == (prob.n, prob.n)
    np.testing.assert_allclose(P[:moves, :moves], 2 * H[:moves, :moves], rtol=1e-9, atol=1e-9)


def bare_mpc(recipe):
    """The MPC without its softening check: the linear prediction alone (the check is what the
    linear MPCs need because of what this shows)."""
    c = make_controller("mpc", recipe)
    c.watch = SofteningWatch(recipe, c.Ts, SofteningRule(fall_windows=np.inf))
    return c


@pytest.fixture(scope="module")
def hot_runs():
    """fig22's first force step (4000 -> 4500 N at 5 s) on the hot plant, 8 s: the bare MPC is past
    the solidus by 7.5 s."""
    r = _recipe(HOT_PLANT)
    sc = SCENARIOS["fig22"].with_duration(8.0)
    return r, simulate(r, sc, bare_mpc(r)), simulate(r, sc, "nmpc")


def test_nmpc_holds_where_the_linear_mpc_runs_away(hot_runs):
    """On the hot, stiff, slow plant the MPC's force step overshoots into the softening and plunges
    on; the nmpc stays below the onset with z* near the step's own move."""
    r, mpc, nmpc = hot_runs
    assert np.nanmax(mpc.trace.column("T_true_degC")) > r.material.solidus_degC  # the bar: it does run away
    assert np.nanmax(mpc.trace.column("z_cmd_mm")) > r.operating_point.z_mm + 2.0
    T_peak = np.nanmax(nmpc.trace.column("T_true_degC"))
    assert T_peak < r.material.soften_onset_degC + 1.0
    assert np.nanmax(nmpc.trace.column("z_cmd_mm")) < r.operating_point.z_mm + 1.5
    assert nmpc.metrics.fallback_steps == 0 and not nmpc.verdict.runaway


def test_a_force_out_of_reach_below_the_ceiling_is_held_and_said_so():
    """F* 5400 N on Table 1's plant would heat the tool to ~578 degC: the nmpc holds the best force
    it keeps below its ceiling, reports it, and never plunges on."""
    r = load_recipe()
    sc = dataclasses.replace(SCENARIOS["fig22"], F_ref=Profile.steps((0.0, 4000.0), (3.0, 5400.0)), duration_s=10.0)
    res = simulate(r, sc, "nmpc")
    T = res.trace.column("T_true_degC")
    assert np.nanmax(T) < r.controller("nmpc").T_ceiling_degC + 1.5
    held = [i for i, t in enumerate(res.terms) if t.get("held_below_ceiling") == 1.0]
    assert len(held) > 20
    assert all(res.statuses[i] == "limited" for i in held)
    F_end = res.trace.column("F_true_N")[-20:]
    assert 4600.0 < F_end.mean() < 5350.0  # the best force below the ceiling, short of 5400
    assert np.nanmax(res.trace.column("z_cmd_mm")) < r.operating_point.z_mm + 3.5


def test_a_failed_qp_falls_back_to_the_paper_law(monkeypatch):
    r = load_recipe()
    c = make_controller("nmpc", r)
    sc = SCENARIOS["fig22"].with_duration(6.0)
    original = c._start

    def start(t_s, meas):
        original(t_s, meas)
        monkeypatch.setattr(c.qp, "solve", lambda *a: QPAnswer(None, 4000, "maximum iterations reached"))

    monkeypatch.setattr(c, "_start", start)
    res = simulate(r, sc, c)
    assert res.metrics.fallback_steps > 0 and set(res.statuses) <= {"fallback"}
    paper = simulate(r, sc, "integral")  # the fallback is the paper's law, started bumplessly
    np.testing.assert_allclose(res.trace["z_cmd_mm"], paper.trace["z_cmd_mm"], atol=1e-9)


def test_the_nmpc_section_is_nominal_only():
    with pytest.raises(ConfigError, match=r"\[controller.nmpc\] robust"):
        _recipe(nmpc={"robust": "multistage"})
