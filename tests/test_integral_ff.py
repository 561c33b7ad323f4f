"""integral_ff: the paper's law with the MPC's set-point preview, for a like-for-like comparison."""

from __future__ import annotations

import numpy as np

from fswmpc.loop import simulate
from fswmpc.robustness.linear import linear_verdict
from fswmpc.scenarios import get_scenario


def test_the_preview_changes_only_the_set_point_path(recipe):
    """fig29 holds its set-points: the preview adds nothing, the runs are the paper's law's to the bit;
    on fig22's force steps the same law with the preview tracks with a third of the error."""
    sc = get_scenario("fig29", recipe).with_duration(15.0)
    a, b = simulate(recipe, sc, "integral"), simulate(recipe, sc, "integral_ff")
    assert np.array_equal(a.trace["z_cmd_mm"], b.trace["z_cmd_mm"])
    assert np.array_equal(a.trace["rpm_cmd"], b.trace["rpm_cmd"])
    steps = get_scenario("fig22", recipe).with_duration(25.0)
    paper, ff = simulate(recipe, steps, "integral"), simulate(recipe, steps, "integral_ff")
    assert ff.metrics.iae_F < 0.4 * paper.metrics.iae_F  # 60 s: 1318 against 4068 N s
    assert ff.verdict.ok and ff.metrics.limit_violations == 0
    # the feedback loop is the paper's: the same linear closed loop on a plant off the model
    stiff = recipe.model.replace(K_F=1.3 * recipe.model.K_F)
    assert linear_verdict(recipe, "integral_ff", stiff).radius == linear_verdict(recipe, "integral", stiff).radius


def test_each_scenario_says_whether_a_gain_there_is_tracking_or_disturbance_rejection():
    from fswmpc.metrics import scenario_purpose
    from fswmpc.scenarios import SCENARIOS

    purpose = {name: scenario_purpose(sc) for name, sc in SCENARIOS.items()}
    assert {n for n, p in purpose.items() if p == "tracking"} == {"fig21", "fig22", "fig25", "fig26"}
    assert {n for n, p in purpose.items() if p == "disturbance rejection"} == {"fig23a", "fig23b", "fig29", "corner"}
    assert purpose["fig27"] == "both" and purpose["fig20"] == "open loop"
    assert scenario_purpose(SCENARIOS["fig21"].with_loops("force")) == "regulation"  # its sinusoid is T*'s
