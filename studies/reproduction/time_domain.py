"""Time domain: the simulated paper controller on every experiment, with the paper's figures redrawn."""

from __future__ import annotations

import numpy as np

from fswmpc.loop import simulate
from fswmpc.metrics import Metrics, step_responses
from fswmpc.plots.ripple import plot_ripple
from fswmpc.plots.runs import plot_runs
from fswmpc.recipe import Recipe
from fswmpc.scenarios import SCENARIOS

from .common import ASSUMED, CALIBRATED, REPRODUCED, Figures, fmt, row
from .fig29 import fig29_section, open_loop_fall
from .frequency import fig26_section

#: Experiments the paper draws with and without control in one figure.
OVERLAID = ("fig23a", "fig23b", "fig29")
#: Fig. 20's ripple amplitudes (probe, shoulder degC; force N), inputs of the simulated cell.
PAPER_RIPPLE = {"probe": 6.0, "shoulder": 3.0, "force": 750.0}
#: The window the paper measures Fig. 29's time outside in [degC].
FIG29_TOLERANCE_DEGC = 10.0
#: What the paper reports for each experiment (its integral controller), for the figures' captions.
PAPER_SAYS = {
    "fig20": "ripple +-6 / +-3 degC, +-750 N (the cell's inputs), no step numbers",
    "fig21": "lag ~90 deg (its simulation 83), ratio ~0.8 (0.74)",
    "fig22": "time constant ~0.9 s, no overshoot, no steady-state error",
    "fig23a": "no numbers",
    "fig23b": "no numbers",
    "fig25": "no numbers",
    "fig26": "T lag ~60 deg (its simulation 44), F lag ~50 deg (53)",
    "fig27": "no numbers",
    "fig29": "dip 27 degC, 1.7 s outside +-10 degC, over 80 degC fall without control",
    "corner": "no corner experiment",
}


def step_response_fig20(run) -> tuple[float, float]:
    """(force rise N, temperature rise degC) of Fig. 20's 0.5 mm z* step, from the noise-free states."""
    tr = run.trace
    before, after = tr["t_s"] < 19.0, tr["t_s"] > 30.0
    dF = tr["F_true_N"][after].mean() - tr["F_true_N"][before].mean()
    dT = tr["T_true_degC"][after].mean() - tr["T_true_degC"][before].mean()
    return float(dF), float(dT)


def figure_notes(recipe: Recipe, runs: dict, open_loop: dict, force_only) -> dict[str, str]:
    """Each figure's caption line: the model's numbers with the paper's beside them (or that it gives none)."""
    m = {name: r.metrics for name, r in runs.items()}
    dF, dT = step_response_fig20(runs["fig20"])
    fall = open_loop_fall(recipe, open_loop["fig29"])
    peak = force_only.trace["T_true_degC"].max()
    notes = {
        "fig20": f"fswmpc: the 0.5 mm step raises F by {dF:.0f} N and T by {dT:.1f} degC (Table 1: K_F, Kp_W Kp_T)",
        "fig21": f"fswmpc: lag {m['fig21'].phase_lag_T_deg:.1f} deg, ratio {m['fig21'].magnitude_ratio_T:.2f}",
        "fig22": f"fswmpc: time constant {m['fig22'].time_constant_F_s:.2f} s",
        "fig25": f"fswmpc: largest errors {m['fig25'].max_abs_err_T:.1f} degC / {m['fig25'].max_abs_err_F:.0f} N, "
        "at the set-point steps",
        "fig26": f"fswmpc: T lag {m['fig26'].phase_lag_T_deg:.1f} deg, F lag {m['fig26'].phase_lag_F_deg:.1f} deg",
        "fig27": f"fswmpc: largest errors {m['fig27'].max_abs_err_T:.1f} degC / {m['fig27'].max_abs_err_F:.0f} N",
        "fig29": f"fswmpc: dip {m['fig29'].max_abs_err_T:.1f} degC and {m['fig29'].time_outside_T_s:.2f} s outside "
        f"+-10 degC (both calibrated), no control falls {fall.vs_titanium:.0f} degC over Cu vs Ti",
        "corner": f"fswmpc: force control only peaks at {peak:.0f} degC, past the "
        f"{recipe.material.solidus_degC:g} degC "
        "solidus (outside the model); assumed heat build-up",
    }
    for name in ("fig23a", "fig23b"):
        tr = open_loop[name].trace
        notes[name] = (
            f"fswmpc: without control F {tr['F_true_N'].min():.0f}-{tr['F_true_N'].max():.0f} N, T "
            f"{tr['T_true_degC'].min():.0f}-{tr['T_true_degC'].max():.0f} degC; "
            f"with control largest force error {m[name].max_abs_err_F:.0f} N"
        )
    return {name: f"{text} | paper: {PAPER_SAYS[name]}" for name, text in notes.items()}


