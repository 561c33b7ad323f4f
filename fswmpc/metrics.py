"""Closed-loop metrics, one definition for every controller, scenario and report.

Errors are set-point minus the measured (revolution-averaged) signal the
controller regulates, taken over the closed-loop traverse after the
scenario's ``settle_s``. A period without a valid measurement (a stale sensor
the supervisor held on: NaN in the trace) is left out of that loop's error
figures and counted in ``invalid_periods``, so one held period never turns a
weld's metrics into "n/a". Limit counts are taken from the recorded command
trace of the whole run, never from a limiter's own flags.

Where the process is a model (a simulation, the virtual cell), the largest
errors of the process's own outputs are reported too
(``max_abs_err_*_process``): near the sensors' noise level the measured peak
is mostly the noise, sampled on a revolution grid that follows the spindle
speed each controller commands, so it cannot rank two controllers there.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from fswmpc.limits import count_limit_hits, count_violations
from fswmpc.signals import phase_lag_and_ratio

#: Tolerance bands of the paper (Fig. 29 discussion) and the force equivalent.
T_BAND_DEGC = 10.0
F_BAND_N = 250.0
#: Window for the end-of-weld force error (Fig. 23 ramp acceptance).
END_WINDOW_S = 10.0
#: The smallest set-point change that counts as a step, per output (degC, N).
MIN_STEP = {"T": 5.0, "F": 100.0}


@dataclass(frozen=True)
class Metrics:
    iae_T: float  # degC s
    iae_F: float  # N s
    max_abs_err_T: float  # degC
    max_abs_err_F: float  # N
    time_outside_T_s: float  # s outside +-10 degC
    time_outside_F_s: float  # s outside +-250 N
    mean_abs_err_F_end: float  # N, last 10 s
    limit_hits: int  # control cycles at a bound or a rate limit
    limit_violations: int  # sent commands outside bounds or rates (must be 0)
    guard_interventions: int  # cycles where the loop's guard had to correct the controller
    fallback_steps: int  # cycles where the controller used its safe fallback
    z_cmd_max_mm: float
    rpm_cmd_min: float
    rpm_cmd_max: float
    invalid_periods: int = 0  # periods after settle_s without a valid T or F (left out of the errors)
    #: the largest |set-point - process output| (degC, N): the process's own T and F, without the
    #: sensors' noise and ripple; known only where a model is the process (a simulation or the
    #: virtual cell), NaN on a real cell
    max_abs_err_T_process: float = math.nan
    max_abs_err_F_process: float = math.nan
    phase_lag_T_deg: float | None = None
    magnitude_ratio_T: float | None = None
    phase_lag_F_deg: float | None = None
    magnitude_ratio_F: float | None = None
    time_constant_F_s: float | None = None  # mean of the force steps' StepResponse.time_constant_s (s)
    #: the largest excursion of the force past a new set-point within 10 s of its step (N; a force
    #: loop with set-point steps, see :func:`step_responses`): the measured force's (it carries
    #: the sensor's noise) and the process force's (NaN on a real cell)
    overshoot_F: float | None = None
    overshoot_F_process: float | None = None

    def as_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}


def _step_starts(ref: np.ndarray, min_step: float) -> np.ndarray:
    """Index of the first sample after each reference step of at least ``min_step``."""
    return np.flatnonzero(np.abs(np.diff(ref)) >= min_step) + 1


def _step_segments(ref: np.ndarray, min_step: float) -> list[tuple[int, int]]:
    """(first index, end index) of each reference step of at least ``min_step``, up to the next one."""
    jumps = _step_starts(ref, min_step)
    if len(jumps) == 0:
        return []
    ends = [*jumps[1:], len(ref)]
    return [(int(j), int(end)) for j, end in zip(jumps, ends, strict=True)]


#: Each closed output's trace columns: (set-point, measured, the process's own).
OUTPUT_COLUMNS = {"T": ("T_ref_degC", "T_degC", "T_true_degC"), "F": ("F_ref_N", "F_N", "F_true_N")}

#: The late error of a step is the mean |error| over this long, ending ``after_s`` after the step (s).
LATE_WINDOW_S = 1.0


@dataclass(frozen=True)
class StepResponse:
    """One set-point step of a run, up to the next step: what a step-response plot shows in numbers.

    Each figure is of the measured output and, with ``_process``, of the process's own (no
    sensor noise; NaN on a real cell's log, which has no process outputs).
    """

    t_s: float  # when the set-point stepped
    size: float  # new set-point minus the old (degC or N)
    iae: float  # integral of |set-point - measured| up to the next step (degC s or N s)
    overshoot: float  # largest excursion past the new set-point within ``after_s`` (>= 0)
    overshoot_process: float
    err_after: float  # mean |set-point - output| over LATE_WINDOW_S ending ``after_s`` after (NaN: shorter step)
    err_after_process: float
    #: time from the step until the measured output first reaches 63.2 % of it (the first-order
    #: equivalent's time constant; NaN: not before the next step)
    time_constant_s: float = math.nan


def step_responses(tr, output: str = "F", min_step: float | None = None, after_s: float = 10.0) -> list[StepResponse]:
    """Every set-point step of ``output`` ('T' or 'F', of at least ``min_step``; default its
    :data:`MIN_STEP`) in a trace.

    The IAE is taken up to the next step, as :func:`compute_metrics`'s. The overshoot is looked
    for only within ``after_s`` of the step: a controller that sees the set-points ahead starts
    the next step early, and a next step the same way would read as this one's overshoot. The
    late error is there because a loop that never overshoots may simply never arrive. Near the
    noise level the measured overshoot is mostly the noise's peak; the process's says what the
    loop did.
    """
    if output not in OUTPUT_COLUMNS:
        raise ValueError(f"step_responses: output {output!r} unknown; use 'T' or 'F'")
    ref_c, meas_c, true_c = OUTPUT_COLUMNS[output]
    min_step = MIN_STEP[output] if min_step is None else min_step
    t, ref, meas, true = tr["t_s"], tr[ref_c], tr[meas_c], tr.column(true_c)
    Ts = tr.recipe.control_period_s
    k_after = int(round(after_s / Ts))
    n_late = max(1, int(round(LATE_WINDOW_S / Ts)))
    out = []
    for j, end in _step_segments(ref, min_step):
        size = float(ref[j] - ref[j - 1])
        k = j + k_after
        figs = {}
        for sfx, y in (("", meas), ("_process", true)):
            past = (y[j : min(k + 1, end)] - ref[j]) * np.sign(size)
            known = np.isfinite(past)
            late = np.abs(ref[j] - y[k - n_late + 1 : k + 1]) if k < end else np.empty(0)
            late = late[np.isfinite(late)]
            figs[f"overshoot{sfx}"] = float(max(0.0, past[known].max())) if known.any() else math.nan
            figs[f"err_after{sfx}"] = float(np.mean(late)) if late.size else math.nan
        err = np.abs(ref[j:end] - meas[j:end])
        crossed = np.flatnonzero((meas[j:end] - (ref[j - 1] + 0.632 * size)) * np.sign(size) >= 0)
        tau = float(t[j + crossed[0]] - t[j]) if len(crossed) else math.nan
        iae = float(np.nansum(err) * Ts)
        out.append(StepResponse(t_s=float(t[j]), size=size, iae=iae, time_constant_s=tau, **figs))
    return out


def _varies(profile) -> bool:
    """The profile changes over time (a step, a ramp or a sine)."""
    return profile.sine is not None or len({v for _, v in profile.points}) > 1


def _nonzero(profile) -> bool:
    return profile.sine is not None or any(v != 0.0 for _, v in profile.points)


def scenario_purpose(scenario) -> str:
    """What a scenario measures of a closed loop: ``tracking`` (set-point changes on a closed loop,
    where a controller that sees the set-points ahead gains most), ``disturbance rejection`` (heat
    or surface disturbances under constant set-points), ``both``, or ``open loop``.

    Read from the scenario's own data, so a gain measured on fig21 (a temperature sinusoid) is
    tracking and one on fig29 (the backing plate) disturbance rejection.
    """
    if not (scenario.temperature_loop or scenario.force_loop):
        return "open loop"
    tracking = (scenario.temperature_loop and _varies(scenario.T_ref)) or (
        scenario.force_loop and _varies(scenario.F_ref)
    )
    disturbed = _nonzero(scenario.heat_rpm) or _nonzero(scenario.surface_mm)
    if tracking and disturbed:
        return "both"
    return "tracking" if tracking else "disturbance rejection" if disturbed else "regulation"


def _grace_mask(t: np.ndarray, ref: np.ndarray, jump: float, grace_s: float) -> np.ndarray:
    """True where a set-point step of at least ``jump`` happened within the last ``grace_s``."""
    steps = t[_step_starts(ref, jump)]
    mask = np.zeros(len(t), bool)
    for ts in steps:
        mask |= (t >= ts) & (t < ts + grace_s)
    return mask


def _loop_error(ref: np.ndarray, y: np.ndarray, win: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(|set-point - measurement|, the periods in ``win`` where it is valid)."""
    err = np.abs(ref - y)
    return err, win & np.isfinite(err)


