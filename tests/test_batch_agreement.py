"""The batched engine (fswmpc.batch) against the per-draw simulator (fswmpc.loop.simulate), the
reference: for drawn plants, noise seeds and scenarios that exercise the softening, the backing
plate, the corner and the limits, every controller's metrics within 1 % (absolute tolerances
where a metric sits near zero), the same supervisor decisions and verdict, and traces that
agree sample by sample far inside the sensors' noise.

Scenarios are cut short (each keeps its event) so the two engines together stay within a few
seconds per case."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fswmpc.batch import BatchCell, simulate_batch
from fswmpc.loop import simulate
from fswmpc.recipe import load_recipe
from fswmpc.scenarios import get_scenario

#: Absolute slack per metric where a relative 1 % of a value near zero means nothing (units of the metric).
ABS_TOL = {
    "iae_T": 0.05,  # degC s
    "iae_F": 1.0,  # N s
    "max_abs_err_T": 0.05,  # degC
    "max_abs_err_F": 1.0,  # N
    "time_outside_T_s": 0.0,
    "time_outside_F_s": 0.0,
    "mean_abs_err_F_end": 1.0,
    "max_abs_err_T_process": 0.05,
    "max_abs_err_F_process": 1.0,
    "phase_lag_T_deg": 0.1,
    "phase_lag_F_deg": 0.1,
    "overshoot_F": 1.0,
    "overshoot_F_process": 1.0,
}
#: Sample-by-sample agreement of the measured traces: a thousandth of the sensors' noise (degC, N).
TRACE_TOL = {"T_probe_degC": 5e-4, "T_shoulder_degC": 5e-4, "F_N": 0.04, "T_true_degC": 5e-4, "F_true_N": 0.04}


def _draws(recipe, seeds: tuple[int, ...], **changes):
    """Plants drawn from the recipe's [uncertainty] (draw ``s`` of stream 5), each with noise seed ``s``."""
    out = []
    for s in seeds:
        r = dataclasses.replace(recipe, plant=recipe.uncertainty.draw_at(s, 5))
        r = dataclasses.replace(r, cell=dataclasses.replace(r.cell, seed=1000 + s))
        out.append(dataclasses.replace(r, **changes) if changes else r)
    return out


def _soft(recipe):
    """The material softening from 540 degC: fig22's open temperature loop (about 550 degC) softens."""
    return {"material": dataclasses.replace(recipe.material, soften_onset_degC=540.0, solidus_degC=590.0)}


def _tight(recipe):
    """Limits the loops hit: the spindle's ceiling and a slow z* rate."""
    return {"limits": dataclasses.replace(recipe.limits, rpm_max=2100.0, z_rate=0.4)}


CASES = {
    "fig22_soft": ("fig22", 15.0, _soft),
    "fig29": ("fig29", 30.0, None),
    "corner": ("corner", 30.0, None),
    "fig29_limits": ("fig29", 30.0, _tight),
}


@pytest.fixture(scope="module")
def prepared():
    """Per case: the draws' recipes, the scenario and one batched cell shared by the controllers."""
    recipe = load_recipe()
    out = {}
    for case, (name, duration, change) in CASES.items():
        recipes = _draws(recipe, (3, 11), **(change(recipe) if change else {}))
        sc = get_scenario(name, recipe).with_duration(duration)
        out[case] = (recipes, sc, BatchCell(recipes, sc))
    return out


def _close(a, b, key: str) -> bool:
    if a is None or b is None:
        return a is b
    if isinstance(b, int):
        return a == b
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.isnan(a) == math.isnan(b)
    return abs(a - b) <= max(0.01 * abs(b), ABS_TOL.get(key, 0.0))


@pytest.mark.parametrize("controller", ["integral", "integral_ff", "smith", "mpc"])
@pytest.mark.parametrize("case", list(CASES))
def test_batched_equals_per_draw(prepared, case, controller):
    recipes, sc, cell = prepared[case]
    batched = simulate_batch(recipes, sc, controller, cell=cell)
    for r, b in zip(recipes, batched, strict=True):
        s = simulate(r, sc, controller)
        assert b.error == ""
        mb, ms = b.metrics.as_dict(), s.metrics.as_dict()
        off = {k: (mb[k], ms[k]) for k in ms if not _close(mb[k], ms[k], k)}
        assert not off, f"{case} {controller}: batched vs per-draw metrics differ: {off}"
        assert b.observed == s.observed
        vb, vs = b.verdict, s.verdict
        assert (vb.ok, vb.kinds, vb.rules) == (vs.ok, vs.kinds, vs.rules)
        for key in ("peak_process_T_degC", "above_soften_s", "z_at_limit_s", "min_process_F_N", "runaway_windows"):
            assert getattr(vb, key) == pytest.approx(getattr(vs, key), rel=1e-6, abs=1e-6), key
        for col, tol in TRACE_TOL.items():
            d = np.abs(b.trace[col] - s.trace[col])
            assert d.max() <= tol, f"{case} {controller} {col}: off by {d.max():.3g} at {b.trace['t_s'][d.argmax()]}"


def test_cases_reach_what_they_are_for(prepared):
    """The cases exercise what they are named for (else the agreement above proves less)."""
    recipes, sc, cell = prepared["fig22_soft"]
    run = simulate_batch(recipes[:1], sc, "integral", cell=BatchCell(recipes[:1], sc))[0]
    assert run.verdict.above_soften_s > 1.0
    recipes, sc, cell = prepared["fig29_limits"]
    run = simulate_batch(recipes, sc, "integral", cell=cell)[0]
    assert run.metrics.limit_hits > 20 and run.metrics.rpm_cmd_max == pytest.approx(2100.0)


def test_agreement_can_fail(prepared):
    """Another noise seed is another run: the comparison above sees a difference of that size."""
    recipes, sc, cell = prepared["fig29"]
    b = simulate_batch(recipes[:1], sc, "integral", cell=BatchCell(recipes[:1], sc))[0]
    other = dataclasses.replace(recipes[0], cell=dataclasses.replace(recipes[0].cell, seed=77))
    s = simulate(other, sc, "integral")
    assert np.abs(b.trace["T_probe_degC"] - s.trace["T_probe_degC"]).max() > 100 * TRACE_TOL["T_probe_degC"]


def test_vectorised_laws_equal_their_controllers(prepared):
    """The vectorised paper's law, integral_ff and Smith give what one controller per draw gives."""
    recipes, sc, cell = prepared["corner"]
    for name in ("integral", "integral_ff", "smith"):
        vec = simulate_batch(recipes, sc, name, cell=cell, supervise=False)
        one = simulate_batch(recipes, sc, name, cell=cell, supervise=False, vectorised=False)
        for a, b in zip(vec, one, strict=True):
            for col in ("rpm_cmd", "z_cmd_mm", "F_N"):
                assert np.abs(a.trace[col] - b.trace[col]).max() < 1e-6, (name, col)
