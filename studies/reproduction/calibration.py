"""The inputs that are not Table 1: what each is, where it comes from, how the results move with it."""

from __future__ import annotations

from fswmpc.recipe import Recipe, load_recipe
from fswmpc.scenarios import FIG29_HEAT_LOSS_RPM, FIG29_ONSET_S, SCENARIOS

from .common import ASSUMED, CALIBRATED, cnc_recipe, row

#: One row of the inputs table: (input, value, tag, source / what it was fitted to, and what it moves).
Input = tuple[str, str, str, str]


def measured_row() -> Input:
    """``paper_measured.toml``: the force model fitted to the paper's measured force loop.

    The fit is studies/paper_measured_fit.py; the numbers here are recomputed from the recipe."""
    from fswmpc.analysis import analyze_loop, integral_loops
    from fswmpc.loop import simulate

    r = load_recipe("paper_measured")
    force = analyze_loop(integral_loops(r.model, r.controller("integral"))["force"])
    gm = force.gain_margin_db
    tau = simulate(r, SCENARIOS["fig22"], "integral").metrics.time_constant_F_s
    return (
        "`paper_measured.toml` force model",
        f"K_F {r.model.K_F:g} N/mm ({1e3 / r.model.K_F:.2f} mm/kN at the tool), zeta {r.model.zeta:g}",
        CALIBRATED,
        f"fitted to the paper's measured force loop: gain margin {gm:.2f} dB (paper 7 dB), Fig. 22 time "
        f"constant {tau:.3f} s (paper ~0.9 s; with a 7 dB margin the delay keeps it above 0.97 s); its force "
        f"loop's -3 dB bandwidth is then {force.bandwidth_hz:.2f} Hz against the paper's ~0.1 Hz, so the "
        "paper's three numbers do not fit one model; not used by the reproduction, which runs Table 1; "
        "`compare --recipe paper_measured` runs on it",
    )


def _scenario_inputs(recipe: Recipe) -> list[Input]:
    """The experiments' own inputs: Fig. 29's plate and operating point, the corner, speeds and ramps."""
    sc29 = SCENARIOS["fig29"]
    return [
        (
            "fig29 plate heat loss",
            f"{FIG29_HEAT_LOSS_RPM:.0f} rpm-equivalent ({recipe.model.Kp_T * FIG29_HEAT_LOSS_RPM:.0f} degC at Kp_T)",
            CALIBRATED,
            "as large as the spindle range can hold off from the operating point (the paper's controlled weld "
            "stayed inside 1700-2900 rpm); moves the uncontrolled fall and the w* range",
        ),
        (
            "fig29 plate onset",
            f"{FIG29_ONSET_S:g} s to 85 % of the loss",
            CALIBRATED,
            "fitted to the paper's 27 degC dip with control; moves the dip and the time outside +-10 degC",
        ),
        ("fig29 onset start", "2 s before the interface", "from the paper", "the paper: ~2 s (10 mm) before"),
        (
            "fig29 loss shape after onset",
            "97 % at +4 s, 100 % at +10 s, 96 % at the end",
            ASSUMED,
            "the paper's words: w* keeps rising, then levels off; less loss towards the plate's ends",
        ),
        (
            "fig29 operating point",
            f"{sc29.op_rpm:.0f} rpm",
            CALIBRATED,
            "not given by the paper; chosen just above the 1700 rpm limit for the largest headroom, towards the "
            "paper's >80 degC fall; moves the w* range and caps the loss that can be held off (sweep below)",
        ),
        (
            "corner heat build-up",
            "+750 rpm-equivalent over 8-28 s, from 2500 rpm",
            ASSUMED,
            "the paper shows no corner experiment (Fig. 3 is a schematic)",
        ),
        (
            "fig26 / fig22 / fig23 operating speed",
            "2300 rpm",
            f"from the paper (Figs. 22, 23); fig26 {ASSUMED}",
            "inside the 2000-2300 rpm of the paper's welds",
        ),
        ("ramp disturbances", "+3 / -5 / -3 mm over the 170 mm weld", "from the paper", "Figs. 23, 27, 29"),
    ]


def _cell_inputs(recipe: Recipe) -> list[Input]:
    """The simulated cell's, the material's and the machines' inputs: ripple, noise, softening, delays, the mill."""
    cell, L = recipe.cell, recipe.limits
    cnc = cnc_recipe()
    return [
        (
            "ripple",
            f"probe +-{cell.T_ripple_probe_degC:g} degC, shoulder +-{cell.T_ripple_shoulder_degC:g} "
            f"degC, force +-{cell.F_ripple_N:g} N",
            "from the paper",
            "Fig. 20",
        ),
        ("sensor noise", f"{cell.T_noise_degC:g} degC, {cell.F_noise_N:g} N (std)", ASSUMED, "not given"),
        (
            "shoulder offset",
            f"{abs(cell.shoulder_offset_degC):g} degC below the probe",
            ASSUMED,
            "Figs. 25-26 show the shoulder below the probe; no number",
        ),
        (
            "softening",
            f"from {recipe.material.soften_onset_degC:g} degC, {recipe.material.soften_depth:.0%} of the force lost at "
            f"{recipe.material.solidus_degC:g} degC",
            ASSUMED,
            "the paper describes softening near the solidus, no model",
        ),
        ("serial link latency", f"{cell.link_latency_s * 1e3:g} ms", ASSUMED, "part of Td in the delay budget"),
        (
            "Table 1's delays are the cell's",
            "Td_T, Td_F include link, robot tick and filter",
            ASSUMED,
            "the paper identified Td from command to measurement; sets the process transport delay",
        ),
        (
            "CNC mill (section 5.2)",
            f"fn {cnc.model.fn_hz:g} Hz, K_F {cnc.model.K_F:g} N/mm, zeta {cnc.model.zeta:g}; thermal model "
            "and Kc_T as the robot's",
            ASSUMED,
            "the paper gives the mill's 85 ms and 0.05 mm/kN (one spring: K_F = k/2 is 0.1 mm/kN) only; "
            "fn etc. by the lumped mechanics; moves the "
            "section 5.2 numbers and the mill's point on Fig. 32",
        ),
        measured_row(),
        (
            "rate limits",
            f"{L.rpm_rate:g} rpm/s, {L.z_rate:g} mm/s",
            ASSUMED,
            "the paper says the actuators are rate limited, no number",
        ),
    ]


def calibration_section(recipe: Recipe, fig29_sweep: list[str]) -> list[str]:
    """Every input that is not Table 1, so that no calibrated number passes for a reproduced one."""
    inputs = _scenario_inputs(recipe) + _cell_inputs(recipe)
    lines = [
        "## What is calibrated and assumed",
        "",
        "Table 1, the paper's gains, limits, set-points and command programs are used as printed. Every other "
        "input is listed here; a number that depends on a calibrated input is tagged calibrated in the tables "
        "above and is never compared with the paper as if it were reproduced. The tests assert derived "
        "figures (margins, lags, steady-state relations, the heat-loss limit), not these targets.",
        "",
        row("input", "value", "tag", "source / what it was fitted to, and what it moves"),
        row(*["---"] * 4),
        *[row(*i) for i in inputs],
        "",
        *fig29_sweep,
    ]
    return lines
