"""The fit: time-domain least squares (output error) of all ten [model] parameters.

The model (:mod:`fswmpc.identification.response`) is simulated on the logged
commands at the rows of each log and compared with the measured revolution
averages; the criterion is seeded from grids
(:mod:`fswmpc.identification.seed`), outputs are weighted by their residual
RMS (iterated), and the robot's tick phase (and, with ``timing="estimate"``,
its period) is chosen per log by the criterion.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.optimize import least_squares

from fswmpc.identification.checks import check_logs
from fswmpc.identification.conditioning import ConditionedLog, as_conditioned
from fswmpc.identification.intervals import intervals, jacobian
from fswmpc.identification.params import (
    PARAM_NAMES,
    PARAM_UNITS,
    TD_MAX_S,
    IdentificationError,
    params_of,
    theta_of,
)
from fswmpc.identification.problem import N_PARAMS, LogData, Problem
from fswmpc.identification.response import simulate_response
from fswmpc.identification.result import Identification, OutputFit, ParameterEstimate
from fswmpc.identification.seed import delay_grid, initial_guess, tick_scores
from fswmpc.identification.segments import Segment, auto_segments, find_events, given_segments, noise_std
from fswmpc.identification.timing import candidate_holds, cell_timing
from fswmpc.logformat import WeldLog
from fswmpc.recipe import ModelParams, Recipe

#: A robot tick is kept (``timing="estimate"``) if it lowers the criterion by this many
#: times the log of the rows fitted, per tick parameter (period, phase): a BIC test.
TICK_BIC_FACTOR = 2.0
#: Longest command latency (link, logging program) ``timing="estimate"`` fits [s].
MAX_LATENCY_S = 0.25


def identify(
    logs: Sequence[WeldLog | ConditionedLog],
    recipe: Recipe,
    *,
    segments: list[list[tuple[float, float]]] | None = None,
    channel: str = "probe",
    timing: str = "estimate",
) -> Identification:
    """Fit the [model] of equations (7)-(8) to step-test logs.

    ``logs``: fswmpc's own logs (:class:`WeldLog`) or any cell's, read and
    conditioned by :func:`fswmpc.identification.conditioning.load_log`.
    ``recipe`` is the base: its [model] is the prior (step-size and duration
    checks, tau_z seed), its [limits] the command range, its [cell] the
    timing when ``timing="recipe"`` (see :mod:`fswmpc.identification.timing`).
    ``segments``: per log, (t0, t1) windows [s], or None for automatic
    segments. ``channel``: the thermocouple the model's T is. Raises
    :class:`IdentificationError` naming what cannot be identified.
    """
    if not logs:
        raise IdentificationError("no logs given")
    if segments is not None and len(segments) != len(logs):
        raise ValueError("segments: one list of windows per log")
    conds = [c if isinstance(c, ConditionedLog) else as_conditioned(c) for c in logs]
    datas: list[LogData] = []
    events = []
    all_segments: list[Segment] = []
    for i, cond in enumerate(conds):
        windows = segments[i] if segments is not None else None
        data, ev, segs = _log_data(i, cond, recipe, windows, channel, timing)
        events.append(ev)
        all_segments.extend(segs)
        datas.append(data)
    sT = float(np.median([noise_std(d.yT) for d in datas]))
    sF = float(np.median([noise_std(d.yF) for d in datas]))
    check = check_logs(datas, events, recipe, channel, sT, sF, segments is not None)
    if check.problems:
        raise IdentificationError("; ".join(check.problems))
    warnings = list(check.warnings)
    prior = recipe.model
    estimate = timing == "estimate"
    prob = Problem(datas, max(sT, 1e-9), max(sF, 1e-9), fit_latency=estimate)
    theta, lo, hi, typ, iterations = _best_tick_fit(prob, prior, sT, sF, estimate)
    warnings += _phase_warnings(prob, theta)
    J = jacobian(prob, theta, typ, lo, hi)
    iv = intervals(prob, J, prob(theta))
    for d in datas:
        d.timing = prob.timing_of(theta, d)
    prob.fit_latency = False
    theta = theta[:N_PARAMS]
    estimates, poor = _estimates(theta, iv, prior)
    warnings += poor
    outputs, predictions = _quality(prob, theta, channel, sT, sF)
    return Identification(
        model=params_of(theta),
        prior=prior,
        estimates=estimates,
        outputs=outputs,
        segments=tuple(all_segments),
        conditioned=tuple(conds),
        timing=tuple(d.timing for d in datas),
        robot_phase=tuple((d.k_start + d.phase) % d.timing.hold for d in datas),
        channel=channel,
        residual_autocorr=iv.residual_autocorr,
        iterations=iterations,
        warnings=tuple(warnings),
        predictions=tuple(predictions),
        start_index=tuple(d.k_start for d in datas),
    )


def _log_data(
    i: int,
    cond: ConditionedLog,
    recipe: Recipe,
    windows: list[tuple[float, float]] | None,
    channel: str,
    timing: str,
) -> tuple[LogData, list, list[Segment]]:
    """Log ``i`` from its first segment on (where the fit starts), with its command events and segments."""
    log = cond.log
    y_T = log.temperature(channel)
    ev = find_events(log.rpm_cmd, log.t_s, "rpm_cmd", i) + find_events(log.z_cmd_mm, log.t_s, "z_cmd_mm", i)
    if windows:
        segs = given_segments(windows, ev, log, i)
    elif ev:
        segs = auto_segments(ev, log, i)
    else:
        segs = [Segment(i, 0, len(log), float(log.t_s[0]), float(log.t_s[-1]))]
    k_start = segs[0].k0
    ev = [e for e in ev if e.k0 >= k_start]
    data = LogData(
        cond=cond,
        timing=cell_timing(log.period_s, cond.window_s, recipe, timing),
        k_start=k_start,
        w=log.rpm_cmd[k_start:] - log.rpm_cmd[k_start],
        z=log.z_cmd_mm[k_start:] - log.z_cmd_mm[k_start],
        yT=y_T[k_start:].copy(),
        yF=log.F_N[k_start:].copy(),
        segs=[(s.k0 - k_start, s.k1 - k_start) for s in segs],
        segments=tuple(segs),
    )
    return data, ev, segs


def _best_tick_fit(
    prob: Problem, prior: ModelParams, sT: float, sF: float, estimate: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Fit each robot-tick option and leave the best on ``prob``: a tick is kept only if the criterion asks."""
    datas = prob.datas
    lo, hi = _bounds(datas)
    theta, shapes = initial_guess(datas, prior, lo, hi)
    options = _tick_options(datas, prior, lo, shapes) if estimate else [[(d.timing.hold, d.phase) for d in datas]]
    best = None
    iterations = 0
    for j, option in enumerate(options):  # each a robot tick (rows, phase) per log; the best fit wins
        for d, (hold, phase) in zip(datas, option, strict=True):
            d.timing, d.phase = d.timing.with_hold(hold) if estimate else d.timing, phase
        prob.sigma = [max(sT, 1e-9), max(sF, 1e-9)]
        lo, hi = _bounds(datas)
        if j:  # the first option (no tick, or the given timing) has its seed already
            theta, _ = initial_guess(datas, prior, lo, hi)
        typ = _typical(theta, prior)
        if estimate:  # the command latency, fitted beside the [model]
            theta, lo, hi = np.append(theta, 0.0), np.append(lo, 0.0), np.append(hi, MAX_LATENCY_S)
            typ = np.append(typ, 0.01)
        theta, nfev = _solve(prob, theta, lo, hi)
        iterations += nfev
        cost = _raw_cost(prob, theta, sT, sF)
        # a tick must beat the fit without one (the first option) by the BIC margin
        margin = _tick_margin(datas) if best is not None and best[-1] == 0 else 0.0
        if best is None or cost < best[0] - margin:
            best = (cost, theta, lo, hi, typ, [(d.timing, d.phase) for d in datas], list(prob.sigma), j)
        theta = theta[:N_PARAMS]
    _, theta, lo, hi, typ, states, prob.sigma, _ = best
    for d, (t, phase) in zip(datas, states, strict=True):
        d.timing, d.phase = t, phase
    return theta, lo, hi, typ, iterations


