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
    ("model", "zeta", 0.0, ">= 0.01"),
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


CROSS = [
    # (changes {section: {key: value}}, where the message points, words in it)
    ({"supervisor": {"T_max_degC": 545.0}}, "[supervisor] T_max_degC", "set-point ([weld] T_ref_degC: 560"),
    (
        {"supervisor": {"T_max_degC": 550.0}, "weld": {"T_ref_degC": [[0.0, 540.0]]}},
        "[supervisor] T_max_degC",
        "operating point ([operating_point] T_degC = 550",
    ),
    ({"supervisor": {"T_max_degC": 560.0}}, "[supervisor] T_max_degC", "highest temperature set-point"),
    ({"weld": {"T_ref_degC": [[0.0, 550.0], [5.0, 577.0]]}}, "[supervisor] T_max_degC", "577"),
    ({"supervisor": {"T_degrade_degC": 560.0}}, "[supervisor] T_degrade_degC", "560 < T_degrade_degC < 575"),
    ({"supervisor": {"T_degrade_degC": 575.0}}, "[supervisor] T_degrade_degC", "not between"),
    ({"supervisor": {"T_degrade_degC": 580.0}}, "[supervisor] T_degrade_degC", "T_max_degC (575 degC)"),
    ({"weld": {"T_ref_degC": [[0.0, 570.0]]}}, "[supervisor] T_degrade_degC", "570 < T_degrade_degC"),
    (
        {"weld": {"T_ref_degC": [[0.0, 540.0]]}, "operating_point": {"T_degC": 569.0}},
        "[supervisor] T_degrade_degC",
        "operating point",
    ),
    ({"supervisor": {"F_max_N": 4500.0}}, "[supervisor] F_max_N", "[weld] F_ref_N = 4500 N"),
    ({"supervisor": {"F_max_N": 3000.0}}, "[supervisor] F_max_N", "[operating_point] F_N = 4000 N"),
    ({"supervisor": {"F_min_N": 4000.0}}, "[supervisor] F_min_N", "[operating_point] F_N"),
    ({"weld": {"F_ref_N": [[0.0, 4000.0], [3.0, 800.0]]}}, "[supervisor] F_min_N", "[weld] F_ref_N = 800 N"),
    ({"weld": {"F_ref_N": [[0.0, 9500.0]]}}, "[supervisor] F_max_N", "[weld] F_ref_N = 9500 N"),
    ({"supervisor": {"F_min_N": 9500.0}}, "[supervisor] F_min_N", "not below F_max_N"),
    ({"supervisor": {"z_clear_mm": 7.0}}, "[supervisor] z_clear_mm", "z_clear_mm < 7 mm"),
    ({"supervisor": {"z_clear_mm": 12.0}}, "[supervisor] z_clear_mm", "[limits] z_min_mm"),
    ({"supervisor": {"step_budget_s": 0.05}}, "[supervisor] step_budget_s", "control period (0.05 s"),
    ({"cell": {"control_rate_hz": 50.0}}, "[supervisor] step_budget_s", "control_rate_hz = 50"),
    ({"supervisor": {"watchdog_s": 0.09}}, "[supervisor] watchdog_s", "2 control periods (0.1 s"),
    ({"supervisor": {"unusable_window_s": 0.5}}, "[supervisor] unusable_window_s", "hold_timeout_s (0.5 s)"),
    ({"supervisor": {"hold_timeout_s": 3.0}}, "[supervisor] unusable_window_s", "hold_timeout_s (3 s)"),
    # bounds against absurd values
    ({"supervisor": {"hold_timeout_s": 1e9}}, "[supervisor] hold_timeout_s", "<= 5 s"),
    ({"supervisor": {"frozen_s": 1e9}}, "[supervisor] frozen_s", "<= 10 s"),
    ({"supervisor": {"step_budget_s": 1e9}}, "[supervisor] step_budget_s", "<= 1 s"),
    ({"limits": {"rpm_rate": 1e12}}, "[limits] rpm_rate", "<= 20000 rpm/s"),
    ({"limits": {"z_rate": 1e3}}, "[limits] z_rate", "<= 50 mm/s"),
    ({"limits": {"rpm_max": 1e308}}, "[limits] rpm_max", "<= 30000 rpm"),
    ({"limits": {"z_min_mm": -1e6}}, "[limits] z_min_mm", ">= -1000"),
    ({"limits": {"z_max_mm": 1e6}}, "[limits] z_max_mm", "<= 1000"),
    ({"cell": {"seed": -1}}, "[cell] seed", ">= 0"),
    ({"weld": {"duration_s": 1e9}}, "[weld] duration_s", "<= 3600 s"),
    ({"cell": {"control_rate_hz": 1e9}}, "[cell] control_rate_hz", "<= 1000 Hz"),
    ({"cell": {"plant_rate_hz": 1e9}}, "[cell] plant_rate_hz", "<= 2000 Hz"),
    ({"cell": {"tc_rate_hz": 1e9}}, "[cell] tc_rate_hz", "<= 2000 Hz"),
    ({"cell": {"force_rate_hz": 1e9}}, "[cell] force_rate_hz", "<= 10000 Hz"),
    ({"cell": {"link_latency_s": 1e9}}, "[cell] link_latency_s", "<= 1 s"),
    ({"controller": {"mpc": {"horizon_s": 1e9}}}, "[controller.mpc] horizon_s", "<= 10 s"),
    ({"controller": {"mpc": {"max_iter": 10**9}}}, "[controller.mpc] max_iter", "<= 100000"),
    ({"controller": {"mpc": {"time_budget_ms": 1e9}}}, "[controller.mpc] time_budget_ms", "<= 1000 ms"),
    (
        {
            "cell": {"control_rate_hz": 100.0},
            "supervisor": {"step_budget_s": 0.005},
            "controller": {"mpc": {"horizon_s": 3.0}},
        },
        "[controller.mpc] horizon_s",
        "300 control periods",
    ),
    ({"limits": {"rpm_max": 10**400}}, "[limits] rpm_max", "far out of range"),
]


