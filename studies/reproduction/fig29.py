"""Fig. 29 (titanium -> copper backing plate, -3 mm ramp): what is calibrated, what follows, the heat-loss limit."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from fswmpc.loop import simulate
from fswmpc.recipe import Recipe
from fswmpc.scenarios import (
    FIG29_HEAT_LOSS_RPM,
    FIG29_INTERFACE_S,
    FIG29_ONSET_S,
    SCENARIOS,
    Scenario,
    backing_plate,
)

from .common import CALIBRATED, REPRODUCED, fmt, row

ONSETS_S = (0.5, 1.0, 1.8, 3.0, 4.0)
LOSSES_RPM = (600.0, 900.0, 1150.0)


def variant(
    onset_s: float = FIG29_ONSET_S, loss_rpm: float = FIG29_HEAT_LOSS_RPM, op_rpm: float | None = None
) -> Scenario:
    """fig29 with another plate onset, heat loss or operating speed (everything else as shipped)."""
    sc = SCENARIOS["fig29"]
    return dataclasses.replace(
        sc,
        heat_rpm=backing_plate(FIG29_INTERFACE_S, onset_s, loss_rpm, sc.duration_s),
        op_rpm=sc.op_rpm if op_rpm is None else op_rpm,
    )


@dataclass(frozen=True)
class Fall:
    """Open-loop probe temperature fall [degC], measured two ways, and the model's split of the first."""

    vs_titanium: float  # from the titanium level just before the plate's onset to the copper minimum
    from_start: float  # from the first 3 s of the weld to the minimum (includes all ramp drift)
    plate: float  # Kp_T x the heat loss at the minimum
    ramp: float  # Kp_T Kp_W K_F x the surface fall between onset and minimum


def open_loop_fall(recipe: Recipe, run) -> Fall:
    tr, sc, m = run.trace, run.scenario, recipe.model
    t, T = tr["t_s"], tr["T_degC"]
    t0 = FIG29_INTERFACE_S - 2.0
    ti = T[(t > t0 - 1.0) & (t <= t0)].mean()
    k = int(np.argmin(np.where(t > FIG29_INTERFACE_S, T, np.inf)))
    plate = -m.Kp_T * sc.heat_rpm.value(t[k])
    ramp = -m.Kp_T * m.Kp_W * m.K_F * (sc.surface_mm.value(t[k]) - sc.surface_mm.value(t0))
    return Fall(float(ti - T[k]), float(T[t < 3.0].mean() - T.min()), plate, ramp)


def compensable_degC(recipe: Recipe, from_rpm: float | None = None) -> float:
    """Largest steady heat loss [degC at Kp_T] the spindle range can hold off (from ``from_rpm`` up)."""
    L = recipe.limits
    return recipe.model.Kp_T * (L.rpm_max - (L.rpm_min if from_rpm is None else from_rpm))


def fig29_section(recipe: Recipe, closed, open_loop) -> tuple[list[str], list[str]]:
    """(text for the time-domain section, rows of the calibration section's sweeps)."""
    return _findings(recipe, closed, open_loop_fall(recipe, open_loop)), _sweep(recipe)


def _findings(recipe: Recipe, closed, fall: Fall) -> list[str]:
    """The heat-loss limit, the uncontrolled fall, the controlled dip and why the operating point is where it is."""
    m, L = recipe.model, recipe.limits
    sc = SCENARIOS["fig29"]
    mc = closed.metrics
    span = compensable_degC(recipe)
    ops = {rpm: compensable_degC(recipe, rpm) for rpm in (sc.op_rpm, 2000.0, 2300.0)}
    rpm_end = float(np.mean(closed.trace["rpm_cmd"][-20:]))
    loss_end = -sc.heat_rpm.value(sc.duration_s)
    return [
        f"* Fig. 29, the finding (**{REPRODUCED}**): at Table 1's Kp_T = {m.Kp_T:g} degC/rpm the spindle range "
        f"{L.rpm_min:.0f}-{L.rpm_max:.0f} rpm ({L.rpm_max - L.rpm_min:.0f} rpm) can hold off at most "
        f"{L.rpm_max - L.rpm_min:.0f} x {m.Kp_T:g} = {span:.0f} degC of steady heat loss, and only "
        f"{ops[2000.0]:.0f} / {ops[2300.0]:.0f} degC from the 2000 / 2300 rpm at which the paper's other 550 degC "
        "welds ran. The paper's controlled weld recovered to 550 degC over copper inside these limits, so of "
        "its 'more than 80 degC' uncontrolled fall at most "
        f"{span:.0f} degC can be the plate's heat loss as the model sees it, and with the ramp's "
        f"{fall.ramp:.0f} degC over the same stretch the largest fall consistent with the controlled weld is "
        f"about {span + fall.ramp:.0f} degC. The rest must come from elsewhere "
        "(a process gain above Table 1's away from the operating point, or differences between the two welds). "
        "The model cannot reproduce both Fig. 29 welds at once.",
        f"* Fig. 29 without control (**{CALIBRATED}**: the fall follows the calibrated loss): measured as the "
        "paper does (over copper against titanium: the titanium "
        f"level just before the plate's onset to the copper minimum) the probe falls {fall.vs_titanium:.1f} degC: "
        f"{fall.plate:.1f} degC of plate loss (Kp_T x the calibrated loss at the minimum) plus {fall.ramp:.1f} degC "
        f"from the -3 mm ramp over the same stretch ({REPRODUCED}: lost force takes heat input with it through "
        f"Kp_W, {m.Kp_T * m.Kp_W * m.K_F:.0f} degC per mm). "
        f"Against the paper's 'over 80' that is {80.0 - fall.vs_titanium:.0f} degC short, by the limit above. "
        f"(From the start of the weld it is {fall.from_start:.1f} degC, but that adds the ramp's drift over "
        "titanium, which the paper's figure does not count.)",
        f"* Fig. 29 with control: the dip of {mc.max_abs_err_T:.1f} degC and the "
        f"{mc.time_outside_T_s:.2f} s outside +-10 degC are **{CALIBRATED}** results: the plate's onset "
        f"({FIG29_ONSET_S:g} s to 85 % of its loss) was chosen so that the dip comes out near the paper's 27 degC "
        "(sweep in the calibration section); the time outside then follows (paper 1.7 s), no onset gives both. "
        f"The spindle speed range {mc.rpm_cmd_min:.0f}-{mc.rpm_cmd_max:.0f} rpm is {CALIBRATED} too: it follows "
        f"from the calibrated operating point ({sc.op_rpm:.0f} rpm) and the calibrated loss "
        f"({FIG29_HEAT_LOSS_RPM:.0f} rpm): "
        f"at the end the integral loop has raised w* by {rpm_end - sc.op_rpm:.0f} rpm against a loss of "
        f"{loss_end:.0f} rpm there ({REPRODUCED}: a type-1 loop cancels a steady heat loss one for one).",
        f"* Why {sc.op_rpm:.0f} rpm and not the paper's 2000-2300 rpm: the paper gives no spindle speed for "
        f"Fig. 29. From 2000 rpm only {ops[2000.0]:.0f} degC of loss can be held off, which caps the "
        f"uncontrolled fall (plate plus ramp) near {ops[2000.0] + fall.ramp:.0f} degC. The operating point is "
        f"therefore **{CALIBRATED}**: {sc.op_rpm:.0f} rpm, just above the {L.rpm_min:.0f} rpm limit, was chosen to "
        "leave the largest headroom, so that the loss, and with it the uncontrolled fall, comes as close to the "
        "paper's 80 degC as the spindle range allows (plausible, not sourced: the insulating titanium plate "
        "needs less heat input than the steel backing of the other welds). The 2000 rpm weld is in the "
        "calibration section's sweep.",
    ]


