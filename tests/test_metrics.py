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