def _estimates(theta: np.ndarray, iv, prior: ModelParams) -> tuple[dict[str, ParameterEstimate], list[str]]:
    """Each parameter with its 95% interval, and a warning for each one the steps do not pin down."""
    estimates = {}
    warnings = []
    for i, name in enumerate(PARAM_NAMES):
        half = float(iv.half[i])
        estimates[name] = ParameterEstimate(
            name,
            float(theta[i]),
            (float(theta[i] - half), float(theta[i] + half)),
            float(iv.se[i]),
            PARAM_UNITS[name],
            float(getattr(prior, name)),
            iv.method[i],
        )
        if name not in ("Kp_W", "Kp_Z") and half > 0.25 * abs(theta[i]):
            warnings.append(
                f"{name} is poorly identified (95% interval +-{100 * half / abs(theta[i]):.0f}%): "
                "larger or more steps would pin it down"
            )
    return estimates, warnings


def _solve(prob: Problem, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, int]:
    """Least squares from ``theta``, re-weighting the outputs and re-choosing robot phases."""
    iterations = 0
    for _ in range(3):
        res = least_squares(prob, theta, bounds=(lo, hi), x_scale="jac", method="trf", xtol=1e-10, ftol=1e-10)
        theta, iterations = res.x, iterations + res.nfev
        rT, rF = prob.split(res.fun)
        rmsT = float(np.sqrt(np.mean(rT**2))) * prob.sigma[0]
        rmsF = float(np.sqrt(np.mean(rF**2))) * prob.sigma[1]
        changed = _best_phases(prob, theta)
        reweight = abs(rmsT / prob.sigma[0] - 1) > 0.05 or abs(rmsF / prob.sigma[1] - 1) > 0.05
        prob.sigma = [max(rmsT, 1e-12), max(rmsF, 1e-12)]
        if not changed and not reweight:
            break
    return theta, iterations


