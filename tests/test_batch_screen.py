"""The supervisor's screen (fswmpc.batch.screen) against its exact replay: a draw the screen calls
quiet has an empty replay, whatever its record shows; records doctored to break each rule are
not called quiet (and their replays do act); and clean draws are called quiet, so the batch
skips their replay."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fswmpc.batch import simulate_batch
from fswmpc.batch.screen import COLUMNS, LOOP_RULES, SCREENED_RULES, SIMULATED_IO_NEVER, quiet_draws
from fswmpc.batch.supervision import observed_decisions
from fswmpc.recipe import load_recipe
from fswmpc.runtime.safety import RULES
from fswmpc.scenarios import get_scenario
from fswmpc.trace import Trace


@pytest.fixture(scope="module")
def runs():
    recipe = load_recipe()
    recipes = []
    for s in (3, 11):
        r = dataclasses.replace(recipe, plant=recipe.uncertainty.draw_at(s, 5))
        recipes.append(dataclasses.replace(r, cell=dataclasses.replace(r.cell, seed=1000 + s)))
    sc = get_scenario("fig29", recipe).with_duration(12.0)
    return recipes, sc, simulate_batch(recipes, sc, "integral", supervise=False)


def _doctor(trace, t, how: str) -> dict[str, np.ndarray]:
    """The record's columns with one rule's fault from 4 s on."""
    cols = {c: np.array(trace[c], float) for c in COLUMNS}
    late = t >= 4.0
    if how == "force drifts":  # P10: the dynamometer drifts 400 N/s
        cols["F_N"] = cols["F_N"] + np.where(late, 400.0 * (t - 4.0), 0.0)
    elif how == "force jumps":  # P05
        cols["F_N"] = cols["F_N"] + np.where(late, 1500.0, 0.0)
    elif how == "probe frozen":  # P06
        cols["T_probe_degC"] = np.where(late, cols["T_probe_degC"][np.argmax(late)], cols["T_probe_degC"])
    elif how == "shoulder drifts":  # P09
        cols["T_shoulder_degC"] = cols["T_shoulder_degC"] + np.where(late, 10.0 * (t - 4.0), 0.0)
    elif how == "too hot":  # P04: above T_degrade (568 degC), below T_max (575 degC)
        cols["T_probe_degC"] = np.where(late, 570.0 + 0.1 * np.sin(t), cols["T_probe_degC"])
    elif how == "z applied stalls":  # R05 / R06
        cols["z_applied_mm"] = np.where(late, cols["z_applied_mm"][np.argmax(late)], cols["z_applied_mm"])
        cols["z_cmd_mm"] = cols["z_cmd_mm"] + np.where(late, 0.01 * (t - 4.0), 0.0)
    return cols


def _replay(recipe, sc, trace, cols) -> tuple:
    doctored = Trace({**dict(trace), **cols}, sc, recipe, trace.controller)
    return observed_decisions(recipe, sc, doctored, None)


FAULTS = ("force drifts", "force jumps", "probe frozen", "shoulder drifts", "too hot", "z applied stalls")


def test_clean_draws_are_quiet(runs):
    recipes, sc, res = runs
    cols = {c: np.stack([r.trace[c] for r in res], axis=1) for c in COLUMNS}
    quiet = quiet_draws(recipes, cols, [None] * len(res))
    assert quiet.all()
    for r, run in zip(recipes, res, strict=True):
        assert observed_decisions(r, sc, run.trace, None) == ()
    assert not quiet_draws(recipes, cols, [(10, "the paper's law took over")] + [None] * (len(res) - 1))[0]


@pytest.mark.parametrize("fault", FAULTS)
def test_a_fault_is_never_quiet(runs, fault):
    recipes, sc, res = runs
    for r, run in zip(recipes, res, strict=True):
        cols = _doctor(run.trace, np.asarray(run.trace["t_s"]), fault)
        quiet = quiet_draws([r], {c: v[:, None] for c, v in cols.items()}, [None])[0]
        observed = _replay(r, sc, run.trace, cols)
        assert observed, f"{fault}: the doctored record should make the supervisor act"
        assert not quiet, f"{fault}: screened quiet, but the replay acts: {observed}"


def test_every_rule_has_its_place():
    """A rule added to the safety table must be screened (or shown impossible) before draws pass."""
    placed = SCREENED_RULES + SIMULATED_IO_NEVER + LOOP_RULES
    assert sorted(placed) == sorted(r.code for r in RULES)
