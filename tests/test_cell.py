"""The simulated cell: whole-cell delays equal Table 1, sensor rates and ripple as in the paper."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lsim

from fswmpc.models.simulated_cell import SimulatedCell
from fswmpc.process import force_state_space, temperature_state_space
from fswmpc.recipe.delays import delay_budget
from fswmpc.scenarios import SCENARIOS
from fswmpc.signals import Profile

QUIET = {
    "T_ripple_probe_degC": 0.0,
    "T_ripple_shoulder_degC": 0.0,
    "F_ripple_N": 0.0,
    "T_noise_degC": 0.0,
    "F_noise_N": 0.0,
}


def _step_run(recipe, t_step: float, rpm_step: float, z_step: float, duration: float = 4.0):
    cell = SimulatedCell(recipe, SCENARIOS["fig20"], horizon_s=duration)
    op = cell.op
    t, T, F = [], [], []
    for k in range(int(duration / recipe.control_period_s)):
        tk = k * recipe.control_period_s
        cell.advance_to(tk)
        m = cell.measure(tk)
        t.append(tk)
        T.append(m.T_probe_degC - op.T_degC)
        F.append(m.F_N - op.F_N)
        on = tk >= t_step - 1e-9
        cell.command(tk, op.rpm + rpm_step * on, op.z_mm + z_step * on)
    return np.array(t), np.array(T), np.array(F)


def _model_step(A, B, C, D, amplitude, t):
    tf = np.linspace(0, t[-1], 20001)
    _, y, _ = lsim((A, B, C, D), np.full_like(tf, amplitude), tf)
    return tf, y


def _delay_estimate(t, y, tm, ym, t_step):
    """Shift that best aligns the measured step with the delay-free model response."""
    shifts = np.arange(0.0, 0.8, 0.001)
    cost = [np.sum((y - np.interp(t - t_step - s, tm, ym, left=0.0)) ** 2) for s in shifts]
    return shifts[int(np.argmin(cost))]


@pytest.mark.parametrize("loop", ["T", "F"])
def test_command_to_measurement_delay_equals_table1(make_recipe, loop):
    """Averaged over both robot-tick phases, the cell's delay is Td (not Td plus extra latencies)."""
    recipe = make_recipe(cell=QUIET)
    est = []
    for t_step in (1.0, 1.05):  # even and odd control ticks wait 25 / 75 ms for the robot
        if loop == "T":
            t, y, _ = _step_run(recipe, t_step, 100.0, 0.0)
            tm, ym = _model_step(*temperature_state_space(recipe.model), 100.0, t)
        else:
            t, _, y = _step_run(recipe, t_step, 0.0, 0.5)
            tm, ym = _model_step(*force_state_space(recipe.model), 0.5, t)
        est.append(_delay_estimate(t, y, tm, ym, t_step))
    Td = recipe.model.Td_T if loop == "T" else recipe.model.Td_F
    assert abs(est[1] - est[0]) == pytest.approx(0.05, abs=0.012)  # the robot's two waits
    assert np.mean(est) == pytest.approx(Td, abs=0.01)


def test_delay_budget_parts(recipe):
    b = delay_budget(recipe, "T")
    assert b.total_s == 0.4
    assert b.link_s + b.robot_wait_s + b.filter_s + b.transport_s == pytest.approx(0.4)
    assert b.robot_wait_s == pytest.approx(0.05)
    assert b.filter_s == pytest.approx(0.015 + 0.5 / 333.0)  # half a revolution + half a sample


def test_sensor_rates_and_ripple(recipe):
    cell = SimulatedCell(recipe, SCENARIOS["fig20"], horizon_s=3.0)
    cell.advance_to(3.0)
    t, probe, shoulder, angle = cell.thermocouple_samples(1.0, 3.0)
    tf, F = cell.force_samples(1.0, 3.0)
    assert np.median(np.diff(t)) == pytest.approx(1 / 333.0, rel=1e-6)
    assert np.median(np.diff(tf)) == pytest.approx(1 / 2500.0, rel=1e-6)
    # steady state: the spread is the ripple at spindle frequency (+ noise)
    assert (probe.max() - probe.min()) / 2 == pytest.approx(6.0, abs=1.6)
    assert (shoulder.max() - shoulder.min()) / 2 == pytest.approx(3.0, abs=1.6)
    assert (F.max() - F.min()) / 2 == pytest.approx(750.0, abs=150.0)
    assert shoulder.mean() == pytest.approx(probe.mean() - 25.0, abs=0.5)
    # one spindle revolution per 2*pi of the rotation angle at 2000 rpm
    turns = np.sum(np.diff(angle) < -np.pi)
    assert turns == pytest.approx(2.0 * 2000 / 60, abs=1)
    # the revolution average removes the ripple
    m = cell.measure(3.0)
    assert m.T_probe_degC == pytest.approx(550.0, abs=1.0)
    assert m.F_N == pytest.approx(4000.0, abs=40.0)


def test_softening_lowers_force_near_solidus(recipe):
    import dataclasses

    sc = dataclasses.replace(SCENARIOS["fig20"], heat_rpm=Profile.ramp((0.0, 0.0), (1.0, 900.0)))
    cell = SimulatedCell(recipe, sc, horizon_s=6.0)
    cell.advance_to(6.0)
    tr = cell.truth()
    assert tr["T_degC"][-1] > recipe.material.soften_onset_degC
    assert tr["F_N"][-1] < 4000.0 - 500.0  # softer material, same z*


def test_open_ended_run_grows(recipe):
    cell = SimulatedCell(recipe, SCENARIOS["fig20"], horizon_s=0.5)
    for k in range(60):
        cell.command(k * 0.05, 2000.0, 10.5)
        cell.advance_to(k * 0.05)
    m = cell.measure()
    assert m.t_s == pytest.approx(2.95)
    assert m.T_probe_degC == pytest.approx(550.0, abs=3.0)
