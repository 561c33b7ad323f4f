"""Time domain: the simulated paper controller on every experiment, with the paper's figures redrawn."""

from __future__ import annotations

import numpy as np

from fswmpc.loop import simulate
from fswmpc.plots import plot_ripple, plot_runs
from fswmpc.recipe import Recipe
from fswmpc.scenarios import SCENARIOS

from .common import ASSUMED, CALIBRATED, REPRODUCED, Figures, fmt, row
from .fig29 import fig29_section
from .frequency import fig26_section

#: Experiments the paper draws with and without control in one figure.
OVERLAID = ("fig23a", "fig23b", "fig29")


def time_domain_section(recipe: Recipe, figs: Figures) -> tuple[list[str], list[str]]:
    """(the section, the Fig. 29 sweep rows for the calibration section)."""
    runs = {name: simulate(recipe, sc, "integral") for name, sc in SCENARIOS.items()}
    open_loop = {name: simulate(recipe, SCENARIOS[name].with_loops("none"), "integral") for name in OVERLAID}
    force_only = simulate(recipe, SCENARIOS["corner"].with_loops("force"), "integral")
    for name, res in runs.items():
        if name in OVERLAID:
            plot_runs(
                [open_loop[name], res], figs.path(name), title=f"{res.scenario.title}: no control vs with control"
            )
        elif name == "corner":
            plot_runs([force_only, res], figs.path(name), title="Corner: force control only vs combined control")
        else:
            plot_runs([res], figs.path(name))
    plot_runs([runs["fig29"]], figs.path("fig29_with_control"), title="Fig. 29 with control: raw samples and shoulder")
    paper_ripple = {"probe": 6.0, "shoulder": 3.0, "force": 750.0}
    ripple = plot_ripple(runs["fig20"], figs.path("fig20_ripple"), 10.0, 0.5, paper_ripple)
    m21, m26, m22, m29 = (runs[n].metrics for n in ("fig21", "fig26", "fig22", "fig29"))
    t22 = runs["fig22"].trace
    overshoot22 = max(0.0, t22["F_true_N"][(t22["t_s"] > 5) & (t22["t_s"] < 20)].max() - 4500.0)
    sse22 = abs(np.mean(t22["F_ref_N"][-40:] - t22["F_true_N"][-40:]))
    m = recipe.model
    tau_model = 1.0 / (recipe.controller("integral").Kc_F * m.K_F)
    fig29_text, sweep = fig29_section(recipe, runs["fig29"], open_loop["fig29"])
    lines = [
        "## Time domain: the simulated paper controller",
        "",
        "Simulated cell with ripple at spindle frequency, sensor noise, the robot's 10 Hz updates and the "
        "revolution average; lags and ratios fitted at the command frequency after the settling window.",
        "",
        row("experiment", "quantity", "paper (simulation)", "paper (experiment)", "fswmpc", "tag"),
        row(*["---"] * 6),
        row("Fig. 21, T* 10 degC at 0.2 Hz", "phase lag [deg]", "83", "~90", fmt(m21.phase_lag_T_deg), REPRODUCED),
        row("Fig. 21", "magnitude ratio", "0.74", "~0.8", fmt(m21.magnitude_ratio_T, 3), REPRODUCED),
        row("Fig. 26, sinusoids at 0.1 Hz", "T phase lag [deg]", "44", "~60", fmt(m26.phase_lag_T_deg), REPRODUCED),
        row("Fig. 26", "F phase lag [deg]", "53", "~50", fmt(m26.phase_lag_F_deg), f"{REPRODUCED} (differs)"),
        row(
            "Fig. 22, 500 N steps",
            "closed-loop time constant [s]",
            "-",
            "~0.9",
            fmt(m22.time_constant_F_s, 2),
            f"{REPRODUCED} (differs)",
        ),
        row(
            "Fig. 22",
            "overshoot / steady-state error",
            "-",
            "none / none",
            f"{overshoot22:.0f} N / {sse22:.1f} N",
            REPRODUCED,
        ),
        row(
            "Fig. 20, position control",
            "ripple probe / shoulder / force",
            "-",
            "+-6 degC / +-3 degC / +-750 N",
            f"+-{ripple['probe']:.1f} / +-{ripple['shoulder']:.1f} / +-{ripple['force']:.0f} N",
            "input from the paper (not a result)",
        ),
        row("Fig. 29, with control", "probe temperature dip [degC]", "-", "27", fmt(m29.max_abs_err_T), CALIBRATED),
        row(
            "Fig. 29, with control",
            "time outside +-10 degC [s]",
            "-",
            "1.7",
            fmt(m29.time_outside_T_s, 2),
            f"follows from the {CALIBRATED} onset",
        ),
        row(
            "Fig. 29, with control",
            "spindle speed range [rpm]",
            "-",
            "inside 1700-2900",
            f"{m29.rpm_cmd_min:.0f}-{m29.rpm_cmd_max:.0f}",
            f"follows from {CALIBRATED} loss and {ASSUMED} start",
        ),
        "",
        f"* Fig. 22 ({REPRODUCED}): the model's integral force loop has a time constant of about "
        f"1/(Kc_F K_F) = {tau_model:.1f} s; the simulated cell shows {m22.time_constant_F_s:.2f} s (time to 63 %). "
        "The paper's ~0.9 s is measured on the robot and needs a loop gain about "
        f"{tau_model / 0.9:.1f} x Table 1's Kc_F K_F; fswmpc does not tune the model to it.",
        "* Fig. 20: the ripple amplitudes are inputs of the simulated cell taken from the paper's Fig. 20 "
        "(`[cell]` T_ripple_probe_degC, T_ripple_shoulder_degC, F_ripple_N); the detail figure shows them on "
        "raw samples and the fitted amplitudes check that the cell applies them, nothing more.",
        *fig26_section(recipe, m26.phase_lag_T_deg, m26.phase_lag_F_deg),
        *fig29_text,
    ]
    for name in ("fig23a", "fig23b"):
        mo, mc = open_loop[name].metrics, runs[name].metrics
        lines.append(
            f"* {SCENARIOS[name].title} ({REPRODUCED}, the ramp is the paper's input): largest force error "
            f"{mo.max_abs_err_F:.0f} N without control, {mc.max_abs_err_F:.0f} N with the paper's controller "
            f"(a type-1 loop keeps a constant lag behind a ramp: {mc.mean_abs_err_F_end:.0f} N over the last 10 s)."
        )
    lines += corner_lines(recipe, runs["corner"], force_only)
    lines += [
        f"* Fig. 25 and Fig. 27: combined control holds both set-points (largest errors "
        f"{runs['fig25'].metrics.max_abs_err_T:.1f} degC / {runs['fig25'].metrics.max_abs_err_F:.0f} N and "
        f"{runs['fig27'].metrics.max_abs_err_T:.1f} degC / {runs['fig27'].metrics.max_abs_err_F:.0f} N, the largest "
        "at the set-point steps themselves).",
        "",
        "Every scenario: no command outside the limits or rate limits "
        f"(limit_violations = {sum(r.metrics.limit_violations for r in runs.values())} in total).",
        "",
        "### Figures",
        "",
        "Each figure: probe (and, for single runs, shoulder) interface temperature with the raw 333 Hz samples "
        "behind the revolution average, axial force with the raw 2500 Hz samples, and the two commands; "
        "a loop that is open is labelled 'no control'; grey: the settling window excluded from the metrics.",
        "",
        figs.link("fig20_ripple", "Fig. 20 detail: ripple"),
    ]
    for name, sc in SCENARIOS.items():
        lines.append(figs.link(name, sc.title))
    lines += [figs.link("fig29_with_control", "Fig. 29 with control, single run"), ""]
    return lines, sweep