@dataclass(frozen=True)
class WindowFigures:
    """How a run sat in the recipe's ``[weld]`` quality windows (see :func:`window_figures`)."""

    excursion_s: float  # time outside a window (0: the run stayed inside)
    peak_T_degC: float  # largest |T - T*| where the windows apply (0 if the loop is open)
    peak_F_N: float  # largest |F - F*| there

    def peak_in_windows(self, T_window: float, F_window: float) -> float:
        """The larger peak as a fraction of its window (1 = at the window's edge)."""
        return max(self.peak_T_degC / T_window, self.peak_F_N / F_window)


def window_figures(tr) -> WindowFigures:
    """The run's excursion from the ``[weld]`` quality windows and its peak errors where they apply.

    The windows apply to the closed loops after ``settle_s``, except for ``window_grace_s``
    after each set-point step (a change of at least half a window in one period): a step's
    own transient is not a quality failure, and the peak of a step response is the step.
    """
    sc, weld = tr.scenario, tr.recipe.weld
    Ts = tr.recipe.control_period_s
    t = tr["t_s"]
    win = t >= sc.settle_s
    out = np.zeros(len(t), bool)
    peaks = []
    for closed, ref, y, band in (
        (sc.temperature_loop, tr["T_ref_degC"], tr["T_degC"], weld.T_window_degC),
        (sc.force_loop, tr["F_ref_N"], tr["F_N"], weld.F_window_N),
    ):
        if not closed:
            peaks.append(0.0)
            continue
        err, valid = _loop_error(ref, y, win)
        counted = valid & ~_grace_mask(t, ref, 0.5 * band, weld.window_grace_s)
        out |= (err > band) & counted
        peaks.append(float(np.max(err[counted])) if counted.any() else 0.0)
    return WindowFigures(float(np.count_nonzero(out) * Ts), *peaks)


