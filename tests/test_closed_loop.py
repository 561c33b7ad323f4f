"""The paper's controller in the simulated cell: limits, steady state, decoupling, anti-windup."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fswmpc.controllers.base import Controller, StepResult
from fswmpc.limits import CommandLimiter, count_violations, toward
from fswmpc.loop import simulate
from fswmpc.scenarios import SCENARIOS, get_scenario
from fswmpc.signals import Profile


@pytest.mark.parametrize("name", [*SCENARIOS, "recipe"])
def test_limits_never_exceeded(recipe, name):
    res = simulate(recipe, get_scenario(name, recipe), "integral")
    m = res.metrics
    assert m.limit_violations == 0
    assert m.guard_interventions == 0  # the controller itself stays inside the limits
    L = recipe.limits
    tr = res.trace
    assert L.rpm_min <= tr["rpm_cmd"].min() and tr["rpm_cmd"].max() <= L.rpm_max
    assert np.abs(np.diff(tr["z_cmd_mm"])).max() <= L.z_rate * recipe.control_period_s * (1 + 1e-9)


def test_limits_hold_when_saturating(recipe):
    """Corner with force control only drives z* into its bound; nothing leaves the limits."""
    res = simulate(recipe, SCENARIOS["corner"].with_loops("force"), "integral")
    assert res.metrics.z_cmd_max_mm == pytest.approx(recipe.limits.z_max_mm)
    assert res.metrics.limit_hits > 0
    assert res.metrics.limit_violations == 0


class _Reckless(Controller):
    """Asks for impossible commands; the loop's guard must stop them."""

    name = "reckless"

    def _start(self, t_s, meas):
        pass

    def step(self, t_s, meas):
        return StepResult(5000.0 if int(t_s * 20) % 2 else 0.0, 40.0, "ok")


def test_guard_stops_a_wrong_controller(recipe):
    res = simulate(recipe, SCENARIOS["fig25"].with_duration(5.0), _Reckless(recipe))
    m = res.metrics
    assert m.guard_interventions == len(res.trace["t_s"])
    assert m.limit_violations == 0
    assert count_violations(res.trace["rpm_ctrl"], res.trace["z_ctrl_mm"], recipe.limits, recipe.control_period_s) > 0


def _settled_error(res, t0, t1, key="F"):
    tr = res.trace
    w = (tr["t_s"] >= t0) & (tr["t_s"] < t1)
    if key == "F":
        return np.mean(tr["F_ref_N"][w] - tr["F_true_N"][w])
    return np.mean(tr["T_ref_degC"][w] - tr["T_true_degC"][w])


def test_zero_steady_state_error_after_steps(recipe):
    res = simulate(recipe, SCENARIOS["fig22"], "integral")
    for t_next in (20.0, 35.0, 50.0, 60.0):  # the next step (or the end)
        assert abs(_settled_error(res, t_next - 3.0, t_next)) < 10.0  # N, after a 500 N step
    res = simulate(recipe, SCENARIOS["fig25"], "integral")
    assert abs(_settled_error(res, 37.0, 40.0, "T")) < 0.5  # degC after the 10 degC step


def test_no_overshoot_on_force_steps(recipe):
    res = simulate(recipe, SCENARIOS["fig22"], "integral")
    assert res.metrics.overshoot_F_process < 15.0  # N, over all four 500 N steps


def test_decoupling_reduces_the_temperature_upset_of_a_z_step(make_recipe):
    """Temperature loop on, z* stepped open loop (force loop off): Khat_W cancels the heat from the force."""
    sc = dataclasses.replace(
        SCENARIOS["fig20"], loops="temperature", z_program=Profile.steps((0.0, 10.5), (5.0, 11.5)), duration_s=20.0
    )
    iae, peak = {}, {}
    for Kw in (250.0, 0.0):
        r = make_recipe(controller={"integral": {"Khat_W": Kw}})
        res = simulate(r, sc, "integral")
        tr = res.trace
        dev = np.abs(tr["T_true_degC"] - 550.0)
        iae[Kw] = np.sum(dev[tr["t_s"] > 5.0]) * r.control_period_s
        peak[Kw] = dev.max()
    # 1 mm -> 500 N -> 250 rpm-equivalent -> 10 degC before the loop reacts. The static decoupling
    # acts Td_F = 0.3 s before the force arrives, so it cannot cancel the transient, only shrink it.
    assert peak[0.0] > 9.0
    assert peak[250.0] < 0.9 * peak[0.0]
    assert iae[250.0] < 0.9 * iae[0.0]


