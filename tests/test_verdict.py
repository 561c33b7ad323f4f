"""The weld verdict (fswmpc.verdict): the live supervisor's rules on a simulated run, and the
process's own outcomes, in simulate / compare / robustness and in select's choice."""

from __future__ import annotations

import json
import types
from pathlib import Path

import pytest
import tomli_w

from fswmpc.cli import main
from fswmpc.recipe import default_recipe_path
from fswmpc.robustness.summary import BadRun, ControllerSummary
from fswmpc.schema import load_toml
from fswmpc.verdict import allowed, rule_events

DATA = Path(__file__).parent / "data" / "recipes"
#: The hotter, stiffer, slower plant the MPC runs away on in fig22 (the paper's controller does not).
HOT_PLANT = {"Kp_T": 0.06, "K_F": 700.0, "fn_hz": 0.5}


@pytest.fixture(scope="module")
def hot_plant_path(tmp_path_factory):
    table = load_toml(default_recipe_path())
    table["plant"] = dict(HOT_PLANT)
    path = tmp_path_factory.mktemp("verdict") / "hot_plant.toml"
    path.write_text(tomli_w.dumps(table))
    return path


def test_the_mpc_would_abort_on_fig22_against_a_hot_soft_plant_and_the_papers_controller_does_not(
    hot_plant_path, capsys
):
    """The MPC as shipped hands over to the paper's law when it sees the softening (no runaway), but its
    overshoot before that still takes the probe past T_max: the verdict says the weld would have been
    aborted (P03). The paper's controller welds the same plant cleanly."""
    args = ["compare", "--scenario", "fig22", "--duration", "12", "--recipe", str(hot_plant_path)]
    assert main([*args, "--controllers", "integral,mpc", "--json"]) == 0
    paper, mpc = (r["verdict"] for r in json.loads(capsys.readouterr().out))
    assert mpc["would_abort"] and not mpc["ok"]
    assert mpc["abort_rule"] == "P03" and "P03" in mpc["rules"]  # the over-temperature rule, from the supervisor
    assert paper["ok"] and not paper["runaway"] and not paper["would_abort"] and paper["rules"] == []
    assert paper["peak_process_T_degC"] < paper["T_max_degC"] and paper["z_at_limit_s"] == 0.0
    assert paper["runaway_windows"] < 0.5
    assert main(["simulate", "--scenario", "fig22", "--duration", "12", "--recipe", str(hot_plant_path)]) == 0
    assert "  verdict: ok: peak process T 566" in capsys.readouterr().out


def test_a_linear_mpc_without_its_softening_check_is_judged_a_runaway(hot_plant_path):
    """The runaway the softening check exists for: with the check off the MPC keeps plunging while the
    force falls, past the solidus, z* at its limit; the verdict names it."""
    import numpy as np

    from fswmpc.controllers import make_controller
    from fswmpc.controllers.mpc.handover import SofteningRule, SofteningWatch
    from fswmpc.loop import simulate
    from fswmpc.recipe import load_recipe
    from fswmpc.scenarios import get_scenario

    recipe = load_recipe(hot_plant_path)
    ctrl = make_controller("mpc", recipe)
    ctrl.watch = SofteningWatch(recipe, ctrl.Ts, SofteningRule(fall_windows=np.inf))  # the check off
    v = simulate(recipe, get_scenario("fig22", recipe).with_duration(12.0), ctrl).verdict
    assert v.runaway and v.would_abort and not v.ok and v.abort_rule == "P03"
    assert v.peak_process_T_degC > v.solidus_degC and v.z_at_limit_s > 0.5 and v.force_collapse
    assert v.runaway_windows > 2.0


def test_an_open_loop_is_judged_on_what_the_process_did():
    """fig20's 0.5 mm z* step as the paper made it (in its units, not mapped onto the recipe), open
    loop, on a hotter and stiffer process: the plunge heats it past the solidus and the force
    collapses; no runaway, since no loop plunged after it."""
    from fswmpc.loop import simulate
    from fswmpc.recipe import load_recipe
    from fswmpc.scenarios import SCENARIOS

    hot = load_recipe(DATA / "hot_stiff_c.toml")
    v = simulate(hot, SCENARIOS["fig20"].with_duration(26.0), "integral").verdict
    assert not v.ok and v.force_collapse and not v.runaway and v.runaway_windows > 2.0
    assert v.abort_rule == "P03" and v.peak_process_T_degC > v.solidus_degC
    assert "collapse" in v.kinds and "T_max" in v.kinds