def time_domain_section(recipe: Recipe, figs: Figures) -> tuple[list[str], list[str]]:
    """(the section, the Fig. 29 sweep rows for the calibration section)."""
    runs = {name: simulate(recipe, sc, "integral") for name, sc in SCENARIOS.items()}
    open_loop = {name: simulate(recipe, SCENARIOS[name].with_loops("none"), "integral") for name in OVERLAID}
    force_only = simulate(recipe, SCENARIOS["corner"].with_loops("force"), "integral")
    ripple = _draw_figures(recipe, figs, runs, open_loop, force_only)
    fig22 = _fig22_steps(runs["fig22"])
    fig29_text, sweep = fig29_section(recipe, runs["fig29"], open_loop["fig29"])
    m26 = runs["fig26"].metrics
    lines = [
        *_results_table(runs, fig22, ripple),
        *_fig22_fig20_notes(recipe, runs["fig22"].metrics),
        *fig26_section(recipe, m26.phase_lag_T_deg, m26.phase_lag_F_deg),
        *fig29_text,
    ]
    lines += [fig23_line(recipe, name, open_loop[name], runs[name]) for name in ("fig23a", "fig23b")]
    lines += corner_lines(recipe, runs["corner"], force_only)
    lines += _closing_notes(recipe, runs)
    lines += _figure_lines(figs)
    return lines, sweep


def _draw_figures(recipe: Recipe, figs: Figures, runs: dict, open_loop: dict, force_only) -> dict[str, float]:
    """Every experiment's figure (overlaid where the paper overlays) and Fig. 20's ripple detail.

    Returns the ripple amplitudes fitted on the detail figure, the check that the cell applies its inputs."""
    notes = figure_notes(recipe, runs, open_loop, force_only)
    for name, res in runs.items():
        tol = FIG29_TOLERANCE_DEGC if name == "fig29" else None
        if name in OVERLAID:
            title = f"{res.scenario.title}: no control vs the paper's controller"
            plot_runs([open_loop[name], res], figs.path(name), title=title, note=notes[name], tolerance_degC=tol)
        elif name == "corner":
            title = "Corner: combined control vs force control only"
            top = recipe.material.solidus_degC + 20.0  # the model's range and a little: force-only runs far past it
            plot_runs([res, force_only], figs.path(name), title=title, note=notes[name], T_top_degC=top)
        else:
            plot_runs([res], figs.path(name), note=notes[name])
    plot_runs(
        [runs["fig29"]],
        figs.path("fig29_with_control"),
        title="Fig. 29 with control: raw samples and shoulder",
        note=notes["fig29"],
        tolerance_degC=FIG29_TOLERANCE_DEGC,
    )
    return plot_ripple(runs["fig20"], figs.path("fig20_ripple"), 10.0, 0.5, PAPER_RIPPLE)


def _fig22_steps(run) -> tuple[float, float]:
    """(largest overshoot N, largest steady-state error N) over Fig. 22's force steps, of the process force."""
    # steady state: the process force in the second up to 14 s after each step that lasts that long
    # (the plateaus are 15 s)
    steps22 = step_responses(run.trace, "F", after_s=14.0)
    overshoot22 = max(s.overshoot_process for s in steps22)
    sse22 = max(s.err_after_process for s in steps22 if np.isfinite(s.err_after_process))
    return overshoot22, sse22


def _results_table(runs: dict, fig22: tuple[float, float], ripple: dict[str, float]) -> list[str]:
    """The section's head and its table: each number the paper gives beside the model's, tagged."""
    m21, m26, m22, m29 = (runs[n].metrics for n in ("fig21", "fig26", "fig22", "fig29"))
    overshoot22, sse22 = fig22
    return [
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
            f"{CALIBRATED} (follows from the onset)",
        ),
        row(
            "Fig. 29, with control",
            "spindle speed range [rpm]",
            "-",
            "inside 1700-2900",
            f"{m29.rpm_cmd_min:.0f}-{m29.rpm_cmd_max:.0f}",
            f"{CALIBRATED} (follows from the loss and the operating point)",
        ),
        "",
    ]


