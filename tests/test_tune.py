"""fswmpc tune: the largest gains within the asked margins, checked with python-control on a
high-order Pade model (an independent computation), and the MPC's search."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from fswmpc.cli import main
from fswmpc.recipe import load_recipe
from fswmpc.robustness import tuning
from fswmpc.robustness.tuning import tune_gains

PADE_ORDER = 14


def pade_loop(model, loop: str, Kc: float) -> control.TransferFunction:
    """Kc/s x eq. (7) or (8), the delay as a Pade approximant of order 14 (accurate far past the crossovers)."""
    s = control.tf("s")
    if loop == "temperature":
        P = model.Kp_T / (model.tau_T * s + 1)
        Td = model.Td_T
    else:
        wn = model.wn
        P = model.K_F * wn**2 * (model.tau_z * s + 1) ** 2 / (s**2 + 2 * model.zeta * wn * s + wn**2)
        Td = model.Td_F
    num, den = control.pade(Td, PADE_ORDER)
    return Kc / s * P * control.tf(num, den)


def pade_margins(model, loop: str, Kc: float) -> tuple[float, float]:
    gm, pm, _, _ = control.margin(pade_loop(model, loop, Kc))
    return 20 * np.log10(gm), pm


@pytest.fixture(scope="module")
def paper():
    return load_recipe()


def test_the_papers_margins_give_back_the_papers_temperature_gain(paper):
    tuned = tune_gains(paper, "integral", gm_db=13, pm_deg=69)
    assert tuned["temperature"].gain == pytest.approx(20.0, rel=0.03)  # the paper: 20 rpm/(degC s), 13.1 dB / 69.8 deg


@pytest.mark.parametrize("name", ["paper", "cnc_mill"])
@pytest.mark.parametrize("gm_db, pm_deg", [(6.0, 45.0), (13.0, 69.0)])
def test_tuned_gains_meet_the_margins_and_a_few_percent_more_breaks_one(name, gm_db, pm_deg):
    recipe = load_recipe(name)
    tuned = tune_gains(recipe, "integral", gm_db, pm_deg)
    for loop, t in tuned.items():
        gm, pm = pade_margins(recipe.model, loop, t.gain)
        assert gm >= gm_db - 0.02 and pm >= pm_deg - 0.05, (loop, gm, pm)
        gm_up, pm_up = pade_margins(recipe.model, loop, 1.03 * t.gain)
        assert gm_up < gm_db or pm_up < pm_deg, (loop, gm_up, pm_up)


def test_the_stiff_mill_takes_much_higher_gains_than_the_robot(paper):
    robot = tune_gains(paper, "integral")
    mill = tune_gains(load_recipe("cnc_mill"), "integral")
    assert mill["temperature"].gain > 3 * robot["temperature"].gain  # 85 ms against 0.4 s of delay
    # the mill's force loop has 20 times the stiffness: its gain in loop units (Kc_F K_F) rises too
    assert mill["force"].gain * 10000.0 > 2 * robot["force"].gain * 500.0


def test_robust_gains_hold_the_margins_on_every_plant_of_the_uncertainty(paper):
    nominal = tune_gains(paper, "integral")
    robust = tune_gains(paper, "integral", robust=True)
    for loop in ("temperature", "force"):
        assert robust[loop].gain < nominal[loop].gain
        assert robust[loop].binding_plant is not None
        for plant in tuning.robust_plants(paper, loop):
            gm, pm = pade_margins(plant, loop, robust[loop].gain)
            assert gm >= 6.0 - 0.02 and pm >= 45.0 - 0.05


def test_smith_gains_rise_above_the_integral_ones_on_the_nominal_model(paper):
    smith = tune_gains(paper, "smith")
    integral = tune_gains(paper, "integral")
    assert smith["temperature"].gain > 2 * integral["temperature"].gain


def test_tune_command_writes_a_recipe_with_the_tuned_section(tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    assert (
        main(["tune", "--controller", "integral", "--gm-db", "13", "--pm-deg", "69", "--json", "--out", str(out)]) == 0
    )
    data = json.loads(capsys.readouterr().out)
    tuned = load_recipe(out)
    assert tuned.controller("integral").Kc_T == data["section"]["Kc_T"] == pytest.approx(20.0, rel=0.03)
    assert tuned.controller("integral").Khat_W == 250.0 == data["section"]["Khat_W"]  # the model's Kp_W K_F
    assert data["loops"]["temperature"]["binding"] == "gain margin 13 dB"
    assert main(["tune", "--controller", "integral"]) == 0
    text = capsys.readouterr().out
    assert "binding: the phase margin 45 deg" in text and "bandwidth" in text


def test_tune_names_a_crossover_that_a_resonance_adds():
    """On the CNC mill the force gain is bound where 0.01 % more lifts the resonance through 0 dB:
    the text says that crossover is a new one, not the tuned loop's."""
    from fswmpc.commands.tune import _gains_text

    mill = load_recipe("cnc_mill")
    tunings = tune_gains(mill, "integral")
    force = tunings["force"]
    assert force.beyond.crossover_hz > 5 * force.margins.crossover_hz  # derived: the jump itself
    text = _gains_text(tunings, "integral")
    line = next(ln for ln in text.splitlines() if "binding" in ln and f"{force.beyond.crossover_hz:.3f} Hz" in ln)
    assert "at a new crossover" in line
    temperature_line = text.splitlines()[2]
    assert "binding" in temperature_line and "new crossover" not in temperature_line


