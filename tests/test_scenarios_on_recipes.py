"""The paper's experiments on another recipe's process, a recipe's own scenarios, and [material]."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import tomli_w

from fswmpc.cli import main
from fswmpc.loop import simulate
from fswmpc.process_scale import process_scale
from fswmpc.recipe import load_recipe, recipe_from_dict, recipe_path
from fswmpc.scenarios import SCENARIOS, get_scenario
from fswmpc.schema import ConfigError, load_toml


def _recipe(tmp_path, name="r.toml", **sections):
    data = load_toml(recipe_path(None))
    for key, table in sections.items():
        data[key] = {**data.get(key, {}), **table}
    path = tmp_path / name
    path.write_text(tomli_w.dumps(data))
    return path


def test_the_paper_recipe_gets_the_paper_scenarios_themselves():
    r = load_recipe()
    assert process_scale(r).identity
    for name, sc in SCENARIOS.items():
        assert get_scenario(name, r) is sc


def test_a_hotter_stiffer_process_keeps_each_experiments_meaning(tmp_path):
    """Temperatures and forces keep their size in the recipe's windows, spindle and z* offsets
    the temperature and force they cause, resting speeds their place in the spindle range."""
    path = _recipe(
        tmp_path,
        model={"Kp_T": 0.06, "K_F": 700.0},
        operating_point={"rpm": 1900.0, "z_mm": 9.0, "T_degC": 520.0, "F_N": 6000.0},
        weld={"T_window_degC": 12.0, "F_window_N": 350.0, "T_ref_degC": [[0.0, 520.0]], "F_ref_N": [[0.0, 6000.0]]},
        limits={"rpm_min": 1500.0, "rpm_max": 3100.0},
        supervisor={"T_max_degC": 560.0, "T_degrade_degC": 550.0},
    )
    r, paper = load_recipe(path), load_recipe()
    k_T, k_F = 12.0 / 10.0, 350.0 / 250.0
    fig22, fig25 = get_scenario("fig22", r), get_scenario("fig25", r)
    # with both loops closed, F* steps of 500 N on 4000 N become k_F x 500 N on the recipe's 6000 N
    assert fig25.F_ref.value(9.0) - fig25.F_ref.value(1.0) == pytest.approx(-500.0 * k_F)
    assert fig22.F_ref.value(1.0) == pytest.approx(6000.0)
    # fig22 holds the spindle with the temperature loop open: its steps heat the tool as much as
    # the paper's, in windows (0.06 x 0.5 degC/N here, 0.04 x 0.5 there), and no more force
    step = fig22.F_ref.value(6.0) - fig22.F_ref.value(1.0)
    assert r.model.Kp_T * r.model.Kp_W * step / 12.0 == pytest.approx(0.04 * 0.5 * 500.0 / 10.0)
    assert step / 350.0 < 500.0 / 250.0
    # fig29's heat loss causes the same temperature drop, in windows
    fig29, fig29_paper = get_scenario("fig29", r), SCENARIOS["fig29"]
    drop = r.model.Kp_T * fig29.heat_rpm.value(40.0)
    assert drop / 12.0 == pytest.approx(paper.model.Kp_T * fig29_paper.heat_rpm.value(40.0) / 10.0)
    # its -3 mm ramp the same force change, in windows
    assert r.model.K_F * fig29.surface_mm.value(40.0) / 350.0 == pytest.approx(500.0 * -3.0 / 250.0)
    # its 1710 rpm rest keeps its place in the spindle range: 0.83 % from the bottom
    assert (fig29.op_rpm - 1500.0) / 1600.0 == pytest.approx((1710.0 - 1700.0) / 1200.0)
    # a temperature step of one window stays one window, relative to the recipe's T_op
    fig27 = get_scenario("fig27", r)
    assert fig27.T_ref.value(10.0) - fig27.T_ref.value(1.0) == pytest.approx(10.0 * k_T)
    assert fig27.T_ref.value(1.0) == pytest.approx(520.0)
    # fig25 rests 500 N above F_op: k_F x 500 N, at the z* the recipe's K_F gives for it
    assert fig25.op_F_N - 6000.0 == pytest.approx(500.0 * k_F)
    assert (fig25.op_z_mm - 9.0) * r.model.K_F == pytest.approx(500.0 * k_F)
    assert "mapped onto r's process" in fig25.title


def test_an_open_temperature_experiment_heats_a_hotter_process_as_much_as_the_papers():
    """fig22 with the paper's law: the temperature its first force step causes (the loop open, the
    spindle held), in temperature windows, on a process 75 % hotter and 2.4 times stiffer as on
    the paper's; in paper units the same step took it into its degrade band."""

    def rise(recipe, sc) -> float:
        tr = simulate(recipe, sc.with_duration(19.0), "integral").trace
        t, T = tr["t_s"], tr["T_true_degC"]
        return (T[(t > 15.0) & (t < 19.0)].mean() - T[(t > 1.0) & (t < 5.0)].mean()) / recipe.weld.T_window_degC

    paper, hot = load_recipe(), load_recipe(Path(__file__).parent / "data" / "recipes" / "hot_stiff_c.toml")
    on_paper = rise(paper, SCENARIOS["fig22"])
    assert on_paper == pytest.approx(1.0, abs=0.15)  # Kp_T Kp_W x 500 N = 10 degC: one window
    assert rise(hot, get_scenario("fig22", hot)) == pytest.approx(on_paper, rel=0.1)
    assert rise(hot, SCENARIOS["fig22"]) > 1.6  # the paper's step as it was: 17.5 degC


