"""Multi-stage MPC: scenarios, the shared state layout, the QP's structure, the closed loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fswmpc.controllers import CONTROLLERS, make_controller
from fswmpc.controllers.mpc import build_qp, scenario_set
from fswmpc.controllers.mpc.scenarios import nominal_set, pad_delay_lines, scenario_models
from fswmpc.loop import simulate
from fswmpc.models.discrete import discretize
from fswmpc.recipe import MPCParams
from fswmpc.robustness.linear import linear_verdict
from fswmpc.scenarios import SCENARIOS
from fswmpc.schema import ConfigError
from tests.closed_loop_runs import paper_recipe, recipe_with
from tests.test_mpc import qp_vectors, random_parameters

#: a small tree (3 scenarios) keeps the tests quick: the nominal and K_F at +-40 %
SMALL = {"robust_keys": ["K_F"]}
WIDE = {"K_F": {"rel": 0.4}, "Kp_T": {"rel": 0.5}, "Td_F": {"rel": 0.25}}


def small_recipe(**ctrl):
    return recipe_with(uncertainty=WIDE, controller={"mpc_robust": {**SMALL, **ctrl}})


def step_response(dm, steps: int) -> np.ndarray:
    x = np.zeros(dm.nx)
    out = []
    for k in range(steps):
        u = np.array([1.0, 0.5]) if k < 10 else np.array([0.0, -0.2])
        x = dm.A @ x + dm.B @ u
        out.append(dm.C @ x)
    return np.array(out)


def test_padded_delay_lines_keep_the_input_output_behaviour():
    r = paper_recipe()
    dm = discretize(r.model, r.control_period_s)
    n_T = sum(n.startswith("uT_in[") for n in dm.state_names)
    n_F = sum(n.startswith("uF_in[") for n in dm.state_names)
    padded = pad_delay_lines(dm, n_T + 3, n_F + 5)
    assert padded.nx == dm.nx + 8
    np.testing.assert_allclose(step_response(padded, 60), step_response(dm, 60), rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="shorten"):
        pad_delay_lines(dm, n_T - 1, n_F)


def test_plants_with_different_delays_share_one_layout():
    r = paper_recipe()
    plants = (r.model, r.model.replace(Td_T=0.55, Td_F=0.2))
    a, b = scenario_models(plants, r.control_period_s)
    # the second plant's temperature line (Td_T 0.55 s) and the nominal's force line (Td_F 0.3 s:
    # 2 samples more than 0.2 s), plus the 4 disturbance states
    assert a.nx == b.nx == discretize(plants[1], r.control_period_s).nx + 2 + 4
    assert a.state_names == b.state_names


def test_scenarios_are_the_corners_and_the_weighted_nominal():
    r = small_recipe(robust_keys=["K_F", "Kp_T", "Kp_Z"], robust_nominal_weight=2.0)
    sc = scenario_set(r, r.controller("mpc_robust"))
    # Kp_Z has no spread (abs 0): no corners of its own
    assert sc.labels == ("nominal", "K_F- Kp_T-", "K_F+ Kp_T-", "K_F- Kp_T+", "K_F+ Kp_T+")
    assert sc.weights == pytest.approx((2 / 6, 1 / 6, 1 / 6, 1 / 6, 1 / 6))
    assert sorted({p.K_F for p in sc.plants[1:]}) == pytest.approx([300.0, 700.0])
    r0 = small_recipe(robust_nominal_weight=0.0)
    assert scenario_set(r0, r0.controller("mpc_robust")).labels == ("K_F-", "K_F+")
    assert scenario_set(r0, r0.controller("mpc")).labels == ("nominal",)  # robust = "off"


def test_one_scenario_is_the_nominal_qp():
    r = paper_recipe()
    args = (r.model, r.controller("mpc"), r.limits, r.control_period_s, True, True)
    a, b = build_qp(*args), build_qp(*args, nominal_set(r.model))
    assert (a.P != b.P).nnz == 0 and (a.A != b.A).nnz == 0
    dense = [m.toarray() if hasattr(m, "toarray") else m for m in (a.M, b.M)]
    np.testing.assert_array_equal(*dense)
    np.testing.assert_array_equal(a.c, b.c)


@pytest.mark.parametrize("robust_horizon_s,robust_slack", [(0.0, "horizon"), (0.3, "row"), (2.0, "horizon")])
def test_moves_are_shared_within_the_robust_horizon(robust_horizon_s, robust_slack):
    r = small_recipe(robust_horizon_s=robust_horizon_s, robust_slack=robust_slack)
    prm = r.controller("mpc_robust")
    sc = scenario_set(r, prm)
    qp = build_qp(r.model, prm, r.limits, r.control_period_s, True, True, sc)
    nb, S = len(qp.blocks), len(sc)
    starts = np.cumsum((0, *qp.blocks[:-1])) * r.control_period_s
    shared = max(1, int(np.sum(starts < robust_horizon_s - 1e-9)))
    assert qp.shared_blocks == shared
    soft = [k for k in qp.kinds if k.startswith(("ceil", "undr"))]
    # slacks: one per soft row, or one per scenario, output and edge (upper: ceiling and band)
    n_slack = len(soft) if robust_slack == "row" else 4 * S
    assert qp.n == 2 * shared + 2 * S * (nb - shared) + n_slack  # moves of both channels + slacks
    assert qp.kinds.count("rate0") == shared + S * (nb - shared)
    assert "slack" not in qp.kinds  # s >= 0 holds at the optimum: no rows that only make active sets degenerate
    for o in (0, 1):
        assert len(qp.slack[o]) == (sum(k.startswith(f"ceil{o}") for k in soft) if robust_slack == "row" else S)


def test_soft_rows_every_stride_th_sample_from_the_first_reachable_and_at_the_end():
    r = small_recipe()
    prm, Ts = r.controller("mpc_robust"), r.control_period_s
    sc = scenario_set(r, prm)
    rows = {}
    for stride in (1, 3):
        qp = build_qp(r.model, dataclasses.replace(prm, robust_band_stride=stride), r.limits, Ts, True, True, sc)
        rows[stride] = {tuple(int(t) for t in k[4:].split(":")) for k in qp.kinds if k.startswith("ceil")}
        assert {k[4:] for k in qp.kinds if k.startswith("undr")} == {k[4:] for k in qp.kinds if k.startswith("ceil")}
    Ny = qp.layout.Ny
    for o in (0, 1):
        for s in range(len(sc)):
            every = sorted(j for oo, j, ss in rows[1] if (oo, ss) == (o, s))
            thinned = sorted(j for oo, j, ss in rows[3] if (oo, ss) == (o, s))
            assert every == list(range(every[0], Ny))  # from the first sample a command reaches
            assert thinned == sorted({*every[::3], Ny - 1})


def test_each_scenario_predicts_with_its_own_model_and_estimate():
    r = small_recipe(robust_keys=["K_F", "Td_F"])
    prm, Ts = r.controller("mpc_robust"), r.control_period_s
    sc = scenario_set(r, prm)
    qp = build_qp(r.model, prm, r.limits, Ts, True, True, sc)
    rng = np.random.default_rng(5)
    p = random_parameters(qp, rng)
    lay = qp.layout
    for o, scale in ((0, 10.0), (1, 300.0)):
        p[lay.band(o, 0)] = -scale * rng.random(lay.Ny)
        p[lay.band(o, 1)] = scale * rng.random(lay.Ny)
    _, lo, hi = qp_vectors(qp, p)
    checked = 0
    for s, aug in enumerate(scenario_models(sc.plants, Ts)):
        x = p[lay.xa_of(s)].copy()
        ff = -Ts * x[aug.slope]
        y = []
        for j in range(lay.Ny):  # zero moves: hold u_prev, then drift with this scenario's slope
            x = aug.A @ x + aug.B @ (p[lay.u_prev] + max(0, j - lay.Nu + 1) * ff)
            y.append(aug.C @ x)
        for i, kind in enumerate(qp.kinds):
            if kind.startswith(("ceil", "undr")) and kind.endswith(f":{s}"):
                o, j, _ = (int(t) for t in kind[4:].split(":"))
                # the band's upper edge (capped at the ceiling when the step fills it) and its lower edge
                bound, side = (
                    (p[lay.band(o, 1)][j], hi[i]) if kind.startswith("ceil") else (p[lay.band(o, 0)][j], lo[i])
                )
                assert bound - side == pytest.approx(y[j][o], rel=1e-9, abs=1e-9)
                checked += 1
    assert checked > 40 * len(sc)


@pytest.mark.parametrize(
    "table,where",
    [
        ({"robust": "tube"}, r"\[controller.mpc_robust\] robust"),
        ({"robust_keys": ["Kp_X"]}, r"\[controller.mpc_robust\] robust_keys\[0\].*not a \[model\] key"),
        ({"robust_keys": ["K_F", "K_F"]}, r"\[controller.mpc_robust\] robust_keys.*twice"),
        (
            {"robust_keys": ["K_F", "Kp_T", "fn_hz", "Td_T", "Td_F", "zeta"]},
            r"\[controller.mpc_robust\] robust_keys.*at most 5",
        ),
        ({"formulation": "sparse"}, r"\[controller.mpc_robust\] formulation.*condensed"),
        ({"robust_horizon_s": 3.0}, r"\[controller.mpc_robust\] robust_horizon_s"),
        ({"robust_nominal_weight": -1.0}, r"\[controller.mpc_robust\] robust_nominal_weight"),
        ({"horizon_s": 0.5}, r"\[controller.mpc_robust\] horizon_s"),
    ],
)
def test_bad_robust_section_is_a_config_error(table, where):
    with pytest.raises(ConfigError, match=where):
        recipe_with(controller={"mpc_robust": table})


def test_robust_is_off_for_mpc_and_on_for_mpc_robust():
    r = paper_recipe()
    assert r.controller("mpc").robust == "off"
    robust = dataclasses.asdict(r.controller("mpc_robust"))
    nominal = dataclasses.asdict(MPCParams())
    differ = {k for k in robust if robust[k] != nominal[k]}
    assert differ == {  # as documented
        "robust",
        "weight_slack",
        "eps_abs",
        "eps_rel",
        "max_iter",
        "robust_nominal_weight",
        "robust_band_stride",
        "robust_horizon_s",
        "robust_band_T_degC",
        "weight_F",
        "weight_move_z",
        "weight_slack_F",
        "obs_heat_level_rpm",
        "obs_heat_slope_rpm",
    }
    assert robust["robust"] == "multistage"
    assert "mpc_robust" in CONTROLLERS
    with pytest.raises(ConfigError, match=r"\[controller.mpc\] formulation"):
        recipe_with(controller={"mpc": {"robust": "multistage", "formulation": "sparse"}})


def test_robust_mpc_on_the_nominal_plant_tracks_like_the_mpc():
    r = small_recipe()
    sc = SCENARIOS["fig25"].with_duration(12.0)
    nominal = simulate(r, sc, "mpc").metrics
    robust = simulate(r, sc, make_controller("mpc_robust", r)).metrics
    assert robust.fallback_steps == 0 and robust.limit_violations == 0
    assert robust.iae_T <= 1.5 * nominal.iae_T
    assert robust.iae_F <= 1.5 * nominal.iae_F


def test_linear_closed_loop_covers_every_scenario_observer():
    r = small_recipe()
    v = linear_verdict(r, "mpc_robust", r.model)
    assert v.stable and v.damping > 0.05
    # the robust law differs from the nominal one (the corners pull the first move)
    assert v != linear_verdict(r, "mpc", r.model)


def test_bands_lie_between_the_output_now_and_the_set_points_ahead():
    r = small_recipe()
    ctrl = make_controller("mpc_robust", r)
    lay = build_qp(r.model, ctrl.params, r.limits, r.control_period_s, True, True, ctrl.scenarios).layout
    p = np.zeros(lay.size)
    Ny = lay.Ny
    p[lay.r_F] = np.where(np.arange(Ny) >= 10, 500.0, 0.0)  # a force step 11 samples ahead
    p[lay.r_T] = -5.0
    p[lay.y_hi] = [20.0, 450.0]
    ctrl._y[:] = (1.0, 30.0)
    ctrl._fill_bands(p, lay)
    h = round(ctrl.params.ref_smoothing_s / (2 * r.control_period_s))
    mT, mF = ctrl.params.robust_band_T_degC, ctrl.params.robust_band_F_N
    np.testing.assert_allclose(p[lay.band(0, 0)], -5.0 - mT)
    np.testing.assert_allclose(p[lay.band(0, 1)], 1.0 + mT)
    lo_F, hi_F = p[lay.band(1, 0)], p[lay.band(1, 1)]
    np.testing.assert_allclose(lo_F[:10], 0.0 - mF)  # the set-point before the step is the lower
    np.testing.assert_allclose(lo_F[10:], 30.0 - mF)  # after it, the output now
    # the upper edge follows the step h samples early (the reference ramp), capped at the ceiling
    np.testing.assert_allclose(hi_F[: 10 - h], 30.0 + mF)
    np.testing.assert_allclose(hi_F[10 - h :], 450.0)


#: the robust MPC's acceptance: the corners of these spreads
ACCEPTANCE_SPREAD = {"Kp_T": {"rel": 0.5}, "K_F": {"rel": 0.4}, "fn_hz": {"rel": 0.3}, "Td_T": {"rel": 0.25}}


@pytest.mark.parametrize("K_F_end", [-1, 1])
def test_unconstrained_law_is_stable_where_the_nominal_mpc_is_not(K_F_end):
    """Kp_T and the temperature delay both at their upper ends: the nominal MPC's own observer
    follows a heat drift into an oscillation; the robust MPC's defaults (a level-following observer)
    keep its unconstrained law damped, with every loop set. The bands cannot do it: soft rows
    only bound such an oscillation to their width."""
    r = recipe_with(uncertainty=ACCEPTANCE_SPREAD)
    m = r.model
    plant = m.replace(Kp_T=1.5 * m.Kp_T, Td_T=1.25 * m.Td_T, K_F=(1 + 0.4 * K_F_end) * m.K_F, fn_hz=0.7 * m.fn_hz)
    assert linear_verdict(r, "mpc", plant, (True, False)).damping < 0  # the nominal law grows
    for loops in ((True, True), (True, False), (False, True)):
        assert linear_verdict(r, "mpc_robust", plant, loops).damping > 0.05, loops


@pytest.mark.parametrize("name", ["mpc", "mpc_robust"])
def test_force_slacks_cost_weight_slack_F(name):
    """A force ceiling or band violation costs weight_slack_F (0: weight_slack), a temperature one weight_slack."""
    for w_F, expected in ((0.0, 300.0), (2000.0, 2000.0)):
        r = recipe_with(uncertainty=WIDE, controller={name: {**SMALL, "weight_slack": 300.0, "weight_slack_F": w_F}})
        prm = r.controller(name)
        sc = scenario_set(r, prm)
        qp = build_qp(r.model, prm, r.limits, r.control_period_s, True, True, sc if len(sc) > 1 else None)
        diag = qp.P.diagonal()  # d^2/ds^2 of w s^2
        np.testing.assert_allclose(diag[qp.slack[0]], 2 * 300.0)
        np.testing.assert_allclose(diag[qp.slack[1]], 2 * expected)


def test_corner_study_sorts_failures_by_the_loop_they_are_in():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "studies"))
    from robust_mpc_corners import corner_plants, failed_outputs, open_output_only

    def row(scenario, T, F, fallbacks=0, F_process=3.0):
        out = {"plant": "nominal", "scenario": scenario, "mpc_robust.fallback_steps": fallbacks}
        out |= {"mpc_robust.limit_violations": 0, "integral.max_abs_err_T": 10.0, "integral.max_abs_err_F": 500.0}
        out |= {"integral.max_abs_err_T_process": 9.5, "integral.max_abs_err_F_process": 4.0}
        out |= {"mpc_robust.max_abs_err_T_process": T - 0.5, "mpc_robust.max_abs_err_F_process": F_process}
        return out | {"mpc_robust.max_abs_err_T": T, "mpc_robust.max_abs_err_F": F}

    assert failed_outputs(row("fig22", 9.0, 400.0)) == []
    assert failed_outputs(row("fig22", 11.0, 400.0)) == ["T"]
    assert open_output_only(row("fig22", 11.0, 400.0))  # force loop only: T is the open loop's output
    assert not open_output_only(row("fig22", 11.0, 501.0))
    assert not open_output_only(row("fig25", 11.0, 400.0))  # both loops closed
    assert open_output_only(row("fig21", 9.0, 501.0))  # temperature loop only
    assert not open_output_only(row("fig21", 9.0, 501.0, fallbacks=1))
    # the same rows judged on the process's own outputs: the measured force excess was the noise's
    assert failed_outputs(row("corner", 9.0, 501.0), "process") == []
    assert failed_outputs(row("corner", 9.0, 501.0, F_process=5.0), "process") == ["F"]
    assert failed_outputs(row("fig22", 11.0, 400.0), "process") == ["T"]
    assert failed_outputs(row("fig22", 9.0, 400.0, fallbacks=2), "process") == ["fallback"]
    plants = corner_plants(paper_recipe().model)
    assert len(plants) == 33 and len(corner_plants(paper_recipe().model, delays_together=True)) == 17
    model = paper_recipe().model
    narrow = corner_plants(model, spreads={"Kp_T": 0.2, "K_F": 0.1, "fn_hz": 0.15, "Td_T": 0.15, "Td_F": 0.15})
    assert narrow["Kp_T+ K_F- fn_hz+ Td_T- Td_F+"] == pytest.approx(
        {"Kp_T": 1.2 * model.Kp_T, "K_F": 0.9 * model.K_F, "fn_hz": 1.15 * model.fn_hz}
        | {"Td_T": 0.85 * model.Td_T, "Td_F": 1.15 * model.Td_F}
    )


@pytest.mark.parametrize("flag", ["--mpc-robust", "--integral"])
@pytest.mark.parametrize("bad", ["weight_F=10,weight_move_z=300", "weight_F", "=10"])
def test_corner_study_names_a_malformed_override_and_the_separator(flag, bad, capsys):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "studies"))
    from robust_mpc_corners import main

    with pytest.raises(SystemExit) as exc:
        main(["--scenarios", "fig22", flag, bad])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert flag in err and repr(bad) in err and "';'" in err


def test_corner_study_prints_the_steps_of_the_paper_law_it_is_given(capsys):
    """``--integral`` overrides reach the paper's controller, and ``--steps`` reports its first step:
    a larger Kc_F arrives sooner (a smaller first-step IAE than the recipe's)."""
    import re
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "studies"))
    from robust_mpc_corners import main

    iae = {}
    for kc in ("0.001", "0.0013"):
        args = ["--scenarios", "fig22", "--plants", "nominal", "--controllers", "integral,mpc", "--steps"]
        assert main([*args, "--integral", f"Kc_F={kc}"]) == 0
        out = capsys.readouterr().out
        line = next(ln for ln in out.splitlines() if "fig22   F integral" in ln)
        iae[kc] = float(re.search(r"first step IAE\s+([\d.]+) \(([\d.]+)x mpc's\)", line).group(1))
        assert "error 9-10 s after a step up to" in line
    assert iae["0.0013"] < 0.9 * iae["0.001"]


