"""The floor a misplaced part leaves under any table read by position (fswmpc.learning.floor)."""

from __future__ import annotations

import pytest

from fswmpc.learning.floor import misalignment_floor_degC
from fswmpc.learning.repeat import Variation, repeat_welds, varied, with_feedforward
from fswmpc.loop import simulate
from fswmpc.recipe import load_recipe
from fswmpc.scenarios import SCENARIOS


def test_floor_is_zero_in_place_and_grows_with_the_shift_on_a_ramp():
    recipe, sc = load_recipe(), SCENARIOS["fig29"]
    assert misalignment_floor_degC(sc, recipe, 0.0) == 0.0
    f = [misalignment_floor_degC(sc, recipe, d) for d in (0.25, 0.5, 1.0)]
    # on the plate's first ramp (456 rpm-equivalent/s) the residual is Kp_T x slope x shift / speed
    assert f[2] == pytest.approx(0.04 * 0.25 * 1150 / (0.35 * 1.8) * 1.0 / 5.0, rel=0.02)
    assert f[0] == pytest.approx(f[2] / 4, rel=0.02) and f[1] == pytest.approx(f[2] / 2, rel=0.02)
    assert misalignment_floor_degC(sc, recipe, -1.0) == pytest.approx(f[2], rel=0.02)


@pytest.mark.slow
def test_no_controller_beats_the_floor_with_a_table_learned_in_place():
    recipe = load_recipe()
    sc = SCENARIOS["fig29"]
    res = repeat_welds(recipe, sc, "integral", 4, jitter_mm=0.0, plate_degC=0.0, seed=7, keep_traces=False)
    in_place = res.iterations[-1].metrics.max_abs_err_T
    table = with_feedforward(recipe, res.feedforward)
    for c, shift in (("mpc", 1.0), ("integral", -1.0)):  # the part later / earlier than learned
        floor = misalignment_floor_degC(sc, recipe, shift)
        assert floor > 2.0 * in_place  # the table works where it was learned; the shift is what is left
        dip = simulate(table, varied(sc, recipe, Variation(11, shift, 0.0)), c, seed=11).metrics.max_abs_err_T
        assert dip >= floor, (c, shift, dip, floor)


def test_repeat_reports_each_welds_floor(capsys):
    import json

    from fswmpc.cli import main

    assert main(["simulate", "--scenario", "fig29", "--repeat", "1", "--json"]) == 0
    it = json.loads(capsys.readouterr().out)["iterations"][0]
    floor = misalignment_floor_degC(SCENARIOS["fig29"], load_recipe(), it["variation"]["jitter_mm"])
    assert it["floor_degC"] == pytest.approx(floor) and it["floor_degC"] > 0
