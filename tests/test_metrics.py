"""Metrics of runs with periods whose measurement is not valid (a stale sensor the supervisor held on)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fswmpc.loop import simulate
from fswmpc.metrics import compute_metrics, window_figures
from fswmpc.recipe import load_recipe
from fswmpc.scenarios import get_scenario
from fswmpc.trace import Trace


@pytest.fixture(scope="module")
def run():
    recipe = load_recipe()
    sc = get_scenario("fig22", recipe).with_duration(20.0)
    return simulate(recipe, sc, "integral", seed=3)


def _with_gaps(tr: Trace, rows: np.ndarray, names=("T_degC", "F_N")) -> Trace:
    cols = {k: np.array(v, float) for k, v in tr.items()}
    for name in names:
        cols[name][rows] = math.nan
    return Trace(cols, tr.scenario, tr.recipe, tr.controller)


def _without(tr: Trace, rows: np.ndarray) -> Trace:
    keep = np.ones(tr.n, bool)
    keep[rows] = False
    return Trace({k: np.asarray(v)[keep] for k, v in tr.items()}, tr.scenario, tr.recipe, tr.controller)


def test_held_periods_are_left_out_of_the_errors_not_turned_into_na(run):
    tr = run.trace
    t = tr["t_s"]
    # two held periods near the largest force error, and one with only the temperature missing
    after = np.flatnonzero(t >= tr.scenario.settle_s)
    k = after[np.argmax(np.abs(tr["F_ref_N"][after] - tr["F_N"][after]))]
    gaps = np.array([k, k + 1])
    m = compute_metrics(_with_gaps(tr, gaps))
    d = m.as_dict()
    for name in ("iae_T", "iae_F", "max_abs_err_T", "max_abs_err_F", "mean_abs_err_F_end"):
        assert d[name] is not None and math.isfinite(d[name]), name
    assert m.invalid_periods == 2
    ref = compute_metrics(_without(tr, gaps))  # the same run with those periods simply not there
    for name in ("iae_T", "iae_F", "max_abs_err_T", "max_abs_err_F", "time_outside_T_s", "time_outside_F_s"):
        assert getattr(m, name) == pytest.approx(getattr(ref, name), rel=1e-12), name
    assert m.max_abs_err_F < compute_metrics(tr).max_abs_err_F  # the removed peak is not reported
    assert compute_metrics(tr).invalid_periods == 0
    only_T = compute_metrics(_with_gaps(tr, gaps[:1], names=("T_degC",)))
    assert only_T.invalid_periods == 1 and only_T.max_abs_err_F == compute_metrics(tr).max_abs_err_F


def test_window_figures_skip_invalid_periods(run):
    tr = run.trace
    t = tr["t_s"]
    k = int(np.flatnonzero(t >= tr.scenario.settle_s)[5])
    w = window_figures(_with_gaps(tr, np.array([k])))
    assert math.isfinite(w.peak_T_degC) and math.isfinite(w.peak_F_N)
    assert w.peak_F_N <= window_figures(tr).peak_F_N


def test_a_loop_without_any_valid_period_reports_none(run):
    tr = run.trace
    every = np.arange(tr.n)
    d = compute_metrics(_with_gaps(tr, every, names=("F_N",))).as_dict()
    assert d["max_abs_err_F"] is None and d["mean_abs_err_F_end"] is None
    assert d["max_abs_err_T"] is not None


def test_process_errors_leave_the_sensors_noise_out():
    """fig21 holds z* and the model has no temperature -> force coupling (Kp_Z = 0): the process's
    force never leaves its set-point, and the measured force's peak error is the sensor's alone."""
    recipe = load_recipe()
    assert recipe.model.Kp_Z == 0.0
    sc = get_scenario("fig21", recipe).with_duration(15.0)
    m = simulate(recipe, sc, "integral", seed=2).metrics
    assert m.max_abs_err_F_process < 1e-6
    assert m.max_abs_err_F > 10.0  # the revolution-averaged noise (+-20 N peaks)
    # the temperature loop is closed and moves: its process error is real, and the noise adds to it
    assert 1.0 < m.max_abs_err_T_process < m.max_abs_err_T


def test_process_errors_are_none_without_the_true_outputs(run):
    """A real cell's log has no process outputs: the figures are None, the measured ones unchanged."""
    tr = run.trace
    cols = {k: v for k, v in tr.items() if k not in ("T_true_degC", "F_true_N")}
    m = compute_metrics(Trace(cols, tr.scenario, tr.recipe, tr.controller))
    d = m.as_dict()
    assert d["max_abs_err_T_process"] is None and d["max_abs_err_F_process"] is None
    assert m.max_abs_err_F == compute_metrics(tr).max_abs_err_F
    full = compute_metrics(tr)
    assert 480.0 < full.max_abs_err_F_process < 520.0  # fig22's 500 N set-point step, the process's own