@pytest.mark.parametrize("loops", [(True, True), (False, True)])
def test_the_qp_per_scenario_weight_recombines_into_the_qp_built_with_those_weights(loops):
    """P and q are linear in the scenario weights: the parts of a QP built with one set of weights
    give, for another set, exactly the QP built with that one (the rows do not change)."""
    r5 = small_recipe(robust_nominal_weight=5.0, robust_weights="adaptive")
    r30 = small_recipe(robust_nominal_weight=30.0, robust_weights="adaptive")
    qps = []
    for r in (r5, r30):
        prm = r.controller("mpc_robust")
        qps.append(build_qp(r.model, prm, r.limits, r.control_period_s, *loops, scenario_set(r, prm)))
    a, b = qps
    w_a, w_b = np.array(a.scenarios.weights), np.array(b.scenarios.weights)
    assert not np.allclose(w_a, w_b)
    wp = a.weight_parts
    np.testing.assert_allclose(wp.P0 + w_b @ wp.P_s, b.P.data, rtol=1e-10, atol=1e-10)
    assert (a.A != b.A).nnz == 0
    p = random_parameters(a, np.random.default_rng(3))
    q_a, lo_a, hi_a = qp_vectors(a, p)
    q_b, lo_b, hi_b = qp_vectors(b, p)
    np.testing.assert_allclose(q_a + wp.q_offset(p, w_b - w_a), q_b, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(lo_a, lo_b)
    np.testing.assert_array_equal(hi_a, hi_b)


def _weights_over(recipe, scenario, duration_s):
    ctrl = make_controller("mpc_robust", recipe)
    seen = []
    step = ctrl.step

    def record(t_s, meas):
        res = step(t_s, meas)
        seen.append(ctrl.weights.copy())
        return res

    ctrl.step = record
    m = simulate(recipe, SCENARIOS[scenario].with_duration(duration_s), ctrl).metrics
    return ctrl, np.array(seen), m


@pytest.mark.parametrize("K_F_end, label", [(0.6, "K_F-"), (1.4, "K_F+"), (1.0, "nominal")])
def test_adaptive_weights_find_the_scenario_the_plant_is(K_F_end, label):
    """fig22's force steps show the plant's stiffness: the weight goes to the scenario whose filter
    predicts the force, and every scenario keeps its share of the fixed weights."""
    base = small_recipe(robust_weights="adaptive")
    r = dataclasses.replace(base, plant=base.model.replace(K_F=base.model.K_F * K_F_end))
    ctrl, w, m = _weights_over(r, "fig22", 12.0)
    assert m.fallback_steps == 0 and m.limit_violations == 0
    i = ctrl.scenarios.labels.index(label)
    assert w[-1][i] > 0.6, (ctrl.scenarios.labels, w[-1])
    prior = np.array(ctrl.scenarios.weights)
    assert np.all(w >= r.controller("mpc_robust").robust_adapt_prior * prior - 1e-12)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    fixed = small_recipe()  # the same plant with the fixed weights: they never move
    ctrl_f, w_f, _ = _weights_over(dataclasses.replace(fixed, plant=r.plant), "fig22", 6.0)
    np.testing.assert_array_equal(w_f, np.tile(prior, (len(w_f), 1)))


def test_adaptive_weights_need_the_multistage_mpc():
    with pytest.raises(ConfigError, match=r"\[controller.mpc\] robust_weights.*multistage"):
        recipe_with(controller={"mpc": {"robust_weights": "adaptive"}})


def _study():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "studies"))
    import robust_mpc_corners

    return robust_mpc_corners


