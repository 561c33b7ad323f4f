"""Checks before the fit: everything that makes the logs unable to identify a parameter.

All problems are collected and raised together, each naming the column (and
the file's lines where known), the parameters it costs and the fix: commands
beyond the recipe's limits, stuck or saturated sensors, units that look
wrong, inputs without a usable step, steps held too briefly or with too few
samples, and (a warning) temperatures in the softening range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fswmpc.identification.params import (
    INPUT_UNITS,
    MIN_STEP_SAMPLES,
    MIN_STEP_SNR,
    NEEDS_INPUT,
    NEEDS_OUTPUT,
)
from fswmpc.identification.problem import LogData
from fswmpc.identification.segments import StepEvent
from fswmpc.recipe import Recipe


@dataclass(frozen=True)
class Check:
    """Everything wrong with the logs for identification, collected before fitting."""

    problems: list[str]
    warnings: list[str]


def check_logs(
    datas: list[LogData],
    events: list[list[StepEvent]],
    recipe: Recipe,
    channel: str,
    sT: float,
    sF: float,
    given: bool,
) -> Check:
    """Find missing, short or sparse steps, saturated commands, stuck sensors, wrong units."""
    problems: list[str] = []
    tcol = "T_probe_degC" if channel == "probe" else "T_shoulder_degC"
    problems += _unit_problems(datas, recipe, tcol)
    problems += _limit_problems(datas, recipe)
    problems += _stuck_problems(datas, tcol)
    problems += _step_problems(datas, events, recipe, tcol, sT, sF, given)
    return Check(problems, _softening_warnings(datas, recipe, channel))


def _limit_problems(datas: list[LogData], recipe: Recipe) -> list[str]:
    """Commands beyond the cell's limits: the cell saturated, the logged command was not applied."""
    lim = recipe.limits
    problems = []
    for d in datas:
        log = d.log
        for col, lo, hi, unit, key in (
            ("rpm_cmd", lim.rpm_min, lim.rpm_max, "rpm", "rpm"),
            ("z_cmd_mm", lim.z_min_mm, lim.z_max_mm, "mm", "z"),
        ):
            u = getattr(log, col)
            bad = np.flatnonzero((u < lo - 1e-9) | (u > hi + 1e-9))
            if len(bad):
                k = int(bad[0])
                side = f"{key}_max" if u[k] > hi else f"{key}_min"
                bound = hi if u[k] > hi else lo
                problems.append(
                    f"{log.source}: {col} = {u[k]:g} {unit} at t = {log.t_s[k]:g} s is beyond "
                    f"[limits] {side} "
                    f"= {bound:g} {unit} of {recipe.source}, so the cell saturated there and the "
                    "logged command "
                    "was not applied (give the recipe of the cell that made the log, or cut that "
                    "part out with --segment)"
                )
    return problems


def _stuck_problems(datas: list[LogData], tcol: str) -> list[str]:
    """Stuck or saturated sensors over the fitted range: those samples say nothing of the process."""
    problems = []
    for d in datas:
        t_used = (d.log.t_s[d.k_start + d.segs[0][0]], d.log.t_s[d.k_start + d.segs[-1][1] - 1])
        for run in d.cond.flat:
            if run.column not in (tcol, "F_N") or run.t1_s < t_used[0] or run.t0_s > t_used[1]:
                continue
            params = NEEDS_OUTPUT["T" if run.column == tcol else "F"]
            problems.append(
                f"cannot identify {', '.join(params)}: {run.column} in {d.log.source} holds "
                f"{run.value:g} exactly from t = {run.t0_s:g} to {run.t1_s:g} s{run.where()} "
                "(sensor stuck, saturated or disconnected); cut it out with --segment"
            )
    return problems


def _step_problems(
    datas: list[LogData],
    events: list[list[StepEvent]],
    recipe: Recipe,
    tcol: str,
    sT: float,
    sF: float,
    given: bool,
) -> list[str]:
    """Steps in each input, large enough and long enough for the base model's response to show."""
    prior = recipe.model
    problems: list[str] = []
    min_size = {
        "rpm_cmd": MIN_STEP_SNR * sT / prior.Kp_T,
        "z_cmd_mm": MIN_STEP_SNR * sF / prior.K_F,
    }
    need_s = {
        "rpm_cmd": prior.Td_T + 5.0 * prior.tau_T + 0.5,
        "z_cmd_mm": prior.Td_F + 3.0 / (prior.zeta * prior.wn),
    }
    need_why = {
        "rpm_cmd": "the temperature response needs about {:.1f} s (Td_T + 5 tau_T + 0.5 s of the base model)",
        "z_cmd_mm": "the force response needs about {:.1f} s (Td_F + 3/(zeta wn) of the base model)",
    }
    big_all = [e for ev in events for e in ev if abs(e.size) >= min_size[e.input]]
    for col, params in NEEDS_INPUT.items():
        unit = INPUT_UNITS[col]
        big = [e for e in big_all if e.input == col]
        if not big:
            largest = max((abs(e.size) for ev in events for e in ev if e.input == col), default=0.0)
            sat = _saturation_note(datas, col, recipe)
            problems.append(
                f"cannot identify {', '.join(params)}: no step in {col} (largest change "
                f"{largest:.3g} {unit}; a usable step is at least {min_size[col]:.3g} {unit} for a "
                f"response of {MIN_STEP_SNR:g} noise standard deviations){sat}; "
                f"add {col} steps (fswmpc plan-steps)"
            )
            continue
        longest = _longest_hold(datas, big, big_all, given)
        if longest < need_s[col]:
            problems.append(
                f"cannot identify {', '.join(params)}: log too short after the {col} steps: "
                f"the longest is followed by {longest:.2f} s before the next step or the end of "
                f"its segment, but {need_why[col].format(need_s[col])}; hold the steps longer"
            )
        _sparse_steps(problems, datas, big, col, params, tcol, need_s[col])
    return problems