def test_the_verdict_takes_every_rule_code_the_supervisor_writes_and_no_other():
    observed = [
        (1.0, "hold", "P06 thermocouple unusable; P05 axial force jumped +900 N"),
        (1.5, "hold", "P06 thermocouple unusable"),  # the same rule again: once
        (2.0, "abort", "X42 a rule the table gains later; its detail, with no code"),
    ]
    events = rule_events(observed)
    assert [(e.action, e.code) for e in events] == [("hold", "P06"), ("hold", "P05"), ("abort", "X42")]
    assert events[2].t_s == 2.0 and events[2].reason == "X42 a rule the table gains later"


def test_allow_accepts_a_problem_by_its_action_its_rule_or_its_kind():
    assert allowed("degrade P04", ("P04",)) and allowed("degrade P04", ("degrade",))
    assert not allowed("abort P03", ("P04", "degrade")) and allowed("runaway", ("any",))
    assert not allowed("runaway", ("z_limit",))


def _summary(name: str, ok: float, bad: tuple[BadRun, ...], inside: float = 1.0) -> ControllerSummary:
    return ControllerSummary(
        controller=name,
        runs=10,
        ok=ok,
        runaway=0.0,
        would_abort=0.0,
        linear_stable=1.0,
        inside=inside,
        violation_free=1.0,
        stats={},
        per_scenario={},
        worst_case=0.5,
        iae_median=1.0,
        effort_median=0.01,
        least_damping=0.1,
        worst_draws=(),
        bad_runs=bad,
    )


def test_select_never_chooses_a_controller_with_a_bad_draw_unless_allowed(monkeypatch):
    from fswmpc.robustness import selection

    runaway = (BadRun(4, "fig22", "runaway", ("runaway: ...",), ("runaway",)),)
    hot = (BadRun(2, "fig25", "degrade P04", ("the supervisor would degrade ...",), ("degrade P04",)),)
    summaries = [
        _summary("mpc", 0.9, runaway, inside=1.0),  # inside the windows more often, but one runaway
        _summary("smith", 0.9, hot, inside=0.9),
        _summary("integral", 0.8, hot + hot, inside=0.5),
    ]
    monkeypatch.setattr(selection, "tune_all", lambda *a: ({"weld": {}}, {}, {}))
    monkeypatch.setattr(selection, "summarize", lambda result: summaries)

    def choose(allow):
        return selection.select(types.SimpleNamespace(source="<test>"), ("fig22",), 10, 1, lambda spec: None, allow)

    none = choose(())
    assert not none.clean and none.chosen == "mpc"  # the least bad: first by the score
    words = selection.explain(none)
    assert words[:3] == [
        "mpc: 9 of 10 runs ok, 1 runaway (draw 4)",
        "smith: 9 of 10 runs ok, 1 degrade P04 (draw 2)",
        "integral: 8 of 10 runs ok, 2 degrade P04 (draw 2)",
    ]
    assert words[3].startswith("WARNING: no candidate is free of bad weld verdicts; mpc is the least bad")
    degrade = choose(("P04",))
    assert degrade.clean and degrade.chosen == "smith" and degrade.recipe_table["weld"]["controller"] == "smith"
    assert "smith over mpc: mpc has 1 run with a bad weld verdict" in selection.explain(degrade)


def test_select_allow_words_are_checked(capsys):
    assert main(["select", "--allow", "P99", "--samples", "1"]) == 2
    assert "no such safety rule" in capsys.readouterr().err
    assert main(["select", "--allow", "hot", "--samples", "1"]) == 2
    assert "--allow hot: unknown" in capsys.readouterr().err


def test_select_with_no_clean_candidate_writes_the_least_bad_with_a_warning_and_exits_3(tmp_path, capsys, monkeypatch):
    from fswmpc.recipe import load_recipe
    from fswmpc.robustness import selection
    from fswmpc.robustness.sweep import SweepResult, SweepSpec

    paper = load_recipe()
    bad = (BadRun(0, "fig22", "runaway", ("runaway: ...",), ("runaway",)),)
    ranked = [_summary("mpc", 0.9, bad), _summary("integral", 0.8, bad + bad)]
    table = {**paper.raw, "weld": {**paper.raw["weld"], "controller": "mpc"}}
    spec = SweepSpec(table, paper.source, ("integral", "mpc"), ("fig22",), 1, 1)

    def fake_select(recipe, scenarios, samples, seed, run, allow):
        return selection.Selection(table, {}, {}, SweepResult(spec), ranked, ranked, "mpc", False, allow)

    monkeypatch.setattr(selection, "select", fake_select)
    out = tmp_path / "chosen.toml"
    args = ["select", "--samples", "1", "--scenarios", "fig22", "--json", "--out", str(out)]
    assert main(args) == 3
    data = json.loads(capsys.readouterr().out)
    assert data["chosen"] == "mpc" and data["clean"] is False
    assert any(w.startswith("WARNING: no candidate is free of bad weld verdicts") for w in data["why"])
    first = out.read_text().splitlines()[0]
    assert "chosen: mpc" in first and "WARNING: the least bad" in first