def test_corner_study_two_dof_law_feeds_the_step_forward_at_its_gain_and_integrates_the_rest():
    """The study's two-degree-of-freedom paper's law: after the ramp, z* holds the force step
    over ``gain`` K_F as feedforward, and the integrator closes the rest (the force arrives)."""
    study = _study()
    from fswmpc.loop import simulate
    from fswmpc.metrics import step_responses

    r = paper_recipe()
    sc = SCENARIOS["fig22"].with_duration(19.0)  # the first step only
    law = study.TwoDofIntegral(r, study.TwoDof(gain=1.4, ramp_s=1.5))
    run = simulate(r, sc, law)
    t, z_ff = run.trace.column("t_s"), run.trace.column("z_ff_mm")
    assert abs(z_ff[t < 4.9]).max() < 1e-12
    np.testing.assert_allclose(z_ff[t > 6.6], 500.0 / (1.4 * r.model.K_F), rtol=1e-9)
    (first,) = step_responses(run.trace, "F")
    assert first.err_after_process < 10.0  # within 10 N 9-10 s after the step: the integrator closed the rest
    assert first.overshoot_process < 20.0


def test_corner_study_peak_past_the_farthest_set_point_is_the_excursion_beyond_the_largest_step():
    from types import SimpleNamespace

    from fswmpc.trace import Trace

    study = _study()
    t = np.arange(0.0, 8.0, 0.05)
    ref = np.select([t < 2, t < 4, t < 6], [4000.0, 4500.0, 4000.0], 3500.0)
    true = ref.copy()
    true[(t >= 2) & (t < 4)] = 4495.0  # short of 4500
    true[t >= 6] = 3502.0  # 498 N from the start: the largest excursion, 2 N short of the 500 N step
    true[t < 1] = 3000.0  # before the scored window: not counted
    cols = {"t_s": t, "F_ref_N": ref, "F_true_N": true}
    tr = Trace(cols, SimpleNamespace(settle_s=1.0), recipe=None)
    assert study._peak_past_farthest(tr, "F") == pytest.approx(-2.0)
    true[t >= 6] = 3460.0
    assert study._peak_past_farthest(Trace(cols, SimpleNamespace(settle_s=1.0), None), "F") == pytest.approx(40.0)


