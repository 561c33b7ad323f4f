"""The [uncertainty] recipe section: forms, defaults, validation, reproducible draws."""

from __future__ import annotations

import numpy as np
import pytest

from fswmpc.recipe import load_recipe, recipe_from_dict
from fswmpc.recipe.uncertainty import DEFAULT_SPREADS, MODEL_KEYS, Z_95
from fswmpc.schema import ConfigError, load_toml


@pytest.fixture(scope="module")
def base() -> dict:
    from fswmpc.recipe import default_recipe_path

    data = load_toml(default_recipe_path())
    data.pop("uncertainty", None)
    return data


def with_uncertainty(base: dict, table: dict) -> dict:
    return {**base, "uncertainty": table}


def test_a_recipe_without_the_section_gets_the_documented_defaults(base):
    r = recipe_from_dict(base)
    for key in MODEL_KEYS:
        s = r.uncertainty[key]
        nominal = getattr(r.model, key)
        form, value = next(iter(DEFAULT_SPREADS[key].items()))
        width = value * abs(nominal) if form == "rel" else value
        assert (s.lo, s.hi) == pytest.approx((nominal - width, nominal + width))
    assert r.uncertainty.given == ()


def test_rel_abs_and_interval_forms_resolve_to_absolute_bounds(base):
    r = recipe_from_dict(
        with_uncertainty(
            base,
            {
                "Kp_T": {"rel": 0.5},
                "Td_T": {"abs": 0.1},
                "fn_hz": {"interval": [0.6, 0.9], "dist": "normal", "source": "identified"},
            },
        )
    )
    u = r.uncertainty
    assert (u["Kp_T"].lo, u["Kp_T"].hi) == pytest.approx((0.02, 0.06))
    assert (u["Td_T"].lo, u["Td_T"].hi) == pytest.approx((0.3, 0.5))
    assert (u["fn_hz"].lo, u["fn_hz"].hi) == (0.6, 0.9)
    assert u["fn_hz"].table() == {"interval": [0.6, 0.9], "dist": "normal", "source": "identified"}
    assert u.given == ("Kp_T", "Td_T", "fn_hz")
    # the written table reloads to the same spreads
    again = recipe_from_dict(with_uncertainty(base, u.table())).uncertainty
    assert all((again[k].lo, again[k].hi, again[k].dist) == (u[k].lo, u[k].hi, u[k].dist) for k in MODEL_KEYS)


@pytest.mark.parametrize(
    "table, where, words",
    [
        ({"Kp_X": {"rel": 0.1}}, "[uncertainty] Kp_X", "unknown key"),
        ({"Kp_T": 0.1}, "[uncertainty] Kp_T", "inline table"),
        ({"Kp_T": {}}, "[uncertainty] Kp_T", "no spread given"),
        ({"Kp_T": {"rel": 0.1, "abs": 0.01}}, "[uncertainty] Kp_T", "only one of rel, abs"),
        ({"Kp_T": {"rel": -0.1}}, "[uncertainty] Kp_T.rel", "negative"),
        ({"Kp_T": {"rel": "10%"}}, "[uncertainty] Kp_T.rel", "finite number"),
        ({"Kp_T": {"interval": [0.05, 0.06]}}, "[uncertainty] Kp_T.interval", "does not contain the [model] value"),
        ({"Kp_T": {"interval": [0.03]}}, "[uncertainty] Kp_T.interval", "expected [lo, hi]"),
        ({"Kp_T": {"rel": 1.5}}, "[uncertainty] Kp_T", "narrower spread"),
        ({"zeta": {"rel": 0.2, "dist": "gauss"}}, "[uncertainty] zeta.dist", "'uniform', 'normal'"),
        ({"zeta": {"rel": 0.2, "spread": 1}}, "[uncertainty] zeta.spread", "unknown key"),
        ({"Td_F": {"abs": 0.25}}, "[uncertainty] Td_F", "fixed latencies"),
    ],
)
def test_bad_entries_name_the_key_and_the_fix(base, table, where, words):
    with pytest.raises(ConfigError) as err:
        recipe_from_dict(with_uncertainty(base, table), "r.toml")
    assert err.value.where == where
    assert words in err.value.problem


def test_draws_depend_only_on_seed_and_index(base):
    u = recipe_from_dict(base).uncertainty
    ten = u.draws(10, seed=3)
    assert u.draws(4, seed=3) == ten[:4]
    assert [u.draw_at(i, 3) for i in (9, 2)] == [ten[9], ten[2]]
    assert u.draws(10, seed=4) != ten
    for plant in ten:
        for key in u.uncertain_keys:
            lo, hi = u[key].support
            assert lo <= getattr(plant, key) <= hi


def test_a_normal_spread_has_the_interval_as_its_central_95_percent(base):
    u = recipe_from_dict(with_uncertainty(base, {"K_F": {"interval": [400.0, 600.0], "dist": "normal"}})).uncertainty
    values = np.array([p.K_F for p in u.draws(4000, seed=1)])
    inside = np.mean((values >= 400.0) & (values <= 600.0))
    assert inside == pytest.approx(0.95, abs=0.015)
    assert values.std() == pytest.approx(100.0 / Z_95, rel=0.06)
    assert values.min() >= 500.0 - 3 * 100.0 / Z_95 and values.max() <= 500.0 + 3 * 100.0 / Z_95


def test_corners_take_every_end_of_the_chosen_keys(base):
    u = recipe_from_dict(base).uncertainty
    corners = u.corners(("Kp_T", "fn_hz"))
    assert len(corners) == 4
    assert {(p.Kp_T, p.fn_hz) for p in corners} == {
        (a, b) for a in (u["Kp_T"].lo, u["Kp_T"].hi) for b in (u["fn_hz"].lo, u["fn_hz"].hi)
    }
    assert all(p.K_F == 500.0 for p in corners)


def test_the_shipped_recipe_loads_with_its_section():
    r = load_recipe()
    assert r.uncertainty["Kp_T"].hi > r.model.Kp_T


def test_shipped_recipes_are_named_by_their_stem_and_listed(tmp_path, capsys):
    from fswmpc.cli import main
    from fswmpc.recipe import recipe_path, shipped_recipes

    library = shipped_recipes()
    assert "paper" in library and "cell" not in library
    assert load_recipe("paper").model == load_recipe().model
    assert recipe_path(str(library["paper"])) == library["paper"]
    with pytest.raises(ConfigError, match="one of: .*paper"):
        load_recipe("no_such_recipe")
    assert main(["recipe", "list"]) == 0
    out = capsys.readouterr().out
    assert "\npaper " in "\n" + out and "Td_T 0.4 s" in out and "cnc_mill" in out


def test_weld_controller_key_is_checked(base):
    assert recipe_from_dict({**base, "weld": {"controller": "mpc"}}).weld.controller == "mpc"
    with pytest.raises(ConfigError) as err:
        recipe_from_dict({**base, "weld": {"controller": "pid"}})
    assert err.value.where == "[weld] controller" and "allowed: integral, smith, mpc" in err.value.problem
