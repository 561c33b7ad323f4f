"""Every safety and model value of a recipe has a finite, physical range.

A safety setting without an upper bound switches its own rule off (a following tolerance of
1e9 mm never trips), and a model value without one breaks the controllers built on it
(Kp_T = 1e308 made the MPC's observer raise a ValueError, and the virtual cell's plant
overflow). Each such value is refused by ``fswmpc recipe check`` with one line naming the
``[section] key`` and what is allowed; models at the ends of their ranges weld.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w

from fswmpc.cellio import VirtualClock
from fswmpc.cli import main
from fswmpc.controllers import make_controller
from fswmpc.models.io import SimulatedIO
from fswmpc.models.simulated_cell import SimulatedCell
from fswmpc.recipe import (
    CONTROLLER_PARAMS,
    CellParams,
    IntegralParams,
    MaterialParams,
    ModelParams,
    SmithParams,
    SupervisorParams,
    load_recipe,
    recipe_from_dict,
    shipped_recipes,
)
from fswmpc.runtime.control import plan_for
from fswmpc.runtime.run import run_weld
from fswmpc.scenarios import SCENARIOS

ROOT = Path(__file__).resolve().parents[1]


def _with(data: dict, changes: dict) -> dict:
    out = copy.deepcopy(data)
    for section, table in changes.items():
        target = out.setdefault(section, {})
        for key, value in table.items():
            if isinstance(value, dict) and isinstance(target.get(key), dict):
                target[key] = {**target[key], **value}
            else:
                target[key] = value
    return out


def _check(tmp_path, capsys, data: dict) -> tuple[int, str]:
    path = tmp_path / "ranges.toml"
    path.write_text(tomli_w.dumps(data))
    code = main(["recipe", "check", str(path)])
    out, err = capsys.readouterr()
    return code, out + err


SUP, CELL, MODEL, MAT = "supervisor", "cell", "model", "material"
CASES = [
    # (id, changes, where the one error line points, words it must contain)
    ("z_follow_huge", {SUP: {"z_follow_mm": 1e9}}, "[supervisor] z_follow_mm", "<= 5 mm"),
    ("rpm_follow_huge", {SUP: {"rpm_follow": 1e9}}, "[supervisor] rpm_follow", "<= 500 rpm"),
    ("drive_follow_huge", {SUP: {"drive_follow_rpm": 1e9}}, "[supervisor] drive_follow_rpm", "<= 500 rpm"),
    ("torque_huge", {SUP: {"torque_max_Nm": 1e12}}, "[supervisor] torque_max_Nm", "<= 1000 N m"),
    ("F_jump_huge", {SUP: {"F_jump_N": 1e12}}, "[supervisor] F_jump_N", "<= 20000 N"),
    ("T_jump_huge", {SUP: {"T_jump_degC": 1e12}}, "[supervisor] T_jump_degC", "<= 100 degC"),
    ("unusable_max_huge", {SUP: {"unusable_max": 10**9}}, "[supervisor] unusable_max", "<= 10000"),
    (
        "unusable_max_beyond_the_window",  # 2 s at 20 Hz: 40 periods, so 40 can never be exceeded
        {SUP: {"unusable_max": 40}},
        "[supervisor] unusable_max",
        "allowed: 1 <= unusable_max < 40",
    ),
    ("F_min_zero", {SUP: {"F_min_N": 0.0}}, "[supervisor] F_min_N", "allowed: >= 100 and <= 100000 N"),
    ("overrun_max_huge", {SUP: {"overrun_max": 10**9}}, "[supervisor] overrun_max", "<= 100"),
    (
        "T_max_5000_with_solidus_9000",
        {MAT: {"solidus_degC": 9000.0}, SUP: {"T_max_degC": 5000.0}},
        "[material] solidus_degC",
        "<= 2000 degC",
    ),
    ("T_max_5000", {MAT: {"solidus_degC": 2000.0}, SUP: {"T_max_degC": 5000.0}}, "[supervisor] T_max_degC", "2000"),
    ("soften_onset_huge", {MAT: {"soften_onset_degC": 1e9}}, "[material] soften_onset_degC", "<= 2000 degC"),
    ("soften_in_cell", {CELL: {"solidus_degC": 600.0}}, "[cell] solidus_degC", "moved to [material]"),
    ("F_noise_huge", {CELL: {"F_noise_N": 1e12}}, "[cell] F_noise_N", "<= 5000 N"),
    ("Kc_T_1e300", {"controller": {"integral": {"Kc_T": 1e300}}}, "[controller.integral] Kc_T", "<= 2000"),
    (
        "Kc_T_beyond_the_model",  # 1500 x 0.04 degC/rpm x 0.05 s = 3 times the error per period
        {"controller": {"integral": {"Kc_T": 1500.0}}},
        "[controller.integral] Kc_T",
        "allowed: Kc_T < 1000",
    ),
    ("smith_Kc_T_1e300", {"controller": {"smith": {"Kc_T": 1e300}}}, "[controller.smith] Kc_T", "<= 2000"),
    ("Kc_F_1e300", {"controller": {"integral": {"Kc_F": 1e300}}}, "[controller.integral] Kc_F", "<= 0.2"),
    (
        "Kc_F_beyond_the_model",
        {"controller": {"smith": {"Kc_F": 0.1}}},
        "[controller.smith] Kc_F",
        "allowed: Kc_F < 0.08",
    ),
    ("Khat_W_huge", {"controller": {"integral": {"Khat_W": 1e300}}}, "[controller.integral] Khat_W", "<= 1e+07"),
    ("mpc_weight_huge", {"controller": {"mpc": {"weight_T": 1e300}}}, "[controller.mpc] weight_T", "<= 1e+06"),
    ("mpc_scale_tiny", {"controller": {"mpc": {"T_scale_degC": 1e-300}}}, "[controller.mpc] T_scale_degC", ">= 0.1"),
    ("Kp_T_1e308", {MODEL: {"Kp_T": 1e308}}, "[model] Kp_T", "allowed: >= 0.001 and <= 1 degC/rpm"),
    ("Kp_T_tiny", {MODEL: {"Kp_T": 1e-300}}, "[model] Kp_T", ">= 0.001"),
    ("tau_T_huge", {MODEL: {"tau_T": 1e9}}, "[model] tau_T", "<= 100 s"),
    ("Kp_W_huge", {MODEL: {"Kp_W": 1e9}}, "[model] Kp_W", "<= 10 rpm/N"),
    ("Kp_Z_huge", {MODEL: {"Kp_Z": -1e9}}, "[model] Kp_Z", ">= -0.1"),
    ("K_F_huge", {MODEL: {"K_F": 1e12}}, "[model] K_F", "<= 1e+06 N/mm"),
    ("tau_z_huge", {MODEL: {"tau_z": 1e9}}, "[model] tau_z", "<= 10 s"),
    ("zeta_tiny", {MODEL: {"zeta": 1e-12}}, "[model] zeta", ">= 0.01"),
    ("fn_huge", {MODEL: {"fn_hz": 1e9}}, "[model] fn_hz", "<= 50 Hz"),
    (
        "coupling_without_a_steady_state",  # 0.04 x 0.5 x 500 x 0.1 = 1
        {MODEL: {"Kp_Z": 0.1}},
        "[model] Kp_Z",
        "allowed: |Kp_T Kp_W K_F Kp_Z| < 1",
    ),
    ("fn_beyond_nyquist", {MODEL: {"fn_hz": 12.0}}, "[model] fn_hz", "allowed: fn_hz < 10 Hz"),
    (
        "fn_spread_beyond_nyquist",  # 9 Hz +-15 %: 10.35 Hz
        {MODEL: {"fn_hz": 9.0}},
        "[uncertainty] fn_hz",
        "Nyquist",
    ),
    ("plant_Kp_T_1e308", {"plant": {"Kp_T": 1e308}}, "[plant] Kp_T", "<= 1 degC/rpm"),
]


@pytest.mark.parametrize(("changes", "where", "words"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_an_out_of_range_value_is_refused_naming_the_field(tmp_path, capsys, recipe_data, changes, where, words):
    code, text = _check(tmp_path, capsys, _with(recipe_data, changes))
    assert code == 2, text
    assert len(text.strip().splitlines()) == 1 and "Traceback" not in text, text
    assert f"ranges.toml: {where}: " in text and words in text, text


#: [cell] values of the simulated cell's sensors (the rates have their own bounds)
_CELL_VALUES = [f.name for f in dataclasses.fields(CellParams) if f.name != "seed"]


@pytest.mark.parametrize(
    ("cls", "names"),
    [
        (ModelParams, None),
        (SupervisorParams, None),
        (IntegralParams, None),
        (SmithParams, None),
        (CellParams, _CELL_VALUES),
        (MaterialParams, ["solidus_degC", "soften_onset_degC", "soften_depth"]),
    ],
    ids=lambda v: getattr(v, "__name__", "fields"),
)
def test_every_safety_and_model_value_has_a_finite_range(cls, names):
    for f in dataclasses.fields(cls):
        if names is not None and f.name not in names:
            continue
        m = f.metadata
        lower = m.get("ge") is not None or m.get("gt") is not None
        upper = m.get("le") is not None or m.get("lt") is not None
        assert lower and upper, f"{cls.__name__}.{f.name} has no {'upper' if lower else 'lower'} bound"


def test_the_shipped_recipes_are_inside_every_range():
    for name, path in shipped_recipes().items():
        assert load_recipe(path).source == str(path), name


# ----------------------------------------------------------------------------- models at their ends


def _extreme(recipe_data, model: dict, integral: dict, smith: dict) -> dict:
    """The paper's recipe with ``model`` values and no spread on them (a spread would leave the range)."""
    gains = {  # every section of the integral law's family: the paper's gains, or the Smith predictor's
        name: smith if issubclass(cls, SmithParams) else integral
        for name, cls in CONTROLLER_PARAMS.items()
        if issubclass(cls, IntegralParams)
    }
    data = _with(recipe_data, {"model": model, "controller": gains})
    data["uncertainty"].update({k: {"abs": 0.0} for k in model})
    return data


