"""The MPCs' QP solver option: DAQP and OSQP give the same answers and the same welds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from fswmpc.controllers import CONTROLLERS
from fswmpc.controllers.qp_solver import SOLVED, SolverSettings, qp_solver
from fswmpc.loop import simulate
from fswmpc.recipe import load_recipe
from fswmpc.scenarios import SCENARIOS
from fswmpc.schema import ConfigError
from tests.closed_loop_runs import recipe_with


def _random_qp(seed: int, n: int = 12, m: int = 30):
    rng = np.random.default_rng(seed)
    G = rng.standard_normal((n, n))
    H = G @ G.T + n * np.eye(n)
    A = rng.standard_normal((m, n))
    A[A < -0.5] = 0.0  # a sparse pattern, as the MPC's
    lo = -rng.uniform(0.5, 2.0, m)
    hi = rng.uniform(0.5, 2.0, m)
    lo[::5], hi[1::7] = -np.inf, np.inf  # open sides
    q = 5.0 * rng.standard_normal(n)
    return sp.triu(sp.csc_matrix(H), format="csc"), q, sp.csc_matrix(A), lo, hi


def test_daqp_and_osqp_agree_on_a_qp_and_on_its_updates():
    P, q, A, lo, hi = _random_qp(1)
    tight = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=100000)
    d = qp_solver(P, q, A, lo, hi, SolverSettings("daqp", **tight))
    o = qp_solver(P, q, A, lo, hi, SolverSettings("osqp", **tight))
    rng = np.random.default_rng(2)
    for _ in range(5):  # new vectors and new matrix values on the same patterns
        a, b = d.solve(), o.solve()
        assert a.status == b.status == SOLVED
        np.testing.assert_allclose(a.x, b.x, atol=1e-6)
        assert a.solver_ms >= 0.0 and b.solver_ms > 0.0
        kw = dict(q=5.0 * rng.standard_normal(len(q)), P_data=P.data * rng.uniform(0.8, 1.2), A_data=A.data + 0.1)
        d.update(**kw)
        o.update(**kw)


def test_daqp_refuses_crossed_bounds_and_recovers_on_the_next_step():
    P, q, A, lo, hi = _random_qp(3)
    d = qp_solver(P, q, A, lo, hi, SolverSettings("daqp"))
    assert d.solve().status == SOLVED
    bad = lo.copy()
    bad[2] = hi[2] + 1.0  # a lower bound above its upper one: no answer, not the last one again
    d.update(l=bad)
    ans = d.solve()
    assert ans.x is None and ans.status != SOLVED
    d.update(l=lo)
    ans = d.solve()
    assert ans.status == SOLVED and np.all(np.isfinite(ans.x))


def test_an_iteration_limit_reads_as_osqps():
    P, q, A, lo, hi = _random_qp(4, m=40)
    d = qp_solver(P, 50.0 * q, A, 0.01 * lo, 0.01 * hi, SolverSettings("daqp", max_iter=1))
    ans = d.solve()
    assert ans.x is None and ans.status == "maximum iterations reached"


def test_an_unknown_solver_is_refused():
    with pytest.raises(ValueError, match="allowed: daqp, osqp"):
        SolverSettings("qpoases")


@pytest.mark.parametrize("section", ["mpc", "mpc_robust", "nmpc"])
def test_a_bad_solver_name_in_the_recipe_names_the_field_and_the_choices(section):
    with pytest.raises(
        ConfigError, match=rf"\[controller.{section}\] solver: 'qpoases' is not allowed.*'daqp', 'osqp'"
    ):
        recipe_with(controller={section: {"solver": "qpoases"}})


def test_the_sparse_form_asks_for_osqp():
    with pytest.raises(ConfigError, match=r"\[controller.mpc\] solver: 'daqp' with formulation = 'sparse'.*'osqp'"):
        recipe_with(controller={"mpc": {"formulation": "sparse"}})
    recipe_with(controller={"mpc": {"formulation": "sparse", "solver": "osqp"}})


def test_daqp_is_the_default_of_every_mpc():
    r = load_recipe()
    assert {r.controller(name).solver for name in ("mpc", "mpc_robust", "nmpc")} == {"daqp"}


#: (controller, scenario, seconds, OSQP tolerance, the largest command difference rpm, mm): OSQP
#: at a tighter tolerance than the recipe's, so that the difference is the solvers' precision
AGREEMENT = [
    ("mpc", "fig29", 30.0, 1e-7, 0.05, 1e-4),
    ("mpc", "fig22", 20.0, 1e-7, 0.05, 1e-4),
    ("mpc_robust", "fig26", 20.0, 1e-6, 0.5, 1e-3),
    ("nmpc", "fig22", 20.0, 1e-7, 0.05, 1e-3),
]


@pytest.mark.parametrize(("name", "scenario", "seconds", "eps", "d_rpm", "d_mm"), AGREEMENT)
def test_both_solvers_weld_the_same(name, scenario, seconds, eps, d_rpm, d_mm):
    r = load_recipe()
    sc = SCENARIOS[scenario].with_duration(seconds)
    runs = {}
    for solver in ("daqp", "osqp"):
        prm = dataclasses.replace(r.controller(name), solver=solver, eps_abs=eps, eps_rel=eps, max_iter=20000)
        runs[solver] = simulate(r, sc, CONTROLLERS[name](r, prm))
    a, b = runs["daqp"], runs["osqp"]
    assert a.metrics.fallback_steps == b.metrics.fallback_steps == 0
    assert np.abs(a.trace["rpm_cmd"] - b.trace["rpm_cmd"]).max() <= d_rpm
    assert np.abs(a.trace["z_cmd_mm"] - b.trace["z_cmd_mm"]).max() <= d_mm
    assert a.metrics.iae_T == pytest.approx(b.metrics.iae_T, rel=1e-3)
    assert a.metrics.iae_F == pytest.approx(b.metrics.iae_F, rel=1e-3)
