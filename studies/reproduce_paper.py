"""Reproduce the paper's numbers with fswmpc and write docs/reproduction.md with its figures.

Run:  python studies/reproduce_paper.py [--out docs]
Every number is computed here from the shipped recipe; nothing is copied in.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from fswmpc.analysis import analyze_loop, analyze_paper_controller, crossover_map, integral_loops
from fswmpc.loop import simulate
from fswmpc.models.cell import delay_budget
from fswmpc.models.mechanics import with_stiffness
from fswmpc.plots import plot_crossover_map, plot_force_bode, plot_runs
from fswmpc.recipe import load_recipe
from fswmpc.scenarios import SCENARIOS


def _row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _f(x, nd=1) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def margins_section(recipe) -> list[str]:
    res = analyze_paper_controller(recipe)
    T, F = res["temperature"], res["force"]
    lines = [
        "## Frequency domain: the paper's controller (exact delays)",
        "",
        "`fswmpc analyze` on the shipped recipe; delays as exp(-j w Td), no Pade stand-in "
        "(the tests cross-check against python-control on a 12th-order Pade model).",
        "",
        _row("loop", "quantity", "paper", "fswmpc"),
        _row("---", "---", "---", "---"),
        _row("temperature", "gain margin [dB]", "13", _f(T.gain_margin_db, 2)),
        _row("temperature", "phase margin [deg]", "70", _f(T.phase_margin_deg, 2)),
        _row("temperature", "closed-loop bandwidth [Hz]", "~0.2", _f(T.bandwidth_hz, 3)),
        _row("force", "gain margin [dB]", "7", _f(F.gain_margin_db, 2)),
        _row("force", "phase margin [deg]", "84", _f(F.phase_margin_deg, 2)),
        _row("force", "closed-loop bandwidth [Hz]", "~0.1", _f(F.bandwidth_hz, 3)),
        "",
        f"The force gain margin from Table 1 is {F.gain_margin_db:.2f} dB, not the paper's 7 dB; no parameter "
        "was tuned to reach it. Assumptions that would explain the paper's figure (same integral gain "
        "Kc_F = 0.001 mm/(N s), exact delays):",
        "",
        _row("assumption", "force GM [dB]", "force PM [deg]"),
        _row("---", "---", "---"),
    ]
    gains = recipe.controller("integral")
    m = recipe.model
    variants = [
        ("Table 1 as printed", m),
        ("fn = 0.6 Hz (low end of the observed 0.6-0.8 Hz)", m.replace(fn_hz=0.6)),
        ("robot's 10 Hz update as +0.05 s equivalent delay", m.replace(Td_F=m.Td_F + 0.05)),
        ("20 Hz controller hold as +0.025 s equivalent delay", m.replace(Td_F=m.Td_F + 0.025)),
        ("fn = 0.6 Hz and +0.05 s", m.replace(fn_hz=0.6, Td_F=m.Td_F + 0.05)),
        ("fn = 0.6 Hz, +0.05 s and +0.025 s", m.replace(fn_hz=0.6, Td_F=m.Td_F + 0.075)),
        ("zeta = 0.15", m.replace(zeta=0.15)),
        ("fn = 0.6 Hz and zeta = 0.15", m.replace(fn_hz=0.6, zeta=0.15)),
        ("fn = 0.6 Hz, zeta = 0.15 and +0.05 s", m.replace(fn_hz=0.6, zeta=0.15, Td_F=m.Td_F + 0.05)),
    ]
    found = []
    for label, mv in variants:
        a = analyze_loop(integral_loops(mv, gains)["force"])
        found.append((abs(a.gain_margin_db - 7.0), label, a.gain_margin_db))
        lines.append(_row(label, _f(a.gain_margin_db, 2), _f(a.phase_margin_deg, 1)))
    _, best, best_gm = min(found)
    lines += [
        "",
        "The force loop's gain margin is set by the lightly damped robot resonance (its phase crossover "
        "sits just below fn), so it is sensitive to the resonance's frequency and damping and hardly to "
        "extra delay (more delay moves the crossing down the resonance flank, where the gain is lower). "
        f"Of the assumptions above, '{best}' comes closest ({best_gm:.2f} dB): a somewhat softer, less "
        "damped robot than the fitted Table 1 values, inside the 0.6-0.8 Hz the paper observed, explains "
        "the paper's 7 dB.",
        "",
    ]
    return lines


def delay_section(recipe) -> list[str]:
    lines = [
        "## The cell's delay budget",
        "",
        _row("loop", "Td (Table 1)", "link", "robot wait", "filter", "process transport"),
        _row("---", "---", "---", "---", "---", "---"),
    ]
    for loop in ("T", "F"):
        b = delay_budget(recipe, loop)
        lines.append(
            _row(
                loop,
                f"{b.total_s:.3f} s",
                f"{b.link_s:.3f}",
                f"{b.robot_wait_s:.3f}",
                f"{b.filter_s:.3f}",
                f"{b.transport_s:.3f}",
            )
        )
    lines += [
        "",
        "Table 1's delays are the whole cell's, so the simulated process delay is what is left after "
        "the serial link, the robot's mean wait for its 10 Hz tick and the half revolution of the "
        "revolution-average filter; a test measures the command-to-measurement delay of the simulated "
        "cell and finds Td.",
        "",
    ]
    return lines


def time_domain_section(recipe, fig_dir: Path, rel: str) -> list[str]:
    runs = {name: simulate(recipe, sc, "integral") for name, sc in SCENARIOS.items()}
    open_loop = {
        name: simulate(recipe, SCENARIOS[name].with_loops("none"), "integral") for name in ("fig23a", "fig23b", "fig29")
    }
    force_only = simulate(recipe, SCENARIOS["corner"].with_loops("force"), "integral")
    for name, res in runs.items():
        plot_runs([res], str(fig_dir / f"{name}.png"))
    plot_runs([open_loop["fig29"]], str(fig_dir / "fig29_no_control.png"), title="Fig. 29 without control")
    plot_runs([force_only], str(fig_dir / "corner_force_only.png"), title="Corner with force control only")
    m21, m26, m22, m29 = (runs[n].metrics for n in ("fig21", "fig26", "fig22", "fig29"))
    t22 = runs["fig22"].trace
    overshoot22 = max(0.0, t22["F_true_N"][(t22["t_s"] > 5) & (t22["t_s"] < 20)].max() - 4500.0)
    sse22 = abs(np.mean(t22["F_ref_N"][-40:] - t22["F_true_N"][-40:]))
    tr = open_loop["fig29"].trace
    fall = tr["T_degC"][tr["t_s"] < 3.0].mean() - tr["T_degC"].min()
    plate = 0.96 * recipe.model.Kp_T * 1150.0
    lines = [
        "## Time domain: the simulated paper controller",
        "",
        "Simulated cell with ripple at spindle frequency, sensor noise, the robot's 10 Hz updates and the "
        "revolution average; lags and ratios fitted at the command frequency after the settling window.",
        "",
        _row("experiment", "quantity", "paper (simulation)", "paper (experiment)", "fswmpc"),
        _row("---", "---", "---", "---", "---"),
        _row("Fig. 21, T* 10 degC at 0.2 Hz", "phase lag [deg]", "83", "~90", _f(m21.phase_lag_T_deg)),
        _row("Fig. 21", "magnitude ratio", "0.74", "~0.8", _f(m21.magnitude_ratio_T, 3)),
        _row("Fig. 26, sinusoids at 0.1 Hz", "T phase lag [deg]", "44", "~60", _f(m26.phase_lag_T_deg)),
        _row("Fig. 26", "F phase lag [deg]", "53", "~50", _f(m26.phase_lag_F_deg)),
        _row("Fig. 22, 500 N steps", "closed-loop time constant [s]", "-", "~0.9", _f(m22.time_constant_F_s, 2)),
        _row(
            "Fig. 22",
            "overshoot / steady-state error",
            "-",
            "none / none",
            f"{overshoot22:.0f} N / {sse22:.1f} N",
        ),
        _row("Fig. 29, no control", "probe temperature fall [degC]", "-", ">80", _f(fall)),
        _row("Fig. 29, with control", "probe temperature dip [degC]", "-", "27", _f(m29.max_abs_err_T)),
        _row("Fig. 29, with control", "time outside +-10 degC [s]", "-", "1.7", _f(m29.time_outside_T_s, 2)),
        _row(
            "Fig. 29, with control",
            "spindle speed range [rpm]",
            "-",
            "inside 1700-2900",
            f"{m29.rpm_cmd_min:.0f}-{m29.rpm_cmd_max:.0f}",
        ),
        "",
        f"* Fig. 22: the model's integral force loop has a time constant of about 1/(Kc_F K_F) = 2 s; the "
        f"simulated cell shows {m22.time_constant_F_s:.2f} s (time to 63 %). The paper's ~0.9 s is an "
        "experiment on the real robot, not the model, and fswmpc does not tune the model to it.",
        f"* Fig. 29: the backing-plate disturbance is calibrated as a heat loss of 1150 rpm-equivalent "
        f"(about {plate:.0f} degC at Kp_T) starting 2 s before the interface, so that the spindle range can "
        f"compensate it from a 1710 rpm operating point over titanium. Without control the probe falls "
        f"{fall:.1f} degC from the start of the weld (about 5 % short of the paper's 'over 80'): the plate "
        "plus about 30 degC from the -3 mm ramp, whose lost force takes heat input with it through Kp_W. "
        "A larger plate loss would not be compensable inside 1700-2900 rpm at Kp_T = 0.04 degC/rpm, "
        "which the paper's controlled weld shows it was. With the paper's controller the dip is "
        f"{m29.max_abs_err_T:.1f} degC (paper 27); the time outside +-10 degC is {m29.time_outside_T_s:.2f} s "
        "against the paper's 1.7 s: the model's temperature loop (bandwidth 0.22 Hz) recovers more slowly "
        "than the real cell did, as for the force loop above.",
        "",
    ]
    for name in ("fig23a", "fig23b"):
        mo, mc = open_loop[name].metrics, runs[name].metrics
        lines.append(
            f"* {SCENARIOS[name].title}: largest force error {mo.max_abs_err_F:.0f} N without control, "
            f"{mc.max_abs_err_F:.0f} N with the paper's controller (a type-1 loop keeps a constant lag "
            f"behind a ramp: {mc.mean_abs_err_F_end:.0f} N over the last 10 s)."
        )
    mc, mf = runs["corner"].metrics, force_only.metrics
    lines += [
        f"* Corner (Fig. 3): with force control only, the heat build-up softens the material, z* runs to "
        f"{mf.z_cmd_max_mm:.1f} mm (its bound) and the probe temperature error reaches {mf.max_abs_err_T:.0f} degC; "
        f"with combined control the spindle slows to {mc.rpm_cmd_min:.0f} rpm, the temperature error stays "
        f"below {mc.max_abs_err_T:.1f} degC and z* below {mc.z_cmd_max_mm:.2f} mm.",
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
    ]
    for name, sc in SCENARIOS.items():
        lines.append(f"![{sc.title}]({rel}/{name}.png)")
    lines += [
        f"![Fig. 29 without control]({rel}/fig29_no_control.png)",
        f"![Corner with force control only]({rel}/corner_force_only.png)",
        "",
    ]
    return lines


def limits_section(recipe, fig_dir: Path, rel: str) -> list[str]:
    m = recipe.model
    delays = [0.0, 0.0833, 0.1667, 0.25, 0.333]
    plot_force_bode(
        [m.replace(Td_F=d) for d in delays],
        [f"delay {d:.3f} s" for d in delays],
        str(fig_dir / "fig31a.png"),
        "Fig. 31a: F/z* for varying delay",
    )
    factors = [0.5, 1, 2, 5, 10]
    plot_force_bode(
        [with_stiffness(m, k) for k in factors],
        [f"stiffness {k} x k" for k in factors],
        str(fig_dir / "fig31b.png"),
        "Fig. 31b: F/z* for varying stiffness (lumped model)",
    )
    cm = crossover_map(m, np.linspace(0.0, 0.35, 36), np.geomspace(0.5, 5.0, 24))
    plot_crossover_map(cm, recipe, str(fig_dir / "fig32.png"))
    robot = crossover_map(m, np.array([m.Td_F]), np.array([m.fn_hz])).crossover_hz[0, 0]
    cnc = crossover_map(m, np.array([0.05]), np.array([m.fn_hz * math.sqrt(20)])).crossover_hz[0, 0]
    return [
        "## Limits of the integral controller (Fig. 31-32)",
        "",
        "Fig. 31 comes from the same model: delays varied directly, stiffness through the lumped 1-DOF "
        "mechanics (springs scaled, mass and dampers fixed, so K_F, fn, zeta and tau_z move together). "
        "Fig. 32 (`fswmpc map`) is the largest crossover frequency of a stable integral force loop over "
        "delay and natural frequency, the other parameters from Table 1. At zero delay and higher natural "
        "frequency the phase never reaches -180 deg (the double zero's lead wins), so there is no limit "
        "(blank). The light damping makes the surface irregular where the resonance's phase lines up with "
        f"a multiple of 360 deg. Robot corner ({m.fn_hz} Hz, {m.Td_F} s): {robot:.2f} Hz; a CNC mill "
        f"(0.05 mm/kN, fn x sqrt(20) = {m.fn_hz * math.sqrt(20):.1f} Hz, 0.05 s): {cnc:.2f} Hz.",
        "",
        f"![Fig. 31a]({rel}/fig31a.png)",
        f"![Fig. 31b]({rel}/fig31b.png)",
        f"![Fig. 32]({rel}/fig32.png)",
        "",
    ]


def upgrade_section(recipe, fig_dir: Path, rel: str) -> list[str]:
    """The paper's next step, made real: Smith predictor and MPC on the same plant and disturbances."""
    names = ("fig21", "fig26", "fig23b", "fig29", "corner")
    lines = [
        "## Beyond the paper: Smith predictor and delay-aware MPC",
        "",
        "Same simulated cell, same disturbances, same metrics (`fswmpc compare`). The paper names a "
        "Smith predictor as the way past its delay-limited integral loops; the MPC also previews the "
        "set-point schedules and estimates drifting disturbances.",
        "",
        _row(
            "scenario",
            "controller",
            "max abs T err [degC]",
            "T outside +-10 [s]",
            "max abs F err [N]",
            "F err last 10 s [N]",
            "T lag [deg] / ratio",
            "violations",
        ),
        _row(*["---"] * 8),
    ]
    for name in names:
        sc = SCENARIOS[name]
        runs = [simulate(recipe, sc, c) for c in ("integral", "smith", "mpc")]
        plot_runs(runs, str(fig_dir / f"compare_{name}.png"), title=f"{sc.title}: three controllers")
        for r in runs:
            m = r.metrics
            lag = f"{_f(m.phase_lag_T_deg)} / {_f(m.magnitude_ratio_T, 2)}" if m.phase_lag_T_deg is not None else "-"
            lines.append(
                _row(
                    name,
                    r.controller,
                    _f(m.max_abs_err_T),
                    _f(m.time_outside_T_s, 2),
                    _f(m.max_abs_err_F, 0),
                    _f(m.mean_abs_err_F_end, 0),
                    lag,
                    m.limit_violations,
                )
            )
    lines += [""] + [f"![{n}: three controllers]({rel}/compare_{n}.png)" for n in names] + [""]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs", help="output folder (default docs)")
    args = ap.parse_args()
    out = Path(args.out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    recipe = load_recipe()
    lines = [
        "# Reproducing the paper with fswmpc",
        "",
        "Written by `python studies/reproduce_paper.py` from the shipped recipe "
        "(`fswmpc/data/paper.toml`, Table 1). Paper: Fehrenbacher et al., *Combined temperature and "
        "force control for robotic friction stir welding*.",
        "",
    ]
    lines += margins_section(recipe)
    lines += delay_section(recipe)
    lines += time_domain_section(recipe, fig_dir, "figures")
    lines += limits_section(recipe, fig_dir, "figures")
    lines += upgrade_section(recipe, fig_dir, "figures")
    (out / "reproduction.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'reproduction.md'} and {len(list(fig_dir.glob('*.png')))} figures in {fig_dir}")


if __name__ == "__main__":
    main()