def actuator_effort(tr) -> float:
    """Mean fraction of the rate limits the commands used over the run (0: still, 1: both slewing flat out).

    (sum |dw*| / rpm_rate + sum |dz*| / z_rate) / (2 duration): how hard a controller works the
    spindle and the robot, comparable across controllers and recipes.
    """
    L = tr.recipe.limits
    t = tr["t_s"]
    duration = max(float(t[-1] - t[0]), tr.recipe.control_period_s)
    moves = np.sum(np.abs(np.diff(tr["rpm_cmd"]))) / L.rpm_rate + np.sum(np.abs(np.diff(tr["z_cmd_mm"]))) / L.z_rate
    return float(moves / (2.0 * duration))


def _peak(err: np.ndarray, valid: np.ndarray) -> float:
    return float(np.max(err[valid])) if valid.any() else math.nan


def compute_metrics(run) -> Metrics:
    """Metrics of a :class:`fswmpc.trace.Trace` (or of a result that carries one as ``trace``)."""
    tr = run if hasattr(run, "scenario") and not hasattr(run, "trace") else run.trace
    sc = tr.scenario
    recipe = tr.recipe
    Ts = recipe.control_period_s
    t = tr["t_s"]
    win = t >= sc.settle_s
    e_T, ok_T = _loop_error(tr["T_ref_degC"], tr["T_degC"], win)
    e_F, ok_F = _loop_error(tr["F_ref_N"], tr["F_N"], win)
    end = t >= t[-1] - END_WINDOW_S + 0.5 * Ts
    end_F = end & np.isfinite(e_F)
    kw = {}
    if sc.sine_hz:
        if sc.temperature_loop and sc.T_ref.sine is not None:
            kw["phase_lag_T_deg"], kw["magnitude_ratio_T"] = phase_lag_and_ratio(
                t[ok_T], tr["T_ref_degC"][ok_T], tr["T_degC"][ok_T], sc.sine_hz
            )
        if sc.force_loop and sc.F_ref.sine is not None:
            kw["phase_lag_F_deg"], kw["magnitude_ratio_F"] = phase_lag_and_ratio(
                t[ok_F], tr["F_ref_N"][ok_F], tr["F_N"][ok_F], sc.sine_hz
            )
    if sc.force_loop and sc.F_ref.sine is None:
        steps = step_responses(tr, "F")
        taus = [s.time_constant_s for s in steps if math.isfinite(s.time_constant_s)]
        if taus:
            kw["time_constant_F_s"] = float(np.mean(taus))
        if steps:
            kw["overshoot_F"] = max(s.overshoot for s in steps)
            kw["overshoot_F_process"] = max(s.overshoot_process for s in steps)
    return Metrics(
        iae_T=float(np.sum(e_T[ok_T]) * Ts),
        iae_F=float(np.sum(e_F[ok_F]) * Ts),
        max_abs_err_T=_peak(e_T, ok_T),
        max_abs_err_F=_peak(e_F, ok_F),
        time_outside_T_s=float(np.count_nonzero(e_T[ok_T] > T_BAND_DEGC) * Ts),
        time_outside_F_s=float(np.count_nonzero(e_F[ok_F] > F_BAND_N) * Ts),
        mean_abs_err_F_end=float(np.mean(e_F[end_F])) if end_F.any() else math.nan,
        limit_hits=count_limit_hits(tr["rpm_cmd"], tr["z_cmd_mm"], recipe.limits, Ts),
        limit_violations=count_violations(tr["rpm_cmd"], tr["z_cmd_mm"], recipe.limits, Ts, tr.get("t_cmd_s")),
        guard_interventions=int(np.nansum(tr["guard_acted"])),  # a blank cell of a log: none
        fallback_steps=int(np.nansum(tr["fallback"])),
        z_cmd_max_mm=float(np.max(tr["z_cmd_mm"])),
        rpm_cmd_min=float(np.min(tr["rpm_cmd"])),
        rpm_cmd_max=float(np.max(tr["rpm_cmd"])),
        invalid_periods=int(np.count_nonzero(win & ~(ok_T & ok_F))),
        max_abs_err_T_process=_peak(*_loop_error(tr["T_ref_degC"], tr.column("T_true_degC"), win)),
        max_abs_err_F_process=_peak(*_loop_error(tr["F_ref_N"], tr.column("F_true_N"), win)),
        **kw,
    )