def _tick_options(
    datas: list[LogData], prior: ModelParams, lo: np.ndarray, shapes: tuple[ModelParams, ModelParams]
) -> list[list[tuple[int, int]]]:
    """Robot ticks worth a fit (``timing="estimate"``): per option, (rows, phase) per log.

    Every candidate tick (:func:`candidate_holds`) and phase is scored on the
    seed's delay grid with the seed's block shapes, both outputs in units of
    their no-tick residual variance. A tick is a candidate only if it beats no
    tick by the BIC margin for its two parameters (period, phase), scaled for
    the correlation of rows whose revolution windows overlap. The options are:
    no tick, then each log's two best candidates; each is fitted, and a tick
    is kept only if its fit beats the fit without one by the same margin.
    """
    td_grid = delay_grid(datas, prior, lo)
    per_log = []
    need = _tick_margin(datas)
    for d in datas:
        scores = tick_scores(d, shapes, td_grid, candidate_holds(d.timing.period_s))
        n = d.n_used
        sT2, sF2 = float(scores[1][0][0]) / n, float(scores[1][1][0]) / n
        total = {k: rT / max(sT2, 1e-300) + rF / max(sF2, 1e-300) for k, (rT, rF) in scores.items()}
        ranked = sorted((float(np.min(v)), k, int(np.argmin(v))) for k, v in total.items() if k > 1)
        # the grid's delays are coarse (half a row): its best tick may be one row off, so the
        # runner-up is fitted too (fswmpc's 10 Hz robot at 20 Hz rows ranks 3 rows before 2)
        per_log.append([(k, p) for c, k, p in ranked[:2] if float(total[1][0]) - c > need])
    n_opt = max(len(t) for t in per_log)
    none = [(1, 0)] * len(datas)
    return [none] + [[t[min(j, len(t) - 1)] if t else (1, 0) for t in per_log] for j in range(n_opt)]


def _tick_margin(datas: list[LogData]) -> float:
    """The BIC margin a robot tick (period and phase per log) must win by, in noise variances.

    Rows whose revolution windows overlap are correlated; the margin grows by
    (1 + overlap) / (1 - overlap) for that.
    """
    n = sum(2 * d.n_used for d in datas)
    overlap = max(max(0.0, 1.0 - d.timing.period_s / d.timing.window_s) for d in datas)
    return TICK_BIC_FACTOR * 2.0 * len(datas) * math.log(n) * (1 + overlap) / (1 - overlap)


def _raw_cost(prob: Problem, theta: np.ndarray, sT: float, sF: float) -> float:
    """The criterion in units of the logs' own noise (comparable between timings)."""
    rT, rF = prob.split(prob(theta))
    return float(rT @ rT) * (prob.sigma[0] / max(sT, 1e-9)) ** 2 + float(rF @ rF) * (prob.sigma[1] / max(sF, 1e-9)) ** 2