def _fig22_fig20_notes(recipe: Recipe, m22: Metrics) -> list[str]:
    """Why Fig. 22's time constant differs from the paper's, and that Fig. 20's ripple is an input."""
    tau_model = 1.0 / (recipe.controller("integral").Kc_F * recipe.model.K_F)
    return [
        f"* Fig. 22 ({REPRODUCED}): the model's integral force loop has a time constant of about "
        f"1/(Kc_F K_F) = {tau_model:.1f} s; the simulated cell shows {m22.time_constant_F_s:.2f} s (time to 63 %). "
        "The paper's ~0.9 s is measured on the robot and needs a loop gain about "
        f"{tau_model / 0.9:.1f} x Table 1's Kc_F K_F; fswmpc does not tune the model to it.",
        "* Fig. 20: the ripple amplitudes are inputs of the simulated cell taken from the paper's Fig. 20 "
        "(`[cell]` T_ripple_probe_degC, T_ripple_shoulder_degC, F_ripple_N); the detail figure shows them on "
        "raw samples and the fitted amplitudes check that the cell applies them, nothing more.",
    ]


def _closing_notes(recipe: Recipe, runs: dict) -> list[str]:
    """Figs. 25 and 27, the ramps' temperature offset, Fig. 26's starting step and the limits kept."""
    return [
        f"* Fig. 25 and Fig. 27 ({REPRODUCED}; the paper gives no numbers): combined control holds both "
        "set-points (largest errors "
        f"{runs['fig25'].metrics.max_abs_err_T:.1f} degC / {runs['fig25'].metrics.max_abs_err_F:.0f} N and "
        f"{runs['fig27'].metrics.max_abs_err_T:.1f} degC / {runs['fig27'].metrics.max_abs_err_F:.0f} N, the largest "
        "at the set-point steps themselves).",
        ramp_offset_line(recipe, runs),
        f"* Fig. 26's force set-point starts with a step: the scenario's F* sine has its 90 deg phase from its "
        f"start at {SCENARIOS['fig26'].F_ref.sine.start_s:g} s, so F* jumps by "
        f"{SCENARIOS['fig26'].F_ref.sine.amplitude:g} N there (the paper's figure does not show how its sine "
        f"starts); the phase lags are fitted after the {SCENARIOS['fig26'].settle_s:g} s settling window, ten "
        "seconds after the step.",
        "",
        "Every scenario: no command outside the limits or rate limits "
        f"(limit_violations = {sum(r.metrics.limit_violations for r in runs.values())} in total).",
        "",
    ]


def _figure_lines(figs: Figures) -> list[str]:
    """What every figure draws, then the figures themselves."""
    lines = [
        "### Figures",
        "",
        "Each figure: probe (and, for single runs, shoulder) interface temperature with the raw 333 Hz samples "
        "behind the revolution average, axial force with the raw 2500 Hz samples, and the two commands; "
        "a loop that is open is labelled 'no control' (named by its run where runs are overlaid) and has no "
        "set-point line; under the title the model's numbers and the paper's; grey: the settling window "
        "excluded from the metrics; the recipe's quality windows (+-10 degC, +-250 N, `[weld]`) are shaded "
        "around the set-points of closed loops and the title names the recipe; a temperature axis that "
        "reaches the 6061 solidus marks the region above it as outside the model (the corner figure's axis "
        "stops 20 degC above the solidus, the force-only run's peak written where it leaves it). "
        "The `report` figure (`fswmpc/runtime/report.py`) still writes degC without the degree sign, "
        "titles itself with the log's file name and repeats its legend in every panel.",
        "",
        figs.link("fig20_ripple", "Fig. 20 detail: ripple"),
    ]
    for name, sc in SCENARIOS.items():
        lines.append(figs.link(name, sc.title))
    return lines + [figs.link("fig29_with_control", "Fig. 29 with control, single run"), ""]


def ramp_offset_line(recipe: Recipe, runs) -> str:
    """The steady temperature offset on a ramp: the decoupling acts on z*, which ramps, the force does not."""
    g = recipe.controller("integral")
    parts = []
    for name, window in (("fig27", (12.0, 15.0)), ("fig29", (8.0, 20.0))):
        tr = runs[name].trace
        t = tr["t_s"]
        k = (t >= window[0]) & (t < window[1])
        offset = float(np.mean(tr["T_ref_degC"][k] - tr["T_true_degC"][k]))
        z_rate = float(np.polyfit(t[k], tr["z_cmd_mm"][k], 1)[0])
        parts.append(
            f"{name} {offset:.2f} degC over {window[0]:g}-{window[1]:g} s (z* ramps at {z_rate:.3f} mm/s: "
            f"Khat_W dz*/dt / Kc_T = {g.Khat_W * z_rate / g.Kc_T:.2f} degC)"
        )
    return (
        f"* The steady temperature offset of Figs. 27 and 29 ({REPRODUCED}, the paper's law): the decoupling "
        "subtracts Khat_W z* from w*, and on a ramp z* keeps rising to hold the force, while the force (and "
        "the heat input Kp_W F it is meant to cancel) stays at F*. The temperature integrator must "
        "then ramp w* back up at Khat_W dz*/dt, and a type-1 loop does that only with a constant error "
        f"Khat_W (dz*/dt) / Kc_T: {'; '.join(parts)}. Decoupling on the force (or its set-point) instead of "
        "z* would remove it; fswmpc keeps the paper's law."
    )