def corner_lines(recipe: Recipe, combined, force_only) -> list[str]:
    """The corner case, with the softening model's range of validity."""
    cell = recipe.cell
    tr = force_only.trace
    T_true = tr["T_true_degC"]
    above = tr["t_s"][T_true > cell.solidus_degC]
    mc, mf = combined.metrics, force_only.metrics
    cross = f"crosses the {cell.solidus_degC:.0f} degC solidus at {above[0]:.1f} s and " if len(above) else ""
    return [
        f"* Corner (Fig. 3; the heat build-up is {ASSUMED}: +750 rpm-equivalent over 20 s, the paper gives no "
        f"corner experiment): with force control only the probe temperature {cross}peaks at "
        f"{T_true.max():.0f} degC, and z* runs to {mf.z_cmd_max_mm:.1f} mm; with combined control the spindle "
        f"slows to {mc.rpm_cmd_min:.0f} rpm, the temperature error stays below {mc.max_abs_err_T:.1f} degC and "
        f"z* below {mc.z_cmd_max_mm:.2f} mm. **Caution:** above the solidus the simulation is outside its model. "
        f"The softening ({ASSUMED}: force falls smoothly from {cell.soften_onset_degC:.0f} degC to "
        f"{1 - cell.soften_depth:.0%} at the solidus, then stays there) and Kp_T = {recipe.model.Kp_T:g} degC/rpm "
        "were not identified there, and real 6061 would melt locally at the interface: read the force-only run "
        "as 'runs away past the solidus at this time', not as a temperature the weld would reach.",
    ]