def test_the_stiff_mill_runs_every_experiment_once_mapped():
    """In paper units fig29's 3 mm ramp did not fit the mill's 4-6 mm z* window (misfit); mapped
    onto its stiffness the ramp changes the force as much as on the robot, and it fits."""
    cnc = load_recipe("cnc_mill")
    assert "exceeds the whole z* range" in SCENARIOS["fig29"].misfit(cnc)  # in paper units
    for name in SCENARIOS:
        assert get_scenario(name, cnc).misfit(cnc) == "", name
    ramp = get_scenario("fig29", cnc).surface_mm.value(40.0)
    assert cnc.model.K_F * ramp == pytest.approx(500.0 * -3.0)


def test_a_recipes_own_scenario_runs_everywhere_a_name_does(tmp_path, capsys):
    path = _recipe(
        tmp_path,
        scenario={
            "clamp": {
                "title": "Over the clamp",
                "duration_s": 12.0,
                "settle_s": 2.0,
                "heat_rpm": [[0.0, 0.0], [5.0, 0.0], [7.0, -400.0]],
                "F_ref_N": [[0.0, 4000.0], [8.0, 4200.0]],
            }
        },
    )
    r = load_recipe(path)
    sc = get_scenario("clamp", r)
    assert sc.title == "Over the clamp" and sc.heat_rpm.value(7.0) == -400.0 and sc.T_ref.value(0.0) == 550.0
    run = simulate(r, sc, "integral")
    assert run.metrics.max_abs_err_T > 1.0  # the heat sink shows
    assert main(["simulate", "--recipe", str(path), "--scenario", "clamp", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"] == "clamp" and math.isfinite(out["metrics"]["iae_T"])
    assert main(["compare", "--recipe", str(path), "--scenario", "clamp", "--controllers", "integral", "--json"]) == 0
    capsys.readouterr()


def test_a_scenarios_file_is_named_by_file_and_name(tmp_path):
    f = tmp_path / "seams.toml"
    f.write_text(tomli_w.dumps({"scenario": {"long": {"duration_s": 6.0, "loops": "force"}}}))
    r = load_recipe()
    sc = get_scenario(f"{f}:long", r)
    assert sc.name == "long" and sc.force_loop and not sc.temperature_loop
    with pytest.raises(KeyError, match="no scenario 'short'"):
        get_scenario(f"{f}:short", r)


@pytest.mark.parametrize(
    ("table", "where", "words"),
    [
        ({"fig22": {"duration_s": 5.0}}, "[scenario.fig22]", "built-in scenario's name"),
        ({"a": {"duration_s": 5.0, "settle_s": 6.0}}, "[scenario.a] settle_s", "shorter than duration_s"),
        ({"a": {"duration_s": 5.0, "heat_rpm": [[2.0, 0.0], [1.0, 5.0]]}}, "[scenario.a] heat_rpm[1]", "decrease"),
        ({"a": {"settle_s": 1.0}}, "[scenario.a] duration_s", "missing required key"),
        ({"a": {"duration_s": 5.0, "loops": "all"}}, "[scenario.a] loops", "not allowed"),
        ({"a b": {"duration_s": 5.0}}, "[scenario.a b]", "letters, digits"),
    ],
)
def test_a_bad_scenario_table_names_the_field(table, where, words):
    data = load_toml(recipe_path(None))
    data["scenario"] = table
    with pytest.raises(ConfigError) as info:
        recipe_from_dict(data, "r.toml")
    assert f"{where}: " in str(info.value) and words in str(info.value), str(info.value)


def test_material_names_the_solidus_and_old_cell_keys_say_where_they_went(tmp_path):
    r = load_recipe(_recipe(tmp_path, material={"name": "S355", "solidus_degC": 1450.0, "soften_onset_degC": 1100.0}))
    assert r.material.name == "S355" and r.material.solidus_degC == 1450.0
    data = load_toml(recipe_path(None))
    data["cell"]["soften_depth"] = 0.5
    with pytest.raises(ConfigError, match=r"\[cell\] soften_depth: moved to \[material\]"):
        recipe_from_dict(data, "old.toml")
    data = load_toml(recipe_path(None))
    data["material"]["soften_onset_degC"] = 590.0
    with pytest.raises(ConfigError, match=r"\[material\] soften_onset_degC: 590 degC must be below solidus_degC"):
        recipe_from_dict(data, "r.toml")