def test_bumpless_start_and_open_loops_follow_programs(recipe):
    sc = SCENARIOS["fig21"]
    res = simulate(recipe, sc, "integral")
    tr = res.trace
    assert tr["rpm_cmd"][0] == pytest.approx(2000.0, abs=2.0)
    assert np.all(tr["z_cmd_mm"] == 10.5)  # force loop open: z* follows its program
    res = simulate(recipe, SCENARIOS["fig20"], "integral")
    assert np.all(res.trace["rpm_cmd"] == 2000.0)
    assert res.trace["z_cmd_mm"][-1] == 11.0


def test_anti_windup_recovers_from_saturation(make_recipe):
    """A set-point the spindle cannot reach: once it returns, no wound-up integrator delays recovery."""
    r = make_recipe()
    sc = dataclasses.replace(
        SCENARIOS["fig21"], T_ref=Profile.steps((0.0, 550.0), (2.0, 600.0), (8.0, 550.0)), duration_s=16.0, sine_hz=None
    )
    res = simulate(r, sc, "integral")
    tr = res.trace
    sat = (tr["t_s"] > 4.0) & (tr["t_s"] < 8.0)
    assert np.all(tr["rpm_cmd"][sat] == r.limits.rpm_max)
    back = tr["t_s"] > 8.0 + 0.55  # one delay plus a couple of periods
    assert tr["rpm_cmd"][back].max() < r.limits.rpm_max - 50.0
    assert abs(tr["T_true_degC"][-20:].mean() - 550.0) < 1.0


_finite = st.floats(-1e4, 1e4, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(last=_finite, target=_finite, step=st.floats(0.0, 1e3, allow_nan=False))
def test_toward_gives_a_reachable_target_exactly_and_otherwise_one_step(last, target, step):
    out = toward(last, target, step)
    if last - step <= target <= last + step:
        assert out == target  # bit for bit: what the limiter lets through is the command itself
    else:
        assert out == (last + step if target > last else last - step)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    rpm=st.floats(1000.0, 3500.0),
    z=st.floats(0.0, 25.0),
    prev_rpm=st.floats(1700.0, 2900.0),
    prev_z=st.floats(7.0, 18.0),
)
def test_the_limiter_passes_a_reachable_command_exactly_and_otherwise_one_step_inside_the_bounds(
    recipe, rpm, z, prev_rpm, prev_z
):
    L, Ts = recipe.limits, recipe.control_period_s
    d_rpm, d_z = L.rpm_rate * Ts, L.z_rate * Ts
    r, zz, flags = CommandLimiter(L, Ts).clamp(rpm, z, prev_rpm, prev_z)
    assert L.rpm_min <= r <= L.rpm_max and L.z_min_mm <= zz <= L.z_max_mm
    tol = 1e-12  # the difference's own round-off (17.0 - 0.1 is 16.9 to within a few ulps of 17)
    assert abs(r - prev_rpm) <= d_rpm + tol * prev_rpm and abs(zz - prev_z) <= d_z + tol * prev_z
    reachable = abs(rpm - prev_rpm) <= d_rpm and L.rpm_min <= rpm <= L.rpm_max
    assert (r == rpm) == reachable and flags.rpm_rate == (abs(rpm - prev_rpm) > d_rpm)
    reachable = abs(z - prev_z) <= d_z and L.z_min_mm <= z <= L.z_max_mm
    assert (zz == z) == reachable and flags.z_rate == (abs(z - prev_z) > d_z)