def _sweep(recipe: Recipe) -> list[str]:
    """Onset, loss and operating point varied around the shipped values: what the calibration can and cannot fit."""
    L = recipe.limits
    sc = SCENARIOS["fig29"]
    sweep = [
        "Fig. 29 sweeps (paper: dip 27 degC, 1.7 s outside +-10 degC, fall >80 degC; shipped values in bold):",
        "",
        row(
            "onset [s]",
            "loss [rpm]",
            "op. point [rpm]",
            "dip [degC]",
            "outside +-10 [s]",
            "w* range [rpm]",
            "fall vs Ti, no control [degC]",
        ),
        row(*["---"] * 7),
    ]
    cases = [(o, FIG29_HEAT_LOSS_RPM, sc.op_rpm) for o in ONSETS_S]
    cases += [(FIG29_ONSET_S, loss, sc.op_rpm) for loss in LOSSES_RPM if loss != FIG29_HEAT_LOSS_RPM]
    cases += [(FIG29_ONSET_S, loss, 2000.0) for loss in (600.0, 850.0)]
    shipped = (FIG29_ONSET_S, FIG29_HEAT_LOSS_RPM, sc.op_rpm)
    found: dict[tuple[float, float, float], tuple[float, float, float]] = {}  # (dip, time outside, fall)
    for onset, loss, op in cases:
        v = variant(onset, loss, op)
        r = simulate(recipe, v, "integral").metrics
        f = open_loop_fall(recipe, simulate(recipe, v.with_loops("none"), "integral"))
        found[(onset, loss, op)] = (r.max_abs_err_T, r.time_outside_T_s, f.vs_titanium)
        cells = [
            f"{onset:g}",
            f"{loss:.0f}",
            f"{op:.0f}",
            fmt(r.max_abs_err_T),
            fmt(r.time_outside_T_s, 2),
            f"{r.rpm_cmd_min:.0f}-{r.rpm_cmd_max:.0f}",
            fmt(f.vs_titanium),
        ]
        sweep.append(row(*(f"**{c}**" for c in cells)) if (onset, loss, op) == shipped else row(*cells))
    at_2000 = max((c for c in cases if c[2] == 2000.0), key=lambda c: c[1])
    dips = [found[c][0] for c in cases if c[1:] == shipped[1:]]
    outs = [found[c][1] for c in cases if c[1:] == shipped[1:]]
    sweep += [
        "",
        f"The dip is set by the onset (the calibration knob: from {max(dips):.1f} degC at {min(ONSETS_S):g} s to "
        f"{min(dips):.1f} degC at {max(ONSETS_S):g} s) and grows with the loss; the time outside +-10 degC moves "
        f"the other way with the onset ({min(outs):.2f} to {max(outs):.2f} s), so no onset gives both the paper's "
        "27 degC and 1.7 s. The uncontrolled fall follows the loss alone. From 2000 rpm the loss must stay below "
        f"{L.rpm_max - 2000.0:.0f} rpm ({L.rpm_max:.0f} - 2000) to be held off; at {at_2000[1]:.0f} rpm the "
        f"uncontrolled fall is {found[at_2000][2]:.1f} degC, far from the paper's 80.",
        "",
    ]
    return sweep
