"""Delay-aware MPC: the QP CasADi derives, the observer, the safe fallback, the acceptance."""

from __future__ import annotations

import dataclasses

import numpy as np
import osqp
import pytest

from fswmpc.controllers import make_controller
from fswmpc.controllers.mpc import MPCController, build_qp, move_block_lengths
from fswmpc.controllers.mpc.handover import SofteningRule, SofteningWatch
from fswmpc.controllers.observer import (
    DisturbanceObserver,
    augment_input_disturbances,
    kalman_gain,
)
from fswmpc.loop import simulate
from fswmpc.measurement import Measurement
from fswmpc.models.discrete import discretize
from fswmpc.recipe import MPCParams
from fswmpc.scenarios import SCENARIOS
from fswmpc.schema import ConfigError
from fswmpc.signals import Profile
from tests.closed_loop_runs import paper_recipe, recipe_with, run


def qp_vectors(qp, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v = qp.M @ p + qp.c
    n, m = qp.n, qp.m
    q, lo, hi = v[:n], v[n : n + m].copy(), v[n + m :].copy()
    lo[qp.l_inf] = -np.inf
    hi[qp.u_inf] = np.inf
    return q, lo, hi


def random_parameters(qp, rng) -> np.ndarray:
    lay = qp.layout
    p = np.zeros(lay.size)
    p[lay.xa] = 0.2 * rng.standard_normal(lay.nxa)
    p[lay.u_prev] = [40.0, 0.2]
    p[lay.r_T] = 8.0 + rng.standard_normal(lay.Ny)
    p[lay.r_F] = 300.0 + 20 * rng.standard_normal(lay.Ny)
    p[lay.program(0)] = 30.0
    p[lay.program(1)] = 0.1
    p[lay.u_lo] = [-300.0, -3.5]
    p[lay.u_hi] = [900.0, 7.5]
    p[lay.y_hi] = [20.0, 2500.0]
    return p


@pytest.mark.parametrize("steps,moves", [(32, 0), (32, 10), (32, 8), (20, 19), (40, 40), (12, 1)])
def test_move_blocks_cover_the_horizon_short_first(steps, moves):
    b = move_block_lengths(steps, moves)
    assert sum(b) == steps and min(b) >= 1
    assert b[0] == 1 or moves == 1
    assert len(b) == (steps if moves in (0, steps) or moves > steps else moves)


@pytest.mark.parametrize("loops", [(True, True), (True, False), (False, True)])
def test_prediction_in_the_qp_matches_the_model(loops):
    """CasADi's constant part of the ceiling rows is the model's free response, exactly."""
    r = paper_recipe()
    prm, Ts = r.controller("mpc"), r.control_period_s
    qp = build_qp(r.model, prm, r.limits, Ts, *loops)
    p = random_parameters(qp, np.random.default_rng(3))
    _, _, hi = qp_vectors(qp, p)
    lay = qp.layout
    aug = augment_input_disturbances(discretize(r.model, Ts))
    # zero moves: closed loops hold u_prev over the move horizon, then drift with the slope
    x = p[lay.xa].copy()
    ff = -Ts * x[aug.slope]
    y_pred = []
    for j in range(lay.Ny):
        u = np.empty(2)
        for ch in (0, 1):
            if loops[ch]:
                u[ch] = p[lay.u_prev][ch] + max(0, j - lay.Nu + 1) * ff[ch]
            else:
                u[ch] = p[lay.program(ch)][min(j, lay.Nu - 1)]
        x = aug.A @ x + aug.B @ u
        y_pred.append(aug.C @ x)
    y_pred = np.array(y_pred)
    checked = 0
    for i, kind in enumerate(qp.kinds):
        if kind.startswith("ceil"):
            o, j = (int(t) for t in kind[4:].split(":")[:2])
            assert p[lay.y_hi][o] - hi[i] == pytest.approx(y_pred[j, o], rel=1e-9, abs=1e-9)
            checked += 1
    assert checked > 20
    # a ceiling only for a closed loop, and no row inside the delay (nothing can change
    # it): row j is the output j + 1 samples ahead; T answers a command after d_T + 1
    # samples, F (direct feedthrough of its double zero) after d_F
    first = (round(r.model.Td_T / Ts), round(r.model.Td_F / Ts) - 1)
    for o, closed in enumerate(loops):
        rows = [int(k.split(":")[1]) for k in qp.kinds if k.startswith(f"ceil{o}")]
        assert (min(rows) == first[o]) if closed else not rows


@pytest.mark.parametrize("loops", [(True, True), (False, True)])
def test_condensed_and_sparse_forms_give_the_same_move(loops):
    r = paper_recipe()
    Ts = r.control_period_s
    first = {}
    p = None
    for form in ("condensed", "sparse"):
        prm = dataclasses.replace(r.controller("mpc"), formulation=form)
        qp = build_qp(r.model, prm, r.limits, Ts, *loops)
        p = random_parameters(qp, np.random.default_rng(5)) if p is None else p
        q, lo, hi = qp_vectors(qp, p)
        s = osqp.OSQP()
        s.setup(qp.P, q, qp.A, lo, hi, verbose=False, eps_abs=1e-6, eps_rel=1e-6, max_iter=50000)
        s.update_settings(polishing=True, polish_refine_iter=10)
        res = s.solve(raise_error=False)
        assert res.info.status == "solved" and res.info.status_polish == 1
        first[form] = [res.x[i] for i in qp.first if i is not None]
    np.testing.assert_allclose(first["condensed"], first["sparse"], atol=1e-5)


def test_observer_removes_step_and_ramp_disturbances():
    r = paper_recipe()
    Ts = r.control_period_s
    m = discretize(r.model, Ts)
    aug = augment_input_disturbances(m)
    obs = DisturbanceObserver(aug, kalman_gain(aug, [0.3, 20.0], [2.0, 0.002], [50.0, 0.02]))
    x = np.zeros(m.nx)
    u = np.array([25.0, -0.1])
    for k in range(1200):  # 60 s: heat step of -150 rpm at 2 s, surface ramp of 0.1 mm/s from 5 s
        d = np.array([-150.0 if k >= 40 else 0.0, 0.1 * Ts * max(0, k - 100)])
        xh = obs.correct(m.C @ x)
        obs.predict(u)
        x = m.A @ x + m.B @ u + m.E @ d
    assert xh[aug.level][0] == pytest.approx(-150.0, abs=1.0)
    assert xh[aug.slope][1] == pytest.approx(0.1, abs=2e-3)
    # the estimate predicts the measurement: no lasting innovation under a ramp
    assert abs(obs.innovation[1]) < 1.0


def test_undetectable_disturbance_model_is_refused():
    r = paper_recipe()
    aug = augment_input_disturbances(discretize(r.model, r.control_period_s))
    blind = dataclasses.replace(aug, C=np.zeros_like(aug.C))
    with pytest.raises(ValueError, match="not detectable"):
        kalman_gain(blind, [0.3, 20.0], [1.0, 1.0], [1.0, 1.0])


def test_default_recipe_section_matches_documented_defaults():
    assert paper_recipe().controller("mpc") == MPCParams()


@pytest.mark.parametrize(
    "table,where",
    [
        ({"horizon_s": 0.5}, r"\[controller.mpc\] horizon_s"),
        ({"T_ceiling_degC": 540.0}, r"\[controller.mpc\] T_ceiling_degC"),
        ({"F_ceiling_N": 3000.0}, r"\[controller.mpc\] F_ceiling_N"),
        ({"formulation": "dense"}, r"\[controller.mpc\] formulation.*condensed"),
        ({"move_blocks": 99}, r"\[controller.mpc\] move_blocks"),
        ({"weight_move_z": -1.0}, r"\[controller.mpc\] weight_move_z"),
    ],
)
def test_bad_mpc_section_is_a_config_error(table, where):
    with pytest.raises(ConfigError, match=where):
        recipe_with(controller={"mpc": table})


def test_step_reports_solver_statistics():
    res = run("fig25", "mpc")
    ctrl = make_controller("mpc", paper_recipe())
    assert isinstance(ctrl, MPCController)
    assert np.all(np.isfinite(res.trace["solve_ms"]))
    # (a solve may overrun its wall-clock budget when the machine is very busy)
    assert res.metrics.fallback_steps <= 0.02 * len(res.statuses)
    # one step by hand: status, iterations and time of the solve come back
    simulate(paper_recipe(), SCENARIOS["fig25"].with_duration(4.0), ctrl)
    last = ctrl.step(4.0, _meas(ctrl, 4.0))
    assert last.solver_status == "solved" and last.iterations >= 1 and last.solve_ms > 0


def _meas(ctrl: MPCController, t: float, **changes) -> Measurement:
    m = Measurement(t, 550.0, 525.0, 4500.0, ctrl.rpm_last, ctrl.z_last)
    return dataclasses.replace(m, **changes)


class LiveTimedMPC(MPCController):
    """The MPC with its wall-time budget on, as on a live cell (a simulation switches it off)."""

    @property
    def wall_time_limits(self) -> bool:
        return True

    @wall_time_limits.setter
    def wall_time_limits(self, value: bool) -> None:
        pass


def test_solver_failure_falls_back_to_the_paper_law_bumplessly():
    """A QP that cannot be solved in time is answered by the integral law, exactly."""
    r = recipe_with(controller={"mpc": {"time_budget_ms": 1e-6}})
    sc = SCENARIOS["fig25"].with_duration(12.0)
    mpc = simulate(r, sc, LiveTimedMPC(r))
    paper = simulate(r, sc, "integral")
    assert mpc.metrics.fallback_steps == len(mpc.statuses)
    np.testing.assert_allclose(mpc.trace["rpm_cmd"], paper.trace["rpm_cmd"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(mpc.trace["z_cmd_mm"], paper.trace["z_cmd_mm"], rtol=0, atol=1e-12)


def test_a_simulation_has_no_wall_time_budget():
    """The same tiny budget in simulation: no fallback, so results do not depend on the machine's load."""
    r = recipe_with(controller={"mpc": {"time_budget_ms": 1e-6}})
    res = simulate(r, SCENARIOS["fig25"].with_duration(6.0), "mpc")
    assert res.metrics.fallback_steps == 0


def test_iteration_limit_is_reported_and_limits_still_hold():
    # OSQP: DAQP needs 1-2 active-set iterations here, never the least limit allowed (10)
    r = recipe_with(controller={"mpc": {"solver": "osqp", "max_iter": 10, "eps_abs": 1e-9, "eps_rel": 1e-9}})
    ctrl = MPCController(r)
    statuses = []
    orig = ctrl.step

    def step(t, meas):
        res = orig(t, meas)
        statuses.append((res.status, res.solver_status))
        return res

    ctrl.step = step
    res = simulate(r, SCENARIOS["fig29"].with_duration(25.0), ctrl)
    assert ("fallback", "maximum iterations reached") in statuses
    assert res.metrics.limit_violations == 0 and res.metrics.guard_interventions == 0
    assert res.metrics.max_abs_err_T < 30.0  # the fallback still controls


def test_thermocouple_fault_is_ignored_by_the_observer():
    r = paper_recipe()
    res = simulate(r, SCENARIOS["fig29"].with_duration(5.0), ctrl := MPCController(r))
    before = (ctrl.rpm_last, ctrl.z_last)
    for k in range(10):  # a broken thermocouple reads 20 degC, flagged as not ok
        t = 5.0 + k * r.control_period_s
        out = ctrl.step(t, _meas(ctrl, t, T_probe_degC=20.0, F_N=res.trace["F_N"][-1], tc_ok=False))
    assert abs(out.rpm_cmd - before[0]) < 50.0  # a believed 530 degC drop would ramp rpm hard


def test_soft_temperature_ceiling_holds_where_the_paper_law_overheats():
    # asked for 590 degC, above the ceiling (570 degC) where 6061 softens and the
    # simulated process becomes unstable: the MPC stays at its ceiling
    sc = dataclasses.replace(
        SCENARIOS["fig25"],
        name="hot",
        T_ref=Profile.steps((0.0, 550.0), (5.0, 590.0)),
        F_ref=Profile.constant(4500.0),
        duration_s=15.0,
    )
    r = paper_recipe()
    mpc, paper = simulate(r, sc, "mpc"), simulate(r, sc, "integral")
    ceiling = r.controller("mpc").T_ceiling_degC
    assert mpc.trace["T_true_degC"].max() < ceiling + 2.0
    assert paper.trace["T_true_degC"].max() > ceiling + 20.0
    assert mpc.metrics.limit_violations == 0


def test_ceiling_is_a_probe_temperature_also_with_shoulder_feedback():
    # the shoulder runs about 25 degC below the probe: 565 degC there means ~590 at the probe
    sc = dataclasses.replace(
        SCENARIOS["fig25"],
        name="hot-shoulder",
        T_ref=Profile.steps((0.0, 525.0), (5.0, 565.0)),
        F_ref=Profile.constant(4500.0),
        duration_s=12.0,
    )
    r = paper_recipe()
    res = simulate(r, sc, "mpc", feedback="shoulder")
    assert res.trace["T_true_degC"].max() < r.controller("mpc").T_ceiling_degC + 2.0


def test_open_loops_follow_their_programs():
    tr = run("fig22", "mpc").trace  # force only: the spindle keeps 2300 rpm
    assert np.all(tr["rpm_cmd"] == 2300.0)
    tr = run("fig21", "mpc").trace  # temperature only: z* stays at 10.5 mm
    assert np.all(tr["z_cmd_mm"] == 10.5)
    both_open = run("fig20", "mpc").trace["z_cmd_mm"], run("fig20", "integral").trace["z_cmd_mm"]
    np.testing.assert_array_equal(*both_open)


# ---------------------------------------------------------------- acceptance
def test_fig21_tracks_the_sinusoid_without_lag():
    m = run("fig21", "mpc").metrics
    assert abs(m.phase_lag_T_deg) <= 15.0
    assert 0.9 <= m.magnitude_ratio_T <= 1.1


def test_fig29_halves_the_temperature_dip_and_holds_the_force():
    mpc, paper = run("fig29", "mpc").metrics, run("fig29", "integral").metrics
    assert mpc.max_abs_err_T <= 0.5 * paper.max_abs_err_T
    assert mpc.time_outside_T_s <= paper.time_outside_T_s / 3.0
    # force held: never outside the +-250 N band, no worse than the paper's controller
    assert mpc.time_outside_F_s == 0.0
    assert mpc.max_abs_err_F <= paper.max_abs_err_F
    assert mpc.iae_F <= paper.iae_F


def test_fig23b_ramp_leaves_no_lasting_force_error():
    assert run("fig23b", "mpc").metrics.mean_abs_err_F_end < 30.0


#: the plant of the runaway: hotter, stiffer and slower than Table 1
HOT_PLANT = {"Kp_T": 0.06, "K_F": 700.0, "fn_hz": 0.5}


def test_softening_watch_fires_past_the_onset_on_a_force_fall_without_retreat():
    """A force falling by more than a window within 1 s while z* does not retreat: the softening's
    sign, past the onset only; z* backs off to its shallowest command of the last 2 s."""
    r = paper_recipe()
    Ts, onset, window = r.control_period_s, r.material.soften_onset_degC, r.weld.F_window_N

    def feed(T, fall_N, dz_mm, valid=None, z0=10.5):
        watch = SofteningWatch(r, Ts)
        n = 60
        answers = []
        for k in range(n):
            late = max(0, k - (n - 21)) / 20  # the last 21 samples: the change over 1 s
            z = z0 + dz_mm * late - (0.3 if k < 5 else 0.0)  # shallower 2.75 s ago: outside the back-off
            ok = True if valid is None else valid(k)
            answers.append(watch.update(k * Ts, z, z, 4500.0 - fall_N * late, T, ok))
        return answers

    hot = feed(onset + 5.0, 1.2 * window, 0.0)
    first = next(k for k, a in enumerate(hot) if a is not None)
    assert first == 56  # the first sample whose fall over 1 s exceeds a window: 1.2 x 17/20 > 1
    assert hot[-1].z_backoff_mm == pytest.approx(10.5)
    assert "softening" in hot[-1].reason
    plunging = feed(onset + 5.0, 1.2 * window, 0.5)[-1]
    assert plunging is not None and plunging.z_backoff_mm == pytest.approx(10.5)
    assert feed(onset - 0.5, 1.2 * window, 0.5)[-1] is None  # below the onset: the model's own
    assert feed(onset + 5.0, 0.8 * window, 0.5)[-1] is None  # less than a window
    assert feed(onset + 5.0, 1.2 * window, -0.05)[-1] is None  # z* backing off: the force may fall
    assert feed(onset + 5.0, 1.2 * window, 0.0, valid=lambda k: k != 39)[-1] is None  # a gap: no window
    assert SofteningWatch(r, Ts, SofteningRule(fall_windows=np.inf)).fall_N == np.inf


def _bare_mpc(recipe):
    c = make_controller("mpc", recipe)
    c.watch = SofteningWatch(recipe, c.Ts, SofteningRule(fall_windows=np.inf))  # the check off
    return c


def test_the_mpc_hands_over_to_the_paper_law_before_it_runs_away():
    """On the hot, stiff, slow plant fig22's first force step overshoots into the softening; without
    its check the MPC plunges to a runaway. With it, the MPC hands over when the force falls past
    the onset, backs z* off to before the step, and the paper's law holds the force from there."""
    r = recipe_with(plant=HOT_PLANT)
    sc = SCENARIOS["fig22"].with_duration(12.0)
    bare = simulate(r, sc, _bare_mpc(r))
    assert bare.verdict.runaway  # the bar
    c = make_controller("mpc", r)
    said: list[str | None] = []
    step = c.step

    def recording_step(t_s, meas):
        out = step(t_s, meas)
        said.append(out.solver_status)
        return out

    c.step = recording_step
    res = simulate(r, sc, c)
    assert not res.verdict.runaway
    i = next(i for i, t in enumerate(res.terms) if t["handed_over"] == 1.0)
    assert res.trace["t_s"][i] == pytest.approx(6.0)  # the step at 5 s, the softening 1 s later
    assert set(res.statuses[i:]) == {"fallback"} and res.metrics.fallback_steps == len(res.statuses) - i
    assert all(w.startswith("handed over to the paper's law at 6.00 s: softening") for w in said[i:])
    assert "z* backs off" in said[i] and "z* backs off" not in said[-1]
    z = res.trace["z_cmd_mm"]
    assert c.handover.z_backoff_mm < r.operating_point.z_mm + 0.1  # back to before the step
    assert z[i:].max() <= z[i - 1] + 1e-9  # no plunge after the hand-over
    assert np.isclose(z[i:], c.handover.z_backoff_mm).sum() >= 40  # waits there 2 s
    T, F = res.trace["T_true_degC"], res.trace["F_true_N"]
    assert np.nanmax(T[i + 40 :]) < r.material.soften_onset_degC  # out of the softening for good
    assert abs(F[-20:].mean() - 4500.0) < 200.0  # the paper's law on its way to the set-point


def test_nominal_plants_never_hand_over():
    """The check never fires on the paper's plant (the hottest scenario, fig26, peaks at ~567 degC)."""
    for name in ("fig20", "fig21", "fig22", "fig23b", "fig25", "fig26", "fig29"):
        res = run(name, "mpc")
        assert res.metrics.fallback_steps == 0, name
        assert not any(t["handed_over"] for t in res.terms), name
