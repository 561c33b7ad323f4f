"""The fair test's criterion, the shifted last weld on the CLI, the jitter model and registration."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fswmpc.learning.fair import FairResult, ShiftResult, allowed_dip_degC
from fswmpc.learning.floor import misalignment_floor_degC
from fswmpc.learning.repeat import Variation, at_part, registered, repeat_welds, varied
from fswmpc.loop import simulate
from fswmpc.recipe import FeedforwardParams, load_recipe
from fswmpc.scenarios import SCENARIOS

FIG29 = SCENARIOS["fig29"]


def test_the_allowance_is_the_floor_line_plus_a_margin_and_in_place_the_stricter_bound():
    assert allowed_dip_degC(0.0) == pytest.approx(1.5)  # 1.5 + 0 is below the 2.0 asked in place
    assert allowed_dip_degC(0.25) == pytest.approx(1.5 + 3.65 * 0.25)
    assert allowed_dip_degC(-0.5) == pytest.approx(3.325)
    assert allowed_dip_degC(1.0) == pytest.approx(5.15) and allowed_dip_degC(-1.0) == pytest.approx(5.15)
    # the line's slope is fig29's floor per mm, as measured by the floor itself
    assert misalignment_floor_degC(FIG29, load_recipe(), 1.0) == pytest.approx(3.65, abs=0.01)


def test_a_shift_passes_only_if_every_seed_does_and_the_test_only_if_every_shift_does():
    ok = ShiftResult(1.0, (4.0, 5.15, 3.9), 3.65, allowed_dip_degC(1.0))
    bad = ShiftResult(0.0, (1.2, 1.51, 1.0), 0.0, allowed_dip_degC(0.0))
    assert ok.passed and ok.dip_degC == 5.15
    assert not bad.passed and bad.dip_degC == 1.51
    assert FairResult("x", (), (ok,)).passed and not FairResult("x", (), (ok, bad)).passed
    assert FairResult("x", (), (ok, bad)).worst is bad  # 0.01 over beats 0.0 under
    assert json.loads(json.dumps(FairResult("x", (1.0,), (ok, bad)).as_dict()))["passed"] is False


def test_a_part_shift_moves_the_plate_not_the_robots_ramp():
    recipe = load_recipe()
    moved = varied(FIG29, recipe, Variation(0, 1.0, 0.0))
    t = np.linspace(0.0, FIG29.duration_s, 2001)
    assert np.array_equal(moved.surface_mm(t), FIG29.surface_mm(t))  # the -3 mm ramp is the robot's path
    late = 1.0 / (FIG29.travel_mm_min / 60.0)  # 0.2 s at 300 mm/min
    assert np.allclose(moved.heat_rpm(t), FIG29.heat_rpm(t - late))  # the backing plate sits on the part


def test_simulate_repeat_shift_json_gives_the_last_welds_dip_and_floor(capsys):
    from fswmpc.cli import main

    argv = ["simulate", "--scenario", "fig29", "--repeat", "2", "--learn", "--shift", "-1", "--json"]
    assert main([*argv, "--controller", "integral"]) == 0
    out = json.loads(capsys.readouterr().out)
    first, last = out["iterations"]
    assert first["variation"]["jitter_mm"] == 0.0 and last["variation"]["jitter_mm"] == -1.0
    assert out["shift_mm"] == -1.0
    assert out["dip_degC"] == pytest.approx(last["metrics"]["max_abs_err_T"])
    assert out["floor_degC"] == pytest.approx(misalignment_floor_degC(FIG29, load_recipe(), -1.0))
    assert out["dip_degC"] >= out["floor_degC"]


def test_bad_shift_is_refused(capsys):
    from fswmpc.cli import main

    assert main(["simulate", "--scenario", "fig29", "--shift", "nan"]) == 2
    assert "--shift" in capsys.readouterr().err


def _table() -> FeedforwardParams:
    return FeedforwardParams(position_mm=[0.0, 100.0, 110.0, 300.0], rpm=[0.0, 0.0, 200.0, 200.0], z_mm=[0.0] * 4)


def test_a_registered_weld_reads_the_table_by_part_position():
    recipe = load_recipe()
    ff = _table()
    moved = at_part(ff, 0.8)
    assert moved.position_mm == pytest.approx([0.8, 100.8, 110.8, 300.8]) and moved.rpm == ff.rpm
    assert at_part(ff, 0.0) is ff and at_part(None, 1.0) is None
    # simulated: the part 0.8 mm on, the weld told so; the table it applies is the original's at the
    # robot's position less 0.8 mm
    from fswmpc.learning.repeat import with_feedforward

    sc = FIG29.with_duration(25.0)
    res = simulate(
        registered(with_feedforward(recipe, ff), 0.8), varied(sc, recipe, Variation(3, 0.8, 0.0)), "integral"
    )
    tr = res.trace
    pos = tr["position_mm"]
    want = ff.along(pos - 0.8)[0]
    # 20 rpm/mm at 5 mm/s is well inside the rate limit, so the law applies the table as it is
    assert np.max(np.abs(tr["rpm_ff"] - want)) < 1e-6
    assert np.max(np.abs(tr["rpm_ff"] - ff.along(pos)[0])) == pytest.approx(20.0 * 0.8)  # not the robot's position


def test_a_registered_series_knows_its_parts_place_and_learns_in_part_positions():
    recipe = load_recipe()
    res = repeat_welds(recipe, FIG29, "integral", 2, seed=11, keep_traces=False, registration_mm=0.0)
    for it in res.iterations:
        v = it.variation
        assert v.registered_mm == pytest.approx(v.jitter_mm) and it.floor_degC == 0.0
    told = repeat_welds(recipe, FIG29, "integral", 2, seed=11, keep_traces=False, registration_mm=0.3)
    for a, b in zip(res.iterations, told.iterations, strict=True):
        assert a.variation.jitter_mm == b.variation.jitter_mm  # the same parts, only the registration differs
        assert abs(b.variation.registered_mm - b.variation.jitter_mm) <= 0.3
