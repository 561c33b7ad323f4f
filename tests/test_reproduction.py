"""The simulated paper controller reproduces the paper's own simulation (ripple and noise included)."""

from __future__ import annotations

import pytest

from fswmpc.loop import simulate
from fswmpc.scenarios import SCENARIOS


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


def test_fig29_calibration(recipe):
    """No control: ~80 degC fall (ramp included); the paper's controller: a ~27 degC dip."""
    sc = SCENARIOS["fig29"]
    none = simulate(recipe, sc.with_loops("none"), "integral")
    tr = none.trace
    fall = tr["T_degC"][tr["t_s"] < 3.0].mean() - tr["T_degC"].min()
    assert 70.0 < fall < 85.0
    m = simulate(recipe, sc, "integral").metrics
    assert m.max_abs_err_T == pytest.approx(27.0, abs=3.0)
    assert 1.0 < m.time_outside_T_s < 3.0
    assert m.rpm_cmd_max < recipe.limits.rpm_max  # compensable inside 1700-2900 rpm
    assert m.max_abs_err_F < 250.0


def test_fig20_open_loop_z_step(recipe):
    res = simulate(recipe, SCENARIOS["fig20"], "integral")
    tr = res.trace
    before = tr["t_s"] < 19.0
    after = tr["t_s"] > 30.0
    dF = tr["F_true_N"][after].mean() - tr["F_true_N"][before].mean()
    dT = tr["T_true_degC"][after].mean() - tr["T_true_degC"][before].mean()
    assert dF == pytest.approx(250.0, rel=0.02)  # 0.5 mm at 500 N/mm
    assert dT == pytest.approx(5.0, rel=0.05)  # through Kp_W: 250 N -> 125 rpm-eq -> 5 degC