@pytest.mark.parametrize(
    "args, words",
    [
        (["--controller", "integral", "--gm-db", "0"], "--gm-db 0"),
        (["--controller", "integral", "--pm-deg", "95"], "--pm-deg 95"),
        (["--controller", "mpc", "--gm-db", "6"], "tune integral or smith"),
        (["--controller", "integral", "--out", "x.json"], "unknown file type"),
    ],
)
def test_tune_bad_arguments(args, words, capsys):
    assert main(["tune", *args]) == 2
    assert words in capsys.readouterr().err


def test_mpc_search_screens_then_ranks_finalists_by_the_sweep_score(paper, monkeypatch):
    grid = (
        {"weight_move_rpm": 10.0, "weight_move_z": 30.0},
        {"weight_move_rpm": 1.0, "weight_move_z": 1.0},
    )
    monkeypatch.setattr(tuning, "MPC_GRID", grid)
    monkeypatch.setattr(tuning, "MPC_FINALISTS", 2)
    best, candidates = tuning.tune_mpc(paper, samples=2, scenarios=("fig23a",))
    finalists = [c for c in candidates if c.summary is not None]
    assert len(finalists) == 2 and best in finalists
    assert best.summary.score_key() == min(c.summary.score_key() for c in finalists)
    # the screen ranks by least damping over the corners: the lighter move weights damp less
    light = next(c for c in candidates if c.settings["weight_move_rpm"] == 1.0)
    default = next(c for c in candidates if c.settings["weight_move_rpm"] == 10.0)
    assert light.least_damping < default.least_damping


def test_a_selected_recipe_names_its_controller_and_simulate_uses_it(tmp_path, capsys):
    import tomli_w

    from fswmpc.recipe import default_recipe_path
    from fswmpc.schema import load_toml

    table = load_toml(default_recipe_path())
    table["weld"] = {**table.get("weld", {}), "controller": "smith"}
    path = tmp_path / "chosen.toml"
    path.write_text(tomli_w.dumps(table))
    assert main(["simulate", "--scenario", "fig23a", "--duration", "8", "--recipe", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller"] == "smith"
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "fig23a",
                "--duration",
                "8",
                "--recipe",
                str(path),
                "--controller",
                "integral",
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["controller"] == "integral"
