"""Derived recipes (tune --out, select --out, a sweep's worst draws) keep their source's comments,
units and layout, and read back as the table they were written from."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from fswmpc.cli import main
from fswmpc.recipe import load_recipe, recipe_description, write_derived_recipe
from fswmpc.robustness.tuning import tuned_recipe_table

DATA = Path(__file__).parent / "data" / "recipes"
HOT = DATA / "hot_stiff_a.toml"


def _comment_lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.lstrip().startswith("#")]


def test_tune_out_edits_the_source_document_and_writes_the_models_decoupling(tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    assert main(["tune", "--controller", "integral", "--recipe", str(HOT), "--out", str(out), "--json"]) == 0
    section = json.loads(capsys.readouterr().out)["section"]
    assert section["Khat_W"] == 450.0 and section["Khat_Z"] == 0.0  # the model's, not the source's stale 250
    source, written = HOT.read_text(), out.read_text()
    head = written.splitlines()[:2]
    assert head[0].startswith(f"# fswmpc recipe: {recipe_description(load_recipe(HOT))}; integral tuned")
    assert head[1] == f"# from {HOT}"
    # every comment line of the source but its description is kept, in order
    assert _comment_lines(written)[2:] == _comment_lines(source)[1:]
    lines = written.splitlines()
    # a changed value keeps its comment and says what it was; an unchanged line is the source's own
    assert any(ln.startswith("Khat_W = 450.0") and ln.endswith("(= Kp_W * K_F) (was 250)") for ln in lines)
    assert "Kc_T = 75.0      # rpm/(degC s), delay-free temperature loop: GM 11.8 dB, PM 65 deg" in lines
    assert "Kp_T = { rel = 0.2 }    # assumed: another plate, tool or pose moves a gain this much" in lines
    assert "[uncertainty.Kp_T]" not in written
    tuned = load_recipe(out)
    assert tuned.controller("integral").Khat_W == 450.0 == tuned.model.Kp_W * tuned.model.K_F
    assert tomllib.loads(written) == tuned.raw


def test_a_new_section_and_key_get_their_units_and_a_removed_key_goes(tmp_path):
    base = load_recipe(HOT)
    table = tuned_recipe_table(base.raw, "mpc", {"weight_move_rpm": 30.0})
    table["weld"] = {**table["weld"], "controller": "mpc"}
    table["plant"] = {"K_F": 990.0}
    del table["controller"]["smith"]["Khat_Z"]
    out = tmp_path / "derived.toml"
    write_derived_recipe(out, table, base, "a test")
    lines = out.read_text().splitlines()
    assert "weight_move_rpm = 30.0  # weight of (dw* - reference move)^2 per full-rate move (rpm_rate Ts) (was 10)" in (
        lines
    )
    assert any(ln.startswith('controller = "mpc" # controller to weld with') for ln in lines)  # WeldParams' doc
    assert any(ln.startswith("K_F = 990.0 # N/mm, force DC gain") for ln in lines)  # [plant] K_F: ModelParams'
    smith = lines[lines.index(next(ln for ln in lines if ln.startswith("[controller.smith]"))) :]
    assert smith[1:5] == [
        "Kc_T = 75.0      # rpm/(degC s), delay-free temperature loop: GM 11.8 dB, PM 65 deg",
        "Kc_F = 0.0016    # mm/(N s), delay-free force loop: GM 6.6 dB (the resonance limits it)",
        "Khat_W = 250.0   # rpm/mm, static decoupling z* -> w*",
        "",
    ]
    assert tomllib.loads(out.read_text()) == table