def _bounds(datas: list[LogData]) -> tuple[np.ndarray, np.ndarray]:
    """Physical bounds; delays must exceed the io latencies (positive process transport)."""
    td_lo = max(d.timing.io_delay_s + 0.5 * d.timing.period_s for d in datas) + 1e-3
    fn_hi = min(0.45 / d.timing.period_s for d in datas)
    inf = math.inf
    lo = ModelParams(
        Kp_T=1e-12, tau_T=1e-3, Td_T=td_lo, Kp_W=-inf, Kp_Z=-inf, K_F=1e-9, tau_z=0.0, zeta=0.01, fn_hz=0.02, Td_F=td_lo
    )
    hi = ModelParams(
        Kp_T=inf,
        tau_T=20.0,
        Td_T=TD_MAX_S,
        Kp_W=inf,
        Kp_Z=inf,
        K_F=inf,
        tau_z=5.0,
        zeta=5.0,
        fn_hz=fn_hi,
        Td_F=TD_MAX_S,
    )
    return theta_of(lo), theta_of(hi)


def _typical(theta: np.ndarray, prior: ModelParams) -> np.ndarray:
    """Parameter scales for the finite-difference steps."""
    floor = theta_of(
        ModelParams(
            Kp_T=1e-6,
            tau_T=1e-3,
            Td_T=1e-2,
            Kp_W=1e-3,
            Kp_Z=1e-5,
            K_F=1e-3,
            tau_z=1e-3,
            zeta=1e-2,
            fn_hz=1e-2,
            Td_F=1e-2,
        )
    )
    return np.maximum(np.maximum(np.abs(theta), np.abs(theta_of(prior))), floor)


def _best_phases(prob: Problem, theta: np.ndarray) -> bool:
    """Give each log the robot phase that fits it best at ``theta``; True if any changed."""
    changed = False
    for d in prob.datas:
        costs = [prob.log_cost(theta, d, p) for p in range(d.timing.hold)]
        best = int(np.argmin(costs))
        if best != d.phase:
            d.phase, changed = best, True
    return changed


def _phase_warnings(prob: Problem, theta: np.ndarray) -> list[str]:
    out = []
    for d in prob.datas:
        if d.timing.hold < 2:
            continue
        costs = sorted(prob.log_cost(theta, d, p) for p in range(d.timing.hold))
        if costs[1] - costs[0] < 4.0:  # less than a 2-sigma likelihood difference
            out.append(
                f"{d.log.source}: the robot's tick phase is not identifiable (steps at one "
                "tick phase only?); the delays may be off by up to "
                f"{0.5 * (d.timing.hold - 1) * d.timing.period_s:.3f} s"
            )
    return out


def _quality(
    prob: Problem, theta: np.ndarray, channel: str, sT: float, sF: float
) -> tuple[dict[str, OutputFit], list[tuple[np.ndarray, np.ndarray]]]:
    """NRMSE per output and the model's prediction of every log (NaN outside the segments)."""
    m = params_of(theta)
    num = [0.0, 0.0]
    den = [0.0, 0.0]
    n = 0
    preds = []
    for d in prob.datas:
        T, F = simulate_response(m, d.w, d.z, d.timing, d.phase)
        pT = np.full(len(d.log), np.nan)
        pF = np.full(len(d.log), np.nan)
        for a, b in d.segs:
            n += b - a
            for j, (y, yhat, p) in enumerate(((d.yT, T, pT), (d.yF, F, pF))):
                off = np.mean(y[a:b] - yhat[a:b])
                e = y[a:b] - yhat[a:b] - off
                num[j] += float(e @ e)
                yc = y[a:b] - np.mean(y[a:b])
                den[j] += float(yc @ yc)
                p[d.k_start + a : d.k_start + b] = yhat[a:b] + off
        preds.append((pT, pF))
    tcol = "T_probe_degC" if channel == "probe" else "T_shoulder_degC"
    outputs = {
        tcol: OutputFit(tcol, math.sqrt(num[0] / den[0]) if den[0] else math.nan, math.sqrt(num[0] / n), sT, n),
        "F_N": OutputFit("F_N", math.sqrt(num[1] / den[1]) if den[1] else math.nan, math.sqrt(num[1] / n), sF, n),
    }
    return outputs, preds