def test_corner_study_oracle_takes_each_plants_own_gain_delay_and_period():
    study = _study()
    model = paper_recipe().model
    plant = model.replace(K_F=0.6 * model.K_F, Td_F=1.25 * model.Td_F, fn_hz=0.7 * model.fn_hz)
    st = study.TwoDof(oracle=True, Kc_F_scale=0.8).for_plant(model, plant)
    assert (st.gain, st.Td_F_scale, st.ramp_s, st.Kc_F_scale) == pytest.approx((0.6, 1.25, 1 / plant.fn_hz, 0.8))
    assert study.TwoDof(gain=1.2).for_plant(model, plant) == study.TwoDof(gain=1.2)


def test_on_a_soft_plant_a_force_that_arrives_makes_the_larger_open_temperature():
    """fig22's open temperature rides on the force: on K_F -40 % the paper's law is still short of
    its farthest set-point when the step ends, so the oracle law, whose force arrives without
    overshoot, has the larger worst temperature error, though it tracks the force better."""
    study = _study()
    r = recipe_with(plant={"K_F": 0.6 * paper_recipe().model.K_F})
    sc = SCENARIOS["fig22"].with_duration(20.0)  # the first step, to 4500 N, held 15 s
    oracle = study.TwoDof(oracle=True).for_plant(r.model, r.plant)
    runs = {
        "integral": simulate(r, sc, make_controller("integral", r)),
        "oracle": simulate(r, sc, study.TwoDofIntegral(r, oracle)),
    }
    past = {k: study._peak_past_farthest(run.trace, "F") for k, run in runs.items()}
    assert past["integral"] < -2.0 and -1.0 < past["oracle"] < 5.0  # short by more than 2 N; within 1 N
    assert runs["oracle"].metrics.iae_F < 0.8 * runs["integral"].metrics.iae_F
    assert runs["oracle"].metrics.max_abs_err_T_process > runs["integral"].metrics.max_abs_err_T_process


