"""The static decoupling defaults to the model's (Kp_W K_F, Kp_Z Kp_T); a stale one is warned about."""

from __future__ import annotations

from pathlib import Path

import pytest

from fswmpc.cli import main
from fswmpc.recipe import load_recipe
from fswmpc.recipe.decoupling import model_decoupling, stale_decoupling

DATA = Path(__file__).parent / "data" / "recipes"


def test_a_recipe_that_sets_no_decoupling_gets_its_models(make_recipe):
    stiff = load_recipe(DATA / "hot_stiff_b.toml")  # K_F 700 N/mm, no Khat_W in the file
    for name in ("integral", "smith"):
        assert stiff.controller(name).Khat_W == pytest.approx(0.5 * 700.0)
        assert stiff.controller(name).Khat_Z == 0.0
    coupled = make_recipe(model={"Kp_Z": 0.002})  # the paper's file sets Khat_Z = 0: kept, and stale
    assert coupled.controller("integral").Khat_Z == 0.0
    assert model_decoupling(coupled.model)["Khat_Z"] == pytest.approx(0.002 * 0.04)
    assert any("Khat_Z = 0 mm/rpm differs from the model's Kp_Z * Kp_T" in w for w in stale_decoupling(coupled))


def test_recipe_check_warns_on_a_stale_decoupling_and_not_on_the_papers(capsys):
    assert main(["recipe", "check", str(DATA / "hot_stiff_a.toml")]) == 0
    out = capsys.readouterr().out
    assert "warning: [controller.integral] Khat_W = 250 rpm/mm differs from the model's Kp_W * K_F = 450" in out
    assert "[controller.smith] Khat_W = 250" in out and "(44 % off)" in out
    assert main(["recipe", "check", "paper"]) == 0
    assert "warning" not in capsys.readouterr().out
    assert stale_decoupling(load_recipe(DATA / "hot_stiff_b.toml")) == []
