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


# ---------------------------------------------------------------- per-controller figures (analyze --controller)
def _cli_json(capsys, *args):
    import json

    from fswmpc.cli import main

    assert main(list(args)) == 0
    return json.loads(capsys.readouterr().out)


def test_paper_law_loop_at_a_time_keeps_its_numbers(recipe):
    """With the other loop closed the paper's law keeps its SISO margins (K_pZ = 0), to 0.01."""
    from fswmpc.analysis.controllers import controller_figures

    f = controller_figures(recipe, "integral")
    T, F = f.loops["temperature"], f.loops["force"]
    assert (round(T.gain_margin_db, 2), round(T.phase_margin_deg, 2)) == (13.08, 69.84)
    assert (round(F.gain_margin_db, 2), round(F.phase_margin_deg, 2)) == (9.65, 82.68)
    siso = analyze_paper_controller(recipe)
    for name in ("temperature", "force"):
        assert f.loops[name].bandwidth_hz == pytest.approx(siso[name].bandwidth_hz, rel=1e-6)
        assert 1.0 < f.loops[name].ms < 2.0
    assert f.stable


def test_sensitivity_peak_is_the_inverse_distance_to_minus_one(recipe):
    """Ms bounds the margins from below: GM >= Ms/(Ms-1), PM >= 2 asin(1/(2 Ms))."""
    from fswmpc.analysis.controllers import controller_figures

    for c in ("integral", "smith"):
        for a in controller_figures(recipe, c).loops.values():
            assert 10 ** (a.gain_margin_db / 20) >= a.ms / (a.ms - 1) - 1e-6
            assert a.phase_margin_deg >= math.degrees(2 * math.asin(1 / (2 * a.ms))) - 1e-6


@pytest.mark.parametrize("controller", ["smith", "mpc"])
def test_analyze_controller_json(capsys, controller):
    d = _cli_json(capsys, "analyze", "--controller", controller, "--json")
    assert d["controller"] == controller and d["stable"] is True
    assert d["evaluation"] == ("sampled" if controller == "mpc" else "continuous")
    for loop in ("temperature", "force"):
        a = d["loops"][loop]
        for key in ("gain_margin_db", "phase_margin_deg", "ms", "bandwidth_hz", "crossover_hz"):
            assert isinstance(a[key], float) and math.isfinite(a[key]), (loop, key)
        assert a["gain_margin_db"] > 0 and a["phase_margin_deg"] > 0 and a["ms"] > 1.0


def test_smith_continuous_and_sampled_agree_and_beat_the_paper_law(recipe):
    """The predictor's continuous law and its discrete implementation give close figures (sampling
    costs a little phase), and it buys bandwidth for margin over the paper's law."""
    from fswmpc.analysis.controllers import controller_figures

    c, s = controller_figures(recipe, "smith"), controller_figures(recipe, "smith", "sampled")
    p = controller_figures(recipe, "integral")
    for name in ("temperature", "force"):
        assert s.loops[name].gain_margin_db == pytest.approx(c.loops[name].gain_margin_db, abs=0.3)
        assert s.loops[name].phase_margin_deg == pytest.approx(c.loops[name].phase_margin_deg, abs=1.0)
        assert c.loops[name].bandwidth_hz > 1.3 * p.loops[name].bandwidth_hz
        assert c.loops[name].gain_margin_db < p.loops[name].gain_margin_db


def test_sampled_margin_predicts_the_sampled_stability_limit(recipe):
    """Scaling the MPC's force-loop law by its gain margin puts the sampled loop at the edge:
    the loop at a time and the closed loop's eigenvalues say the same thing."""
    from fswmpc.analysis.controllers import discrete_law, loop_at_a_time, loop_figures, sampled_input_loops

    law, pm, _ = discrete_law(recipe, "mpc")
    Ts = recipe.control_period_s

    def L(w, k=1.0):
        Li = sampled_input_loops(law, pm, Ts, w)
        Li[..., 1, :] *= k  # a gain k on the z* command
        return loop_at_a_time(Li, 1)

    gm = loop_figures(L, "force", 0.999 * math.pi / Ts).gain_margin_db
    k = 10 ** (gm / 20)

    def radius(kk):
        n = pm.nx
        Dk, Ck = law.Dc.copy(), law.Cc.copy()
        Dk[1] *= kk
        Ck[1] *= kk
        A = np.block([[pm.A + pm.B @ Dk @ pm.C, pm.B @ Ck], [law.Bc @ pm.C, law.Ac]])
        assert A.shape[0] == n + law.Ac.shape[0]
        return np.abs(np.linalg.eigvals(A)).max()

    assert radius(0.97 * k) < 1.0 < radius(1.03 * k)


def test_compare_prints_the_frequency_figures_beside_the_table(recipe):
    from fswmpc.commands.compare import format_frequency, frequency_figures

    figs = frequency_figures(recipe, ["integral", "integral_ff", "nmpc"])
    assert figs["nmpc"] is None
    text = format_frequency(figs)
    rows = {line.split()[0]: line.split()[1:] for line in text.splitlines()[1:-1]}
    assert rows["integral"][:3] == ["continuous", "13.08", "69.8"] == rows["integral_ff"][:3]
    assert rows["integral"][5:7] == ["9.65", "82.7"] and rows["nmpc"] == ["-"]


