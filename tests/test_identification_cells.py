"""Identification from other cells' logs: raw sensor rates, multi-rate streams, their own timing.

The logs come from :mod:`cell_logs` (equations (7)-(8) at 1 kHz with exact
delays, no robot tick, ripple at the spindle frequency, white noise), not
from fswmpc's simulator, and are written to real CSV files.
"""

from __future__ import annotations

import json

import pytest
from cell_logs import PARAMETER_SETS, simulate_cell, whole_cell_delays, write_multirate, write_uniform

from fswmpc.analysis import analyze_paper_controller
from fswmpc.cli import main
from fswmpc.identification import PARAM_NAMES, identify, load_log
from fswmpc.recipe import load_recipe, recipe_from_dict
from fswmpc.recipe.uncertainty import field_bounds

RELATIVE = ("Kp_T", "tau_T", "Kp_W", "K_F", "tau_z", "fn_hz")  # 10 %
#: (set, log form, timing): every set, both forms, both timings that assume nothing of the cell
#: (the CLI test below adds fast_stiff / multirate / none; benchmarks/identify_roundtrip.py
#: --cells runs every combination over several seeds).
CASES = [
    ("fast_stiff", "uniform", "estimate"),
    ("slow_soft", "multirate", "none"),
    ("mid", "uniform", "none"),
    ("mid", "multirate", "estimate"),
]
PROGRAM = {"n_rpm": 8, "n_z": 10}  # shorter than a real test, enough for the tolerances


@pytest.fixture(scope="module")
def base():
    return load_recipe()


def _log(tmp_path, name: str, form: str, seed: int = 1):
    sig = simulate_cell(PARAMETER_SETS[name], seed=seed, **PROGRAM)
    path = tmp_path / f"{name}_{form}.csv"
    (write_uniform if form == "uniform" else write_multirate)(sig, path, seed=seed)
    return path


@pytest.mark.parametrize(("name", "form", "timing"), CASES)
def test_round_trip_on_an_independent_cell(tmp_path, base, name, form, timing):
    cond = load_log(_log(tmp_path, name, form))
    assert set(cond.averaged) == {"T_probe_degC", "T_shoulder_degC", "F_N"}  # averaged here
    fit = identify([cond], base, timing=timing)
    true = {**PARAMETER_SETS[name], **whole_cell_delays(PARAMETER_SETS[name])}
    for p in RELATIVE:
        assert fit.estimates[p].value == pytest.approx(true[p], rel=0.10), p
    assert fit.estimates["zeta"].value == pytest.approx(true["zeta"], rel=0.30)
    for p in ("Td_T", "Td_F"):
        assert fit.estimates[p].value == pytest.approx(true[p], abs=0.03), p
    assert fit.timing[0].hold == 1  # no robot tick found where there is none
    assert all(o.nrmse < 0.3 for o in fit.outputs.values())


def test_ripple_is_averaged_out_not_taken_for_noise(tmp_path, base):
    """The raw 500 Hz log's noise estimate is the sensors' noise, not the +-750 N ripple."""
    fit = identify([load_log(_log(tmp_path, "mid", "uniform"))], base, timing="none")
    assert fit.outputs["F_N"].noise_std < 40.0  # 40 N white noise per raw sample, averaged
    assert fit.outputs["T_probe_degC"].residual_rms < 0.5


def test_cli_multirate_json_out_uncertainty(tmp_path, capsys):
    """identify --json keeps its shape and adds the interval method; --out writes [uncertainty]."""
    path = _log(tmp_path, "fast_stiff", "multirate", seed=2)
    out = tmp_path / "fitted.toml"
    assert main(["identify", str(path), "--timing", "none", "--json", "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert list(doc["model"]) == list(PARAM_NAMES)
    for entry in doc["model"].values():
        assert set(entry) == {"value", "ci95", "stderr", "unit", "ci_method"} and entry["ci_method"]
    cond = doc["fit"]["conditioning"][0]
    assert cond["revolution_averaged_here"] and cond["rows_read"] > 50_000
    assert doc["fit"]["timing"][0]["mode"] == "none"
    fitted = load_recipe(out)
    text = out.read_text()
    # the base recipe's document with the fit in it: its comments and units kept
    assert "\nKp_T = {interval = [" in text and 'dist = "normal"' in text and "source = " in text
    assert "rpm_rate = 1000.0  # rpm/s: a modest servo-spindle slew" in text
    assert "[model] identified by fswmpc identify from:" in text.split("\n[model]")[0]
    for name in PARAM_NAMES:
        spread = fitted.uncertainty[name]
        lo, hi = doc["model"][name]["ci95"]
        assert spread.dist == "normal" and spread.source.startswith("identified: ")
        floor = field_bounds(name)[0]
        want_lo = lo if floor is None else max(lo, floor)  # cut at the key's own bound (tau_z >= 0)
        assert (spread.lo, spread.hi) == pytest.approx((want_lo, hi), rel=1e-4, abs=1e-12)
        assert spread.lo <= getattr(fitted.model, name) <= spread.hi
    # the fitted recipe gives the paper's controller the margins it has on that cell
    p = PARAMETER_SETS["fast_stiff"]
    true = recipe_from_dict({**fitted.raw, "model": {**p, **whole_cell_delays(p)}}, "<true>")
    got, want = analyze_paper_controller(fitted), analyze_paper_controller(true)
    for loop in ("temperature", "force"):
        assert got[loop].gain_margin_db == pytest.approx(want[loop].gain_margin_db, abs=0.5)
        assert got[loop].phase_margin_deg == pytest.approx(want[loop].phase_margin_deg, abs=3.0)