def fig23_line(recipe: Recipe, name: str, open_run, closed) -> str:
    """Fig. 23's ramps: what the ramp alone gives, what the assumed softening adds, the type-1 loop's lag."""
    sc, m, mat = SCENARIOS[name], recipe.model, recipe.material
    total_mm = sc.surface_mm.value(sc.duration_s)
    rate_mm_s = (sc.surface_mm.value(20.0) - sc.surface_mm.value(10.0)) / 10.0
    lag_N = abs(rate_mm_s) / recipe.controller("integral").Kc_F
    tr = open_run.trace
    mo, mc = open_run.metrics, closed.metrics
    T_peak = float(tr["T_true_degC"].max())
    if T_peak > mat.soften_onset_degC:
        uncontrolled = (
            f"without control the force first rises with the ramp to {tr['F_true_N'].max():.0f} N ({REPRODUCED}: "
            f"K_F x the ramp), and the probe temperature climbs with it through Kp_W to {T_peak:.0f} degC, into "
            f"the {ASSUMED} softening range (from {mat.soften_onset_degC:g} degC), where the force falls to "
            f"{tr['F_true_N'].min():.0f} N. The largest error without control, {mo.max_abs_err_F:.0f} N, is "
            f"therefore the {ASSUMED} softening's, not the ramp's (K_F x {abs(total_mm):g} mm = "
            f"{m.K_F * abs(total_mm):.0f} N). The end goes the other way from the paper's: its force keeps "
            "rising (its axis runs to 8 kN; Fig. 24a: plunged too deep), the simulated force peaks at "
            f"{tr['t_s'][int(np.argmax(tr['F_true_N']))]:.0f} s and ends at {tr['F_true_N'][-1]:.0f} N, so only "
            "the rise is reproduced, not the end. The cause is the model: the softening lowers the force a plunge "
            "gives, while the heat input keeps following the unsoftened force of eq. (8) "
            "(`fswmpc/models/simulated_cell.py`), so the temperature stays in the softening range "
            f"({tr['T_true_degC'][-1]:.0f} degC at the end) while the force falls"
        )
    else:
        uncontrolled = (
            f"largest force error without control {mo.max_abs_err_F:.0f} N ({REPRODUCED}: K_F x "
            f"{abs(total_mm):g} mm = {m.K_F * abs(total_mm):.0f} N)"
        )
    return (
        f"* {sc.title} (the ramp is the paper's input): {uncontrolled}; with the paper's controller "
        f"{mc.max_abs_err_F:.0f} N ({REPRODUCED}: a type-1 loop lags a ramp by its rate over Kc_F, "
        f"{abs(rate_mm_s):.3f} mm/s / Kc_F = {lag_N:.0f} N; simulated {mc.mean_abs_err_F_end:.0f} N over the "
        "last 10 s)."
    )


def corner_lines(recipe: Recipe, combined, force_only) -> list[str]:
    """The corner case, with the softening model's range of validity."""
    mat = recipe.material
    tr = force_only.trace
    T_true = tr["T_true_degC"]
    above = tr["t_s"][T_true > mat.solidus_degC]
    mc, mf = combined.metrics, force_only.metrics
    cross = f"crosses the {mat.solidus_degC:.0f} degC solidus at {above[0]:.1f} s and " if len(above) else ""
    return [
        f"* Corner (Fig. 3; the heat build-up is {ASSUMED}: +750 rpm-equivalent over 20 s, the paper gives no "
        f"corner experiment): with force control only the probe temperature {cross}peaks at "
        f"{T_true.max():.0f} degC, and z* runs to {mf.z_cmd_max_mm:.1f} mm; with combined control the spindle "
        f"slows to {mc.rpm_cmd_min:.0f} rpm, the temperature error stays below {mc.max_abs_err_T:.1f} degC and "
        f"z* below {mc.z_cmd_max_mm:.2f} mm. **Caution:** above the solidus the simulation is outside its model. "
        f"The softening ({ASSUMED}: force falls smoothly from {mat.soften_onset_degC:.0f} degC to "
        f"{1 - mat.soften_depth:.0%} at the solidus, then stays there) and Kp_T = {recipe.model.Kp_T:g} degC/rpm "
        "were not identified there, and real 6061 would melt locally at the interface: read the force-only run "
        "as 'runs away past the solidus at this time', not as a temperature the weld would reach.",
    ]
