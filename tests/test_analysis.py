"""Margins of the paper's controller with exact delays, cross-checked against python-control."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from fswmpc.analysis import analyze_loop, analyze_paper_controller, crossover_map, integral_loops, max_stable_crossover


def test_paper_margins(recipe):
    res = analyze_paper_controller(recipe)
    T, F = res["temperature"], res["force"]
    assert T.gain_margin_db == pytest.approx(13.0, abs=0.5)
    assert T.phase_margin_deg == pytest.approx(70.0, abs=2.0)
    assert T.bandwidth_hz == pytest.approx(0.2, abs=0.03)
    assert F.phase_margin_deg == pytest.approx(84.0, abs=3.0)
    assert F.bandwidth_hz == pytest.approx(0.1, abs=0.02)
    # The exact force gain margin is not the paper's 7 dB (see docs/reproduction.md).
    assert 9.0 < F.gain_margin_db < 10.5
    assert T.stable and F.stable


@pytest.mark.parametrize("loop", ["temperature", "force"])
def test_exact_margins_agree_with_high_order_pade(recipe, loop):
    L = integral_loops(recipe.model, recipe.controller("integral"))[loop]
    exact = analyze_loop(L, loop)
    gm, pm, _, wpc, wgc = control.stability_margins(L.pade_tf(12))[:5]
    assert 20 * math.log10(gm) == pytest.approx(exact.gain_margin_db, abs=0.05)
    assert pm == pytest.approx(exact.phase_margin_deg, abs=0.05)
    assert wgc / (2 * math.pi) == pytest.approx(exact.crossover_hz, rel=1e-3)
    assert wpc / (2 * math.pi) == pytest.approx(exact.phase_crossover_hz, rel=1e-3)


def test_low_order_pade_is_visibly_different(recipe):
    """The reason exact delays are used: a 1st-order Pade misstates the temperature gain margin."""
    L = integral_loops(recipe.model, recipe.controller("integral"))["temperature"]
    gm1 = 20 * math.log10(control.stability_margins(L.pade_tf(1))[0])
    assert abs(gm1 - analyze_loop(L).gain_margin_db) > 0.3


def test_doubling_the_gain_past_the_margin_destabilises(recipe):
    L = integral_loops(recipe.model, recipe.controller("integral"))["temperature"]
    gm = analyze_loop(L).gain_margin_db
    assert analyze_loop(L.scaled(10 ** (0.95 * gm / 20))).stable
    assert not analyze_loop(L.scaled(10 ** (1.05 * gm / 20))).stable


def test_crossover_map_trends(recipe):
    delays = np.array([0.05, 0.15, 0.3])
    fns = np.array([0.5, 0.7, 3.1])
    m = crossover_map(recipe.model, delays, fns)
    c = m.crossover_hz
    assert np.all(np.isfinite(c))
    assert np.all(np.diff(c[:, :2], axis=0) < 0)  # robot-like fn: more delay, lower crossover
    # the robot corner (0.7 Hz, 0.3 s) is far slower than the CNC-mill corner (3.1 Hz, small delay)
    assert c[-1, 1] < 0.5 * c[0, -1]
    assert c[-1, 1] == pytest.approx(max_stable_crossover(recipe.model)[1])
    # no delay and a high natural frequency: the phase never reaches -180 deg
    assert math.isinf(max_stable_crossover(recipe.model.replace(Td_F=0.0, fn_hz=3.0))[0])
    kc, _ = max_stable_crossover(recipe.model)
    L = integral_loops(recipe.model, recipe.controller("integral"))["force"]
    assert kc == pytest.approx(recipe.controller("integral").Kc_F * 10 ** (analyze_loop(L).gain_margin_db / 20))
