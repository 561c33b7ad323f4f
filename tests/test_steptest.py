"""Step-test programs: planned inside the limits, validated like recipes, runnable by simulate."""

from __future__ import annotations

import numpy as np
import pytest

from fswmpc.cli import main
from fswmpc.identification.steptest import load_program, plan_steps, program_from_dict
from fswmpc.limits import count_limit_hits, count_violations
from fswmpc.logformat import read_log
from fswmpc.recipe import load_recipe
from fswmpc.schema import ConfigError


@pytest.fixture(scope="module")
def recipe():
    return load_recipe()


def test_plan_inside_limits_rates_and_alternating_parity(recipe):
    plan = plan_steps(recipe)
    prog = plan.program
    Ts = recipe.control_period_s
    t = np.arange(int(round(prog.duration_s / Ts))) * Ts
    rpm, z = prog.rpm_profile()(t), prog.z_profile()(t)
    assert count_violations(rpm, z, recipe.limits, Ts) == 0
    assert count_limit_hits(rpm, z, recipe.limits, Ts) == 0  # never on a bound, never at the full rate
    first = [np.flatnonzero(np.abs(np.diff(u)) > 1e-9) + 1 for u in (rpm, z)]
    starts = [int(k) for f in first for i, k in enumerate(f) if i == 0 or f[i - 1] != k - 1]
    assert len(starts) == plan.rpm_steps + plan.z_steps
    parities = [k % 2 for k in sorted(starts)]
    assert all(a != b for a, b in zip(parities, parities[1:], strict=False))
    # predicted temperature stays below the softening onset with margin
    assert recipe.operating_point.T_degC + plan.T_excursion_degC < recipe.material.soften_onset_degC - 5


def test_program_toml_round_trip(recipe, tmp_path):
    plan = plan_steps(recipe, rpm_steps=4, z_steps=4)
    path = tmp_path / "plan.toml"
    path.write_text(plan.toml(recipe))
    assert load_program(path, recipe) == plan.program


@pytest.mark.parametrize(
    ("edit", "where", "text"),
    [
        (
            lambda p: p["rpm"].__setitem__(1, [1.0, 3000.0]),
            "[program] rpm[1]",
            "outside [limits] rpm_min..rpm_max",
        ),
        (
            lambda p: p["z_mm"].__setitem__(1, [1.0, 13.0]),
            "[program] z_mm[1]",
            "faster than [limits] z_rate",
        ),
        (lambda p: p.__setitem__("speed", 1.0), "[program] speed", "unknown key"),
        (
            lambda p: p.__setitem__("duration_s", 0.5),
            "[program] duration_s",
            "must cover every point",
        ),
    ],
)
def test_program_errors_name_the_key(recipe, edit, where, text):
    table = {
        "duration_s": 5.0,
        "rpm": [[0.0, 2000.0], [1.0, 2000.0]],
        "z_mm": [[0.0, 10.5], [1.0, 10.5]],
    }
    edit(table)
    with pytest.raises(ConfigError) as err:
        program_from_dict({"program": table}, recipe, "p.toml")
    assert err.value.source == "p.toml" and err.value.where == where and text in err.value.problem


def test_cli_plan_then_simulate_program_writes_a_readable_log(tmp_path, capsys):
    plan_path, log_path = tmp_path / "plan.toml", tmp_path / "log.csv"
    assert main(["plan-steps", "--rpm-steps", "2", "--z-steps", "2", "--out", str(plan_path)]) == 0
    assert main(["simulate", "--program", str(plan_path), "--log", str(log_path)]) == 0
    out = capsys.readouterr().out
    assert "limit_violations       0" in out
    log = read_log(log_path)
    prog = load_program(plan_path, load_recipe())
    np.testing.assert_allclose(log.rpm_cmd, prog.rpm_profile()(log.t_s), atol=0.01)  # %.6g
    np.testing.assert_allclose(log.z_cmd_mm, prog.z_profile()(log.t_s), atol=1e-4)
    assert main(["simulate", "--program", str(plan_path), "--loops", "both"]) == 2
    assert "--loops does not apply" in capsys.readouterr().err