EXTREMES = {
    # the gains keep the paper's loop rates Kc K (Kc_T Kp_T = 0.8 1/s, Kc_F K_F = 0.5 1/s)
    "Kp_T_at_1": ({"Kp_T": 1.0}, {"Kc_T": 0.8}, {"Kc_T": 3.0}),
    "Kp_T_at_0.001": ({"Kp_T": 0.001}, {"Kc_T": 800.0}, {"Kc_T": 2000.0}),
    "K_F_at_1e6": ({"K_F": 1e6}, {"Kc_F": 5e-7, "Khat_W": 5e5}, {"Kc_F": 8e-7, "Khat_W": 5e5}),
    "K_F_at_10": ({"K_F": 10.0}, {"Kc_F": 0.05, "Khat_W": 5.0}, {"Kc_F": 0.08, "Khat_W": 5.0}),
    "resonance_below_nyquist_undamped": ({"fn_hz": 9.9, "zeta": 0.01}, {}, {}),
    "slow_and_coupled": (
        {"tau_T": 100.0, "tau_z": 10.0, "Kp_W": -10.0, "Kp_Z": 0.004},  # coupling loop gain -0.8
        {"Khat_W": -5000.0},
        {"Khat_W": -5000.0},
    ),
}


@pytest.mark.parametrize("name", list(EXTREMES))
def test_a_model_at_the_ends_of_its_ranges_welds_with_every_controller(recipe_data, name):
    """What the ranges accept, the controllers build and weld with: a completed weld or the
    supervisor's abort, never an exception (the MPC's observer raised on Kp_T = 1e308)."""
    r = recipe_from_dict(_extreme(recipe_data, *EXTREMES[name]), f"{name}.toml")
    sc = SCENARIOS["fig22"]
    for controller in ("integral", "smith", "mpc"):
        clock = VirtualClock()
        io = SimulatedIO(SimulatedCell(r, sc), clock)
        res = run_weld(r, make_controller(controller, r), io, plan_for(sc, r), 2.0, clock=clock)
        assert res.status in ("completed", "aborted"), (controller, res.status, res.reason)
        assert res.exit_ok, (controller, res.exit_steps)


def test_weld_with_the_mpc_on_the_largest_temperature_gain_does_not_traceback(tmp_path, recipe_data):
    """``fswmpc weld --controller mpc`` on the virtual cell, as a program."""
    data = _extreme(recipe_data, *EXTREMES["Kp_T_at_1"])
    data["supervisor"].update(retract_rate_mm_s=50.0, spindle_stop_rate_rpm_s=20000.0)  # a quick exit
    path = tmp_path / "hot.toml"
    path.write_text(tomli_w.dumps(data))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "fswmpc", "weld", "--recipe", str(path), "--controller", "mpc"]
    cmd += ["--duration", "1.5", "--json", "--log", str(tmp_path / "hot.csv")]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=180)
    assert "Traceback" not in proc.stderr, proc.stderr
    out = json.loads(proc.stdout[proc.stdout.index("{") :])  # (after any note on the weld's settings)
    assert out["status"] in ("completed", "aborted"), out
