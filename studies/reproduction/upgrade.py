"""Beyond the paper: the Smith predictor and the delay-aware MPC on the same plant and disturbances."""

from __future__ import annotations

from fswmpc.loop import simulate
from fswmpc.plots.runs import plot_runs
from fswmpc.plots.style import CONTROLLER_NAMES
from fswmpc.recipe import Recipe
from fswmpc.scenarios import SCENARIOS

from .common import Figures, fmt, row
from .time_domain import FIG29_TOLERANCE_DEGC, PAPER_SAYS

COMPARED = ("fig21", "fig26", "fig23b", "fig29", "corner")


def compare_note(name: str, runs: list) -> str:
    """Caption line of a comparison: each controller's headline number, then what the paper reports."""
    sc = SCENARIOS[name]
    names = [CONTROLLER_NAMES[r.controller] for r in runs]
    if sc.sine_hz:
        head = "T lag / ratio: "
        each = [f"{fmt(r.metrics.phase_lag_T_deg)} deg / {fmt(r.metrics.magnitude_ratio_T, 2)}" for r in runs]
    elif sc.temperature_loop:
        head, each = "largest T error: ", [f"{fmt(r.metrics.max_abs_err_T)} degC" for r in runs]
    else:
        head, each = "largest F error: ", [f"{fmt(r.metrics.max_abs_err_F, 0)} N" for r in runs]
    listed = ", ".join(f"{n} {v}" for n, v in zip(names, each, strict=True))
    return f"fswmpc, {head}{listed} | paper (integral): {PAPER_SAYS[name]}"


def upgrade_section(recipe: Recipe, figs: Figures) -> list[str]:
    lines = [
        "## Beyond the paper: Smith predictor and delay-aware MPC",
        "",
        "Same simulated cell, same disturbances (the calibrated and assumed ones listed above included), "
        "same "
        "metrics (`fswmpc compare`). The paper names a Smith predictor as the way past its delay-limited "
        "integral loops; the MPC also previews the set-point schedules and estimates drifting disturbances. "
        "The paper has no such results, so nothing here is compared with it; the fig29 rows inherit the "
        "calibrated plate and operating point, the corner rows the assumed heat build-up.",
        "",
        row(
            "scenario",
            "controller",
            "max abs T err [degC]",
            "T outside +-10 [s]",
            "max abs F err [N]",
            "F err last 10 s [N]",
            "T lag [deg] / ratio",
            "violations",
        ),
        row(*["---"] * 8),
    ]
    for name in COMPARED:
        sc = SCENARIOS[name]
        runs = [simulate(recipe, sc, c) for c in ("integral", "smith", "mpc")]
        plot_runs(
            runs,
            figs.path(f"compare_{name}"),
            title=f"{sc.title}; three controllers",
            note=compare_note(name, runs),
            tolerance_degC=FIG29_TOLERANCE_DEGC if name == "fig29" else None,
        )
        for r in runs:
            m = r.metrics
            lag = f"{fmt(m.phase_lag_T_deg)} / {fmt(m.magnitude_ratio_T, 2)}" if m.phase_lag_T_deg is not None else "-"
            lines.append(
                row(
                    name,
                    r.controller,
                    fmt(m.max_abs_err_T),
                    fmt(m.time_outside_T_s, 2),
                    fmt(m.max_abs_err_F, 0),
                    fmt(m.mean_abs_err_F_end, 0),
                    lag,
                    m.limit_violations,
                )
            )
    return lines + [""] + [figs.link(f"compare_{n}", f"{n}: three controllers") for n in COMPARED] + [""]
