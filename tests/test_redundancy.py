"""Analytical redundancy in virtual time: sensors and a robot that lie plausibly end the weld in time.

Each fault is one a range, jump or frozen check cannot see: a thermocouple held near its
set-point with its noise still on it, a probe frozen under shoulder feedback, a force
reading that drifts, a robot that acknowledges every command and applies none. The
simulated cell keeps the truth, so each test asserts that the weld ended (the abort) before
the true probe temperature passed the supervisor's ``T_max_degC``. A last test replays
fault-free welds on mismatched plants (the robustness study's corners) and finds no trip
of the new rules; ``studies/redundancy_false_trips.py`` runs all 33 plants x every scenario.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from closed_loop_runs import recipe_with

from fswmpc.cellio import VirtualClock
from fswmpc.controllers import make_controller
from fswmpc.loop import simulate
from fswmpc.models.io import SimulatedIO
from fswmpc.models.simulated_cell import SimulatedCell
from fswmpc.recipe import load_recipe
from fswmpc.runtime.control import plan_for
from fswmpc.runtime.redundancy import AnalyticalRedundancy
from fswmpc.runtime.run import run_weld
from fswmpc.scenarios import get_scenario

NEW_RULES = ("P08", "P09", "P10", "R06")


class LyingIO(SimulatedIO):
    """The simulated cell whose sensors or robot lie from ``t0`` on (the truth stays in the cell).

    ``probe``: ``("stuck", value, half_width)`` holds the probe at value with uniform noise of
    +-half_width on each reading; ``("frozen", value)`` repeats value exactly. ``shoulder_too``:
    the shoulder lies the same way (offset by the cell's shoulder offset). ``force_drift``: N/s
    added to the force reading. ``stall``: the robot acknowledges but applies no command.
    """

    def __init__(self, cell, clock, t0, probe=None, shoulder_too=False, force_drift=0.0, stall=False):
        super().__init__(cell, clock)
        self.t0, self.probe, self.shoulder_too = t0, probe, shoulder_too
        self.force_drift, self.stall = force_drift, stall
        self.rng = np.random.default_rng(7)

    def _lie(self, value: float, offset: float = 0.0) -> float:
        if self.probe[0] == "frozen":
            return self.probe[1] + offset
        return self.probe[1] + offset + float(self.rng.uniform(-self.probe[2], self.probe[2]))

    def measure(self, t_s):
        m = super().measure(t_s)
        if t_s < self.t0:
            return m
        changes = {}
        if self.probe is not None:
            changes["T_probe_degC"] = self._lie(m.T_probe_degC)
            if self.shoulder_too:
                changes["T_shoulder_degC"] = self._lie(m.T_shoulder_degC, self.cell.recipe.cell.shoulder_offset_degC)
        if self.force_drift:
            changes["F_N"] = m.F_N + self.force_drift * (t_s - self.t0)
        return dataclasses.replace(m, **changes)

    def send(self, t_s, rpm, z_mm):
        if self.stall and t_s >= self.t0:  # acknowledged (the status says so), never applied
            self.sent.append((t_s, rpm, z_mm))
            return
        super().send(t_s, rpm, z_mm)


def _weld(recipe, scenario, duration, *, feedback="probe", controller="integral", **lies):
    sc = get_scenario(scenario, recipe)
    clock = VirtualClock()
    cell = SimulatedCell(recipe, sc)
    io = LyingIO(cell, clock, **lies)
    ctrl = make_controller(controller, recipe)
    res = run_weld(recipe, ctrl, io, plan_for(sc, recipe, feedback), duration, clock=clock)
    return res, cell


def _abort_time(res) -> float:
    aborts = [r["t_s"] for r in res.rows if r["action"] == "abort"]
    assert aborts, f"the weld was not aborted: {res.status} {res.reason}"
    return aborts[0]


def _true_T_passes(cell, limit: float) -> float:
    """When the true probe temperature first passed ``limit`` [s] (inf: never)."""
    tr = cell.truth()
    above = np.flatnonzero(tr["T_degC"] > limit)
    return float(tr["t_s"][above[0]]) if len(above) else math.inf


@pytest.fixture(scope="module")
def recipe():
    return load_recipe()


def test_a_thermocouple_stuck_with_noise_aborts_before_the_true_temperature_passes_T_max(recipe):
    """Both channels of the receiver held at 540 +-0.3 degC from 4 s: the stuck test of P08."""
    res, cell = _weld(recipe, "recipe", 14.0, t0=4.0, probe=("stuck", 540.0, 0.3), shoulder_too=True)
    assert res.status == "aborted" and res.reason.startswith("P08"), res.reason
    assert "stuck" in res.reason
    t_abort = _abort_time(res)
    assert t_abort < _true_T_passes(cell, recipe.supervisor.T_max_degC), (t_abort, res.reason)
    assert [s.name for s in res.exit_steps][:2] == ["stop_loops", "ramp_down"]  # heat off first
    assert res.exit_ok


def test_a_probe_stuck_with_noise_disagrees_with_the_shoulder(recipe):
    """The probe alone held at 540 +-0.3 degC from 4 s while the shoulder follows the truth: P09 at once."""
    res, cell = _weld(recipe, "recipe", 14.0, t0=4.0, probe=("stuck", 540.0, 0.3))
    assert res.status == "aborted" and res.reason.startswith("P09"), res.reason
    t_abort = _abort_time(res)
    assert t_abort < 5.0 and t_abort < _true_T_passes(cell, recipe.supervisor.T_max_degC)


def test_a_frozen_probe_under_shoulder_feedback_is_flagged():
    """The probe frozen at exactly 560.0 degC while the shoulder is regulated (at 535 degC, the probe about
    25 degC above it): the shoulder and the force still move, and one frozen channel is P06."""
    recipe = recipe_with(weld={"T_ref_degC": [[0.0, 535.0]], "F_ref_N": [[0.0, 4000.0]]})
    res, cell = _weld(recipe, "recipe", 14.0, feedback="shoulder", t0=4.0, probe=("frozen", 560.0))
    assert res.status == "aborted", res.reason
    held = [r for r in res.rows if r["action"] == "hold"]
    assert held and "P06" in held[0]["event"] and "probe reading unchanged" in held[0]["event"]
    p = recipe.supervisor
    assert _abort_time(res) <= 4.0 + p.frozen_s + p.hold_timeout_s + 0.2
    assert _abort_time(res) < _true_T_passes(cell, p.T_max_degC)


def test_a_robot_that_acknowledges_but_stops_applying_aborts(recipe):
    """In a steady weld (no set-point step) the commands still move by the loops' noise: R06 sees it."""
    res, cell = _weld(recipe, "recipe", 10.0, t0=3.0, stall=True)
    assert res.status == "aborted" and res.reason.startswith("R06"), res.reason
    assert 3.0 < _abort_time(res) < 6.0


def test_a_drifting_force_sensor_aborts_before_the_true_temperature_passes_T_max(recipe):
    """The force reading drifting at -400 N/s from 3 s: the loop plunges on a lie; P10 ends it in time."""
    res, cell = _weld(recipe, "recipe", 10.0, t0=3.0, force_drift=-400.0)
    assert res.status == "aborted" and res.reason.startswith("P10"), res.reason
    t_abort = _abort_time(res)
    assert t_abort < _true_T_passes(cell, recipe.supervisor.T_max_degC), t_abort


def test_the_bounds_take_the_wider_of_the_recipe_uncertainty_and_the_supervisor_tolerance():
    wide = recipe_with(uncertainty={"Kp_T": {"rel": 0.7}}, supervisor={"residual_gain_tol": 0.5})
    b = AnalyticalRedundancy(wide).bounds
    assert b.gain_T == pytest.approx(0.7) and b.gain_F == pytest.approx(0.5)
    assert b.delay_T_s == pytest.approx(0.25 * wide.model.Td_T)


@pytest.mark.parametrize(
    "plant, scenario",
    [
        ({"Kp_T": 0.06, "K_F": 700.0, "fn_hz": 0.91, "Td_T": 0.3, "Td_F": 0.225}, "fig29"),
        ({"Kp_T": 0.02, "K_F": 300.0, "fn_hz": 0.49, "Td_T": 0.5, "Td_F": 0.375}, "fig29"),
        ({"Kp_T": 0.06, "K_F": 300.0, "fn_hz": 0.91, "Td_T": 0.3, "Td_F": 0.375}, "fig22"),
        ({"Kp_T": 0.02, "K_F": 700.0, "fn_hz": 0.49, "Td_T": 0.5, "Td_F": 0.225}, "fig23b"),
        ({"Kp_T": 0.06, "K_F": 700.0, "fn_hz": 0.91, "Td_T": 0.3, "Td_F": 0.225}, "fig20"),
    ],
)
def test_healthy_mismatched_plants_trip_none_of_the_new_rules(plant, scenario):
    """Corner plants of the robustness study on the scenarios that came closest to a bound."""
    r = recipe_with(plant=plant)
    res = simulate(r, get_scenario(scenario, r), "integral", seed=3)
    tripped = [why for _, _, why in res.observed if why.split(" ", 1)[0] in NEW_RULES or "unchanged" in why]
    assert not tripped