def _with(data, changes):
    d = copy.deepcopy(data)
    for section, table in changes.items():
        target = d.setdefault(section, {})
        for key, value in table.items():
            if isinstance(value, dict):
                target.setdefault(key, {}).update(value)
            else:
                target[key] = value
    return d


@pytest.mark.parametrize(("changes", "where", "words"), CROSS)
def test_cross_checks_and_bounds(recipe_data, changes, where, words):
    with pytest.raises(ConfigError) as exc:
        recipe_from_dict(_with(recipe_data, changes), "bad.toml")
    assert exc.value.where == where, str(exc.value)
    assert words in exc.value.problem, str(exc.value)
    assert "\n" not in str(exc.value)


def test_cross_checks_accept_the_edges_inside(recipe_data):
    """Values just inside every cross-check pass: the checks are strict only where the brief says so."""
    ok = {
        "supervisor": {
            "T_max_degC": 562.0,
            "T_degrade_degC": 561.0,
            "F_max_N": 4501.0,
            "F_min_N": 3999.0,
            "z_clear_mm": 6.99,
            "step_budget_s": 0.049,
            "watchdog_s": 0.1,
            "unusable_window_s": 0.51,
            "unusable_max": 10,  # fewer than the window's 10.2 periods
            "exit_margin_s": 0.21,  # 2 robot ticks + the link latency
        }
    }
    r = recipe_from_dict(_with(recipe_data, ok), "edge.toml")
    assert r.supervisor.watchdog_s == 2 * r.control_period_s


def test_non_finite_numbers_anywhere_in_a_file(tmp_path):
    from fswmpc.recipe import recipe_text

    text = recipe_text()
    for old, new, where in [
        ("Kp_T = 0.04 ", "Kp_T = nan ", "[model] Kp_T"),
        (
            "T_ref_degC = [[0.0, 550.0], [20.0, 560.0]]",
            "T_ref_degC = [[0.0, 550.0], [20.0, inf]]",
            "[weld] T_ref_degC[1][1]",
        ),
        ("frozen_s = 0.5", "frozen_s = -inf", "[supervisor] frozen_s"),
        ("Kc_T = 20.0", "Kc_T = +nan", "[controller.integral] Kc_T"),
    ]:
        assert old in text
        path = tmp_path / "nan.toml"
        path.write_text(text.replace(old, new, 1))
        with pytest.raises(ConfigError) as exc:
            load_recipe(path)
        assert exc.value.where == where and "not a finite number" in exc.value.problem, str(exc.value)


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
    st.integers(-(10**6), 10**6),
    st.integers(-(10**400), 10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(-1e3, 1e3), max_size=3),
)
_FIELDS = (
    [("model", k) for k in ("Kp_T", "tau_T", "Td_T", "Kp_W", "Kp_Z", "K_F", "tau_z", "zeta", "fn_hz", "Td_F")]
    + [("limits", k) for k in ("rpm_min", "rpm_max", "z_min_mm", "z_max_mm", "rpm_rate", "z_rate")]
    + [
        ("cell", "robot_rate_hz"),
        ("cell", "seed"),
        ("cell", "control_rate_hz"),
        ("cell", "plant_rate_hz"),
        ("weld", "T_ref_degC"),
        ("weld", "F_ref_N"),
        ("weld", "duration_s"),
        ("weld", "loops"),
        ("plant", "Td_T"),
        ("operating_point", "T_degC"),
        ("operating_point", "F_N"),
    ]
    + [
        ("supervisor", k)
        for k in (
            "T_max_degC",
            "T_degrade_degC",
            "F_max_N",
            "F_min_N",
            "z_clear_mm",
            "step_budget_s",
            "watchdog_s",
            "hold_timeout_s",
            "unusable_window_s",
        )
    ]
)


@settings(max_examples=300, deadline=None)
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