def test_lumped_tau_z_is_two_zeta_over_wn(recipe):
    """tau_z = c/k of the lumped mechanics built from (K_F, fn, zeta) is 2 zeta/wn: 0.091 s for Table 1."""
    from fswmpc.models.mechanics import LumpedMechanics

    m = recipe.model
    lm = LumpedMechanics.from_model(m)
    tau_lumped = lm.c_Ns_per_m / lm.k_N_per_m
    assert tau_lumped == pytest.approx(2 * m.zeta / m.wn, rel=1e-12)
    assert round(tau_lumped, 4) == 0.0909 and abs(tau_lumped - m.zeta / m.wn) > 0.04
    for fn, zeta in ((0.5, 0.1), (3.0, 0.3)):  # the formula, not one number
        lm = LumpedMechanics.from_model(m.replace(fn_hz=fn, zeta=zeta))
        assert lm.c_Ns_per_m / lm.k_N_per_m == pytest.approx(2 * zeta / (2 * math.pi * fn), rel=1e-12)
    import fswmpc.models.mechanics as mech

    assert "2 zeta / wn = 0.091 s" in mech.__doc__ and "zeta / wn = 0.045" not in mech.__doc__


def _isolated(a: np.ndarray, rel: float = 0.3) -> list[tuple[int, int]]:
    """Cells differing from both neighbours along delay or along fn by more than ``rel``."""
    out = []
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            for lo, hi in (((i - 1, j), (i + 1, j)), ((i, j - 1), (i, j + 1))):
                if min(*lo, *hi) < 0 or hi[0] >= a.shape[0] or hi[1] >= a.shape[1]:
                    continue
                x, left, right = a[i, j], a[lo], a[hi]
                if np.all(np.isfinite([x, left, right])) and all(abs(x - y) > rel * min(x, y) for y in (left, right)):
                    out.append((i, j))
    return out


def test_fig32_quantity_is_smooth_where_the_crossover_was_not(recipe):
    """Fig. 32's mapped limit has no cell differing from both neighbours by more than 30 % (delays from
    0.05 s: towards zero delay it rises like 1/delay to the no-limit edge); the crossover at the
    critical gain has such cells on the same grid (the 0.7 Hz ridge, isolated cells)."""
    from fswmpc.analysis import integral_limit_hz

    delays = np.linspace(0.05, 0.35, 13)
    fns = np.array([0.6, 0.7, 0.8, 1.0, 1.3, 1.66, 2.1, 2.7, 3.4])
    m = crossover_map(recipe.model, delays, fns)
    assert np.all(np.isfinite(m.limit_hz))
    assert _isolated(m.limit_hz) == []
    assert len(_isolated(m.crossover_hz)) > 0
    assert m.limit_hz[0, 0] == pytest.approx(integral_limit_hz(recipe.model.replace(Td_F=0.05, fn_hz=0.6)))
    # the limit is the critical gain: the paper's loop sits its gain margin below it
    L = integral_loops(recipe.model, recipe.controller("integral"))["force"]
    gm = 10 ** (analyze_loop(L).gain_margin_db / 20)
    lim = integral_limit_hz(recipe.model)
    assert lim == pytest.approx(recipe.controller("integral").Kc_F * gm * recipe.model.K_F / (2 * math.pi))


def test_fig32_default_view_holds_the_papers_axes_and_the_recipes_point(recipe):
    from fswmpc.analysis import machine_points, map_axes

    d, f = map_axes(machine_points(recipe))
    assert d[0] == 0.0 and d[-1] >= 0.25 and f[0] <= 1.0 and f[-1] >= 4.0
    assert d[-1] > recipe.model.Td_F and f[0] < recipe.model.fn_hz
    d2, f2 = map_axes((("stiff", 0.1, 2.0),))
    assert (d2[-1], f2[0], f2[-1]) == (0.25, 1.0, 4.0)  # the paper's axes when every point is inside
    from fswmpc.recipe import load_recipe

    assert machine_points(recipe)[0][0] == "robot"  # the paper's
    assert machine_points(load_recipe("robot_reach"))[0][0] == "robot_reach"  # another recipe: its own name


def test_paper_measured_recipe_meets_the_measurements_it_was_fitted_to():
    """The calibrated force model gives the paper's 7 dB force margin and a Fig. 22 time constant as near
    0.9 s as a 7 dB margin allows; the paper's law keeps its temperature loop."""
    from fswmpc.loop import simulate
    from fswmpc.recipe import load_recipe
    from fswmpc.scenarios import SCENARIOS

    r = load_recipe("paper_measured")
    res = analyze_paper_controller(r)
    assert res["force"].gain_margin_db == pytest.approx(7.0, abs=0.05)
    assert res["temperature"].gain_margin_db == pytest.approx(13.08, abs=0.01)
    tau = simulate(r, SCENARIOS["fig22"].with_duration(30.0), "integral").metrics.time_constant_F_s
    assert 0.9 <= tau <= 1.0
    assert 1000 <= r.model.K_F <= 1300  # the ~1 mm/kN the measurements point to, not Table 1's 500