def test_corner_study_judges_the_candidate_it_is_given(capsys):
    """``--candidate integral_2dof`` judges the study's law against the paper's, and a faster
    feedforward (gain 1, 1 s ramp) arrives sooner than the paper's law on the first step."""
    import re

    study = _study()
    args = ["--scenarios", "fig22", "--plants", "nominal", "--controllers", "integral,mpc,integral_2dof"]
    assert study.main([*args, "--candidate", "integral_2dof", "--steps", "--two-dof", "gain=1;ramp_s=1"]) == 0
    out = capsys.readouterr().out
    assert "acceptance 1 (integral_2dof): " in out and "IAE integral_2dof / nominal MPC" in out

    def first_step(c):
        line = next(ln for ln in out.splitlines() if re.match(rf"\s+fig22\s+F {c}\s", ln))
        return float(re.search(r"first step IAE\s+([\d.]+)", line).group(1))

    assert first_step("integral_2dof") < 0.8 * first_step("integral")


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--two-dof", "gain=1;ramp=2"], ["--two-dof", "['ramp']", "ramp_s"]),
        (["--candidate", "integral_2dof"], ["--candidate", "'integral_2dof'", "--controllers"]),
        (["--two-dof", "gain=0"], ["--two-dof", "gain = 0.0", "> 0"]),
        (["--two-dof", "ramp_s=fast"], ["--two-dof", "ramp_s = 'fast'", ">= 0"]),
        (["--two-dof", "oracle=2"], ["--two-dof", "oracle = 2.0", "0 or 1"]),
        (["--spreads", "Kp_T=1.5"], ["--spreads", "'Kp_T': 1.5", "(0, 1)"]),
        (["--spreads", "tau_T=0.2"], ["--spreads", "'tau_T'", "Kp_T, K_F, fn_hz, Td_T, Td_F"]),
    ],
)
def test_corner_study_names_a_bad_candidate_two_dof_setting_or_spread(argv, words, capsys):
    study = _study()
    with pytest.raises(SystemExit) as exc:
        study.main(["--scenarios", "fig22", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err


@pytest.mark.slow
def test_the_multistage_mpc_hands_over_on_a_plant_outside_the_shipped_uncertainty():
    """The plant Kp_T 0.06, K_F 700, fn_hz 0.5 lies outside the shipped [uncertainty] (+-20 %): the
    multi-stage MPC's fig22 ran away there (163.7 degC, 2499 N, no fallback step). Its softening
    check hands the weld over to the paper's law, z* backed off, and the verdict has no runaway."""
    r = recipe_with(plant={"Kp_T": 0.06, "K_F": 700.0, "fn_hz": 0.5})
    res = simulate(r, SCENARIOS["fig22"].with_duration(11.0), "mpc_robust")
    assert not res.verdict.runaway
    i = next(i for i, t in enumerate(res.terms) if t["handed_over"] == 1.0)
    assert set(res.statuses[i:]) == {"fallback"} and set(res.statuses[:i]) <= {"ok", "limited"}
    z, T = res.trace["z_cmd_mm"], res.trace["T_true_degC"]
    assert z[i:].max() <= z[i - 1] + 1e-9 and z[-1] < z[i - 1]
    assert np.nanmax(T) < r.material.solidus_degC
    assert np.nanmax(T[i + 40 :]) < r.material.soften_onset_degC