def _longest_hold(datas: list[LogData], big: list[StepEvent], big_all: list[StepEvent], given: bool) -> float:
    """The longest time [s] a step is followed before the next step or the end of its segment."""
    longest = 0.0
    for e in big:
        d = datas[e.log]
        end = d.k_start + d.segs[-1][1]
        if given:  # the end of the segment the step lies in; a step in none of them is not used
            ends = [d.k_start + b for a, b in d.segs if d.k_start + a <= e.k0 < d.k_start + b]
            if not ends:
                continue
            end = ends[0]
        nxt = [f.k0 for f in big_all if f.log == e.log and f.k0 >= e.k1]
        longest = max(longest, (min([*nxt, end]) - e.k0) * d.timing.period_s)
    return longest


def _softening_warnings(datas: list[LogData], recipe: Recipe, channel: str) -> list[str]:
    """Nonlinearity: the probe in the softening range, where the linear model does not hold."""
    warnings = []
    if channel == "probe":
        for d in datas:
            T_max = float(np.max(d.log.T_probe_degC[d.k_start :]))
            if T_max > recipe.material.soften_onset_degC:
                warnings.append(
                    f"{d.log.source}: the probe reaches {T_max:.1f} degC, above [material] "
                    "soften_onset_degC "
                    f"= {recipe.material.soften_onset_degC:g}: the force falls there, which the "
                    "linear model cannot follow"
                )
    return warnings


def _saturation_note(datas: list[LogData], col: str, recipe: Recipe) -> str:
    lim = recipe.limits
    lo, hi, key = (lim.rpm_min, lim.rpm_max, "rpm") if col == "rpm_cmd" else (lim.z_min_mm, lim.z_max_mm, "z")
    u = np.concatenate([getattr(d.log, col)[d.k_start :] for d in datas])
    for bound, name in ((hi, f"{key}_max"), (lo, f"{key}_min")):
        frac = float(np.mean(np.abs(u - bound) <= 1e-6 * (hi - lo)))
        if frac >= 0.5:
            share = f"{100 * frac:.0f}% of the log"
            return f"; it sits at [limits] {name} = {bound:g} for {share} (saturated)"
    return ""


def _sparse_steps(
    problems: list[str],
    datas: list[LogData],
    big: list[StepEvent],
    col: str,
    params: tuple[str, ...],
    tcol: str,
    need_s: float,
) -> None:
    """A step whose response window holds too few samples of the output it moves."""
    out = tcol if col == "rpm_cmd" else "F_N"
    counts = []
    for e in big:
        times = datas[e.log].cond.sample_times.get(out)
        if times is not None:
            counts.append(int(np.sum((times >= e.t_s) & (times < e.t_s + need_s))))
    if counts and max(counts) < MIN_STEP_SAMPLES:
        problems.append(
            f"cannot identify {', '.join(params)}: too few {out} samples in the {col} steps (at most "
            f"{max(counts)} in the {need_s:.1f} s after a step, at least {MIN_STEP_SAMPLES} needed); "
            f"log {out} faster"
        )


def _unit_problems(datas: list[LogData], recipe: Recipe, tcol: str) -> list[str]:
    """Columns whose level says they are in the wrong unit (kN, kelvin, metres)."""
    op = recipe.operating_point
    out = []
    for d in datas:
        log, src = d.log, d.log.source
        F = float(np.median(log.F_N))
        if abs(F) < 0.02 * op.F_N:
            out.append(
                f"{src}: column F_N: median {F:.4g}, but the operating point is {op.F_N:g} N: the force "
                "looks like kN; log it in newtons (multiply by 1000)"
            )
        for c in dict.fromkeys(("T_probe_degC", tcol)):
            T = float(np.median(log.temperature("shoulder" if c == "T_shoulder_degC" else "probe")))
            if T > recipe.material.solidus_degC:
                hint = (
                    " it looks like kelvin; log degC (subtract 273.15)"
                    if T - 273.15 < recipe.material.solidus_degC
                    else " check the column's unit"
                )
                out.append(
                    f"{src}: column {c}: median {T:.4g}, above [material] solidus_degC = "
                    f"{recipe.material.solidus_degC:g} (friction stir welding stays below the solidus):{hint}"
                )
        z = float(np.median(log.z_cmd_mm))
        if 0 < abs(z) < 0.02 * abs(op.z_mm):
            out.append(
                f"{src}: column z_cmd_mm: median {z:.4g}, but the operating point is {op.z_mm:g} mm: "
                "z* looks like metres; log it in mm (multiply by 1000)"
            )
    return out
