"""Metrics of runs with periods whose measurement is not valid (a stale sensor the supervisor held on)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fswmpc.loop import simulate
from fswmpc.metrics import compute_metrics, step_responses, window_figures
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


def _stepped(recipe, scenario) -> tuple[Trace, float, float]:
    """A force record built by hand: 0 -> 500 N at 1 s (one overshoot sample of +40 N, 7 N short
    over 10-12 s, then a preview of the next step from 18 s), 500 -> 1000 N at 21 s; the measured
    force is the process force plus 2 N, with one +25 N noise spike at 4 s."""
    Ts = recipe.control_period_s
    t = np.arange(0.0, 40.0, Ts)
    ref = np.where(t < 1.0 - Ts / 2, 0.0, np.where(t < 21.0 - Ts / 2, 500.0, 1000.0))
    true = ref.copy()
    true[(t > 1.0 - Ts / 2) & (t < 2.0 - Ts / 2)] = 0.0  # a 1 s delay
    true[np.argmin(np.abs(t - 3.0))] = 540.0
    true[(t > 9.0 - Ts / 2) & (t < 12.0 - Ts / 2)] = 493.0
    ramp = (t > 18.0 - Ts / 2) & (t < 21.0 - Ts / 2)
    true[ramp] = 500.0 + 100.0 * (t[ramp] - 18.0) / 3.0  # the next step, seen ahead, in the same direction
    meas = true + 2.0
    meas[np.argmin(np.abs(t - 4.0))] += 25.0
    cols = {"t_s": t, "F_ref_N": ref, "F_N": meas, "F_true_N": true}
    return Trace(cols, scenario, recipe), Ts, float(np.sum(true[ramp] - 500.0) * Ts)


def test_step_responses_give_each_steps_iae_overshoot_and_late_error(run):
    tr, Ts, ramp_iae = _stepped(run.trace.recipe, run.trace.scenario)
    first, second = step_responses(tr, "F", min_step=100.0, after_s=10.0)
    assert first.t_s == pytest.approx(1.0) and first.size == 500.0
    # the measured error: 498 N through the 1 s delay, then 2 N for 19 s, plus the overshoot sample
    # (+40), the spike (+25), 3 N more for 3 s and the preview ramp
    assert first.iae == pytest.approx(498.0 * 1.0 + 2.0 * 19.0 + (40.0 + 25.0) * Ts + 3.0 * 3.0 + ramp_iae)
    assert first.overshoot_process == pytest.approx(40.0)  # not the next step's early rise (100 N past at 21 s)
    assert first.overshoot == pytest.approx(42.0)  # the measured: the same sample, +2 N
    assert first.err_after_process == pytest.approx(7.0) and first.err_after == pytest.approx(5.0)
    assert second.t_s == pytest.approx(21.0) and second.overshoot_process == 0.0 and second.err_after_process == 0.0
    assert second.overshoot == pytest.approx(2.0)
    # 63.2 % of the step: the first through the 1 s delay, the second at once (its preview ramp,
    # up to 600 N, stays below 816 N)
    assert first.time_constant_s == pytest.approx(1.0) and second.time_constant_s == pytest.approx(0.0)
    dropout = {**tr, "F_N": np.where(np.abs(tr["t_s"] - 2.0) < Ts / 2, np.nan, tr["F_N"])}
    (late, _) = step_responses(Trace(dropout, tr.scenario, tr.recipe), "F", min_step=100.0)
    assert late.time_constant_s == pytest.approx(1.0 + Ts)  # a lost sample: the next one counts
    # the steps smaller than min_step are not steps
    assert step_responses(tr, "F", min_step=600.0) == []


def test_step_responses_without_the_process_outputs_keep_the_iae_only(run):
    tr = run.trace
    cols = {k: v for k, v in tr.items() if k not in ("T_true_degC", "F_true_N")}
    (blind,) = step_responses(Trace(cols, tr.scenario, tr.recipe, tr.controller), "F")
    (full,) = step_responses(tr, "F")
    assert blind.iae == full.iae and blind.overshoot == full.overshoot and blind.err_after == full.err_after
    assert math.isnan(blind.overshoot_process) and math.isnan(blind.err_after_process)
    d = compute_metrics(Trace(cols, tr.scenario, tr.recipe, tr.controller)).as_dict()
    assert d["overshoot_F_process"] is None and d["overshoot_F"] == compute_metrics(tr).overshoot_F
    # fig22's first step (the run is 20 s long: one step, at 5 s) under the paper's controller: it arrives
    assert full.t_s == pytest.approx(5.0) and full.err_after_process < 10.0 and full.overshoot_process < 5.0
    # the measured overshoot is the noise's peak (revolution-averaged, about +-20 N) on top
    assert full.overshoot_process < full.overshoot < full.overshoot_process + 40.0
    with pytest.raises(ValueError, match="output 'z' unknown; use 'T' or 'F'"):
        step_responses(tr, "z")


def test_the_metrics_overshoot_tells_the_paper_law_from_the_mpc_on_force_steps(run):
    """fig22: the paper's integral law arrives without overshoot (the paper: none); the nominal
    MPC, fastest on its own model, overshoots by more than 100 N (the compare table's 'over F proc')."""
    recipe = run.trace.recipe
    assert run.metrics.overshoot_F_process < 5.0
    mpc = simulate(recipe, run.trace.scenario, "mpc", seed=3).metrics
    assert mpc.overshoot_F_process > 100.0 and mpc.iae_F < 0.5 * run.metrics.iae_F
    # no force steps, no figure
    m23 = simulate(recipe, get_scenario("fig23a", recipe).with_duration(8.0), "integral").metrics
    assert m23.overshoot_F is None and m23.overshoot_F_process is None
