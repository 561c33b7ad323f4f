"""Recipe loading and validation: every bad value names the file, the key and the fix."""

from __future__ import annotations

import copy

import pytest

from fswmpc.recipe import load_recipe, recipe_from_dict
from fswmpc.schema import ConfigError


def test_default_recipe_is_table1(recipe):
    m = recipe.model
    assert (m.Kp_T, m.tau_T, m.Td_T, m.Kp_W, m.Kp_Z) == (0.04, 0.04, 0.4, 0.5, 0.0)
    assert (m.K_F, m.tau_z, m.zeta, m.fn_hz, m.Td_F) == (500.0, 0.07, 0.2, 0.7, 0.3)
    assert recipe.limits.rpm_min == 1700 and recipe.limits.rpm_max == 2900
    assert recipe.limits.z_min_mm == 7 and recipe.limits.z_max_mm == 18
    assert recipe.limits.rpm_rate > 320  # fig21 needs ~320 rpm/s
    g = recipe.controller("integral")
    assert (g.Kc_T, g.Kc_F, g.Khat_W, g.Khat_Z) == (20.0, 0.001, 250.0, 0.0)
    assert recipe.plant == recipe.model


def _mutate(data, section, key, value):
    d = copy.deepcopy(data)
    sec = d
    for part in section.split("."):
        sec = sec.setdefault(part, {})
    if value is _DELETE:
        del sec[key]
    else:
        sec[key] = value
    return d


_DELETE = object()

BAD = [
    # (section, key, value, text the message must contain)
    ("model", "Td_T", -0.1, "[model] Td_T"),
    ("model", "Kp_T", "fast", "expected a number"),
    ("model", "zeta", 0.0, "> 0"),
    ("model", "colour", 1.0, "unknown key"),
    ("model", "fn_hz", _DELETE, "missing required key"),
    ("limits", "rpm_min", 3000.0, "rpm_min"),
    ("limits", "z_max_mm", 5.0, "z_min_mm"),
    ("limits", "rpm_rate", 0.0, "[limits] rpm_rate"),
    ("operating_point", "rpm", 1500.0, "outside [limits]"),
    ("controller.integral", "Kc_T", -1.0, "[controller.integral] Kc_T"),
    ("controller.integral", "Kc_X", 1.0, "unknown key"),
    ("controller.integral", "Khat_Z", 0.01, "[controller.integral] Khat_Z"),
    ("controller.smith", "Khat_Z", -0.01, "[controller.smith] Khat_Z"),
    ("plant", "Td_F", 0.01, "fixed latencies"),
    ("plant", "wn", 3.0, "[plant] takes [model] keys"),
    ("cell", "robot_rate_hz", 40.0, "robot_rate_hz"),
    ("cell", "seed", 1.5, "expected an integer"),
    ("weld", "loops", "all", "one of"),
    ("supervisor", "T_max_degC", 600.0, "below the solidus"),
    ("supervisor", "hold_timeout_s", 0.0, "> 0"),
    ("weld", "T_ref_degC", [[5.0, 550.0], [1.0, 560.0]], "must not decrease"),
]


@pytest.mark.parametrize(("section", "key", "value", "text"), BAD)
def test_bad_values_name_the_key(recipe_data, section, key, value, text):
    data = _mutate(recipe_data, section, key, value)
    with pytest.raises(ConfigError) as exc:
        recipe_from_dict(data, "bad.toml")
    msg = str(exc.value)
    assert msg.startswith("bad.toml: ")
    assert text in msg


def test_unknown_section_and_controller(recipe_data):
    with pytest.raises(ConfigError, match=r"\[modle\].*unknown section"):
        recipe_from_dict({**recipe_data, "modle": {}}, "x.toml")
    d = copy.deepcopy(recipe_data)
    d["controller"]["pid"] = {}
    with pytest.raises(ConfigError, match=r"controller.pid.*unknown controller"):
        recipe_from_dict(d, "x.toml")


def test_missing_section(recipe_data):
    d = {k: v for k, v in recipe_data.items() if k != "limits"}
    with pytest.raises(ConfigError, match=r"\[limits\]: missing required section"):
        recipe_from_dict(d, "x.toml")


def test_plant_override_changes_only_the_plant(make_recipe):
    r = make_recipe(plant={"Kp_T": 0.052, "Td_F": 0.35})
    assert r.plant.Kp_T == 0.052 and r.plant.Td_F == 0.35
    assert r.model.Kp_T == 0.04 and r.model.Td_F == 0.3
    assert r.plant.fn_hz == r.model.fn_hz


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_recipe(tmp_path / "nope.toml")
    bad = tmp_path / "syntax.toml"
    bad.write_text("[model\nKp_T = 1\n")
    with pytest.raises(ConfigError, match="TOML syntax"):
        load_recipe(bad)


def test_recipe_file_round_trip(tmp_path):
    from fswmpc.recipe import recipe_text

    path = tmp_path / "r.toml"
    path.write_text(recipe_text().replace("Kp_T = 0.04", "Kp_T = 0.05"))
    assert load_recipe(path).model.Kp_T == 0.05


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_ANY = st.one_of(
    st.none().map(lambda _: "text"),
    st.booleans(),
    st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(-1e3, 1e3), max_size=3),
)
_FIELDS = [
    ("model", k) for k in ("Kp_T", "tau_T", "Td_T", "Kp_W", "Kp_Z", "K_F", "tau_z", "zeta", "fn_hz", "Td_F")
] + [("limits", k) for k in ("rpm_min", "rpm_max", "z_min_mm", "z_max_mm", "rpm_rate", "z_rate")] + [
    ("cell", "robot_rate_hz"),
    ("cell", "seed"),
    ("weld", "T_ref_degC"),
    ("weld", "loops"),
    ("plant", "Td_T"),
]


@settings(max_examples=150, deadline=None)
@given(field=st.sampled_from(_FIELDS), value=_ANY)
def test_any_value_is_accepted_or_named(recipe_data, field, value):
    """Whatever a user writes into a recipe, the result is a recipe or a ConfigError naming the key."""
    section, key = field
    data = copy.deepcopy(recipe_data)
    data.setdefault(section, {})[key] = value
    try:
        recipe_from_dict(data, "fuzz.toml")
    except ConfigError as exc:
        assert str(exc).startswith("fuzz.toml: [")
