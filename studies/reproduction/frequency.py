"""Frequency domain: the paper's margins (Figs. 12-18), the force gain margin, Fig. 26's lags, section 5.2."""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import fsolve

from fswmpc.analysis import (
    Tracking,
    analyze_loop,
    analyze_paper_controller,
    closed_loop_response,
    combined_response,
    integral_loops,
    solve_for,
)
from fswmpc.loop import simulate
from fswmpc.plots.bode import plot_closed_loop_bode, plot_loop_bode, plot_process_bode
from fswmpc.recipe import Recipe, load_recipe
from fswmpc.scenarios import SCENARIOS

from .common import ASSUMED, REPRODUCED, Figures, cnc_recipe, fmt, row


def margins_section(recipe: Recipe, figs: Figures) -> list[str]:
    res = analyze_paper_controller(recipe)
    T, F = res["temperature"], res["force"]
    loops = integral_loops(recipe.model, recipe.controller("integral"))
    plot_process_bode(recipe.model, figs.path("fig12"))
    plot_loop_bode(
        loops["temperature"],
        T,
        figs.path("fig14"),
        "Fig. 14: compensated open loop of the temperature control, T/E_T = Kc_T/s × eq. (7)",
        "°C/°C",
        13,
        70,
    )
    plot_loop_bode(
        loops["force"],
        F,
        figs.path("fig17"),
        "Fig. 17: compensated open loop of the force control, F/E_F = Kc_F/s × eq. (8)",
        "N/N",
        7,
        84,
    )
    plot_closed_loop_bode(
        loops["temperature"],
        T,
        figs.path("fig15"),
        "Fig. 15: closed loop of the temperature control, T/T*",
        "°C/°C",
        0.2,
        [(0.2, "Fig. 21", 0.74, 83.0), (0.1, "Fig. 26", None, 44.0)],
    )
    plot_closed_loop_bode(
        loops["force"],
        F,
        figs.path("fig18"),
        "Fig. 18: closed loop of the force control, F/F*",
        "N/N",
        0.1,
        [(0.1, "Fig. 26", None, 53.0)],
    )
    lines = [
        "## Frequency domain: the paper's controller (exact delays)",
        "",
        "`fswmpc analyze` on the shipped recipe; delays as exp(-j w Td), no Pade stand-in (the tests "
        "cross-check against python-control on a 12th-order Pade model). Every value below is "
        f"**{REPRODUCED}**: computed from Table 1 and the paper's gains, nothing fitted.",
        "",
        row("loop", "quantity", "paper", "fswmpc", "tag"),
        row("---", "---", "---", "---", "---"),
        row("temperature", "gain margin [dB]", "13", fmt(T.gain_margin_db, 2), REPRODUCED),
        row("temperature", "phase margin [deg]", "70", fmt(T.phase_margin_deg, 2), REPRODUCED),
        row("temperature", "closed-loop bandwidth [Hz]", "~0.2", fmt(T.bandwidth_hz, 3), REPRODUCED),
        row("force", "gain margin [dB]", "7", fmt(F.gain_margin_db, 2), f"{REPRODUCED} (differs)"),
        row("force", "phase margin [deg]", "84", fmt(F.phase_margin_deg, 2), REPRODUCED),
        row("force", "closed-loop bandwidth [Hz]", "~0.1", fmt(F.bandwidth_hz, 3), REPRODUCED),
        "",
        figs.link("fig12", "Fig. 12: open-loop process model"),
        figs.link("fig14", "Fig. 14: temperature open loop with margins"),
        figs.link("fig15", "Fig. 15: temperature closed loop"),
        figs.link("fig17", "Fig. 17: force open loop with margins"),
        figs.link("fig18", "Fig. 18: force closed loop"),
        "",
    ]
    return lines + gain_margin_candidates(recipe, F.gain_margin_db)


def gain_margin_candidates(recipe: Recipe, gm_db: float) -> list[str]:
    """Single-parameter changes of Table 1 (or of Kc_F) that would give the paper's 7 dB, solved exactly."""
    m, g = recipe.model, recipe.controller("integral")

    def gm(model=m, gains=g) -> float:
        return analyze_loop(integral_loops(model, gains)["force"]).gain_margin_db

    cands = [
        ("zeta", m.zeta, solve_for(lambda v: gm(m.replace(zeta=v)), 7.0, 0.02, m.zeta), ""),
        ("fn_hz [Hz]", m.fn_hz, solve_for(lambda v: gm(m.replace(fn_hz=v)), 7.0, 0.3, m.fn_hz), "observed 0.6-0.8 Hz"),
        ("tau_z [s]", m.tau_z, solve_for(lambda v: gm(m.replace(tau_z=v)), 7.0, m.tau_z, 0.5), ""),
        ("K_F [N/mm]", m.K_F, solve_for(lambda v: gm(m.replace(K_F=v)), 7.0, m.K_F, 5 * m.K_F), ""),
        (
            "Kc_F [mm/(N s)]",
            g.Kc_F,
            solve_for(lambda v: gm(gains=dataclasses.replace(g, Kc_F=v)), 7.0, g.Kc_F, 5 * g.Kc_F),
            "the paper states 0.001",
        ),
    ]
    td = [(d, gm(m.replace(Td_F=d))) for d in (0.3, 0.35, 0.4, 0.5)]
    lines = [
        f"The force gain margin from Table 1 is {gm_db:.2f} dB: **the paper's 7 dB does not follow from "
        "Table 1 and the stated Kc_F = 0.001 mm/(N s).** Each of the following single changes would give "
        "exactly 7 dB (solved, exact delays); they are candidates, none is known to be what the paper used:",
        "",
        row("parameter", "Table 1", "value for 7 dB", "note"),
        row("---", "---", "---", "---"),
    ]
    for name, now, val, note in cands:
        lines.append(row(name, f"{now:g}", "not reachable" if val is None else f"{val:.4g}", note))
    lines += [
        "",
        "Extra force delay is not a candidate: the phase crossover sits on the flank of the lightly damped "
        "resonance, where more delay moves it to lower gain (GM "
        + ", ".join(f"{v:.2f} dB at Td_F = {d:g} s" for d, v in td)
        + "). The robot's 10 Hz update and the 20 Hz hold therefore do not explain the paper's figure either.",
        "",
    ]
    return lines


def fig26_section(recipe: Recipe, sim_lag_T: float, sim_lag_F: float) -> list[str]:
    """Fig. 26's lags from the combined 2x2 closed loop at 0.1 Hz, with and without the force sinusoid."""
    m, g = recipe.model, recipe.controller("integral")
    H = combined_response(m, g, 0.1)
    T_amp, F_amp = 15.0, 500.0
    both = Tracking.of((H[0, 0] * T_amp + H[0, 1] * F_amp * 1j) / T_amp)  # F* leads T* by 90 deg
    alone = Tracking.of(H[0, 0])
    F_lag = Tracking.of(H[1, 1])
    td53 = solve_for(lambda d: _force_lag(recipe, Td_F=d), 53.0, 0.05, m.Td_F)
    kc53 = solve_for(lambda k: _force_lag(recipe, Kc_F=k), 53.0, g.Kc_F, 3 * g.Kc_F)
    coupling = abs(H[0, 1]) * F_amp
    return [
        f"* Fig. 26 (**{REPRODUCED}**): the linear 2x2 closed loop (eq. 7-8 with the static decoupling, exact "
        f"delays) at 0.1 Hz gives a temperature lag of {alone.lag_deg:.1f} deg with the temperature sinusoid alone "
        f"(the paper's simulation: 44 deg) and {both.lag_deg:.1f} deg with the 500 N force sinusoid 90 deg ahead "
        f"(simulated cell: {sim_lag_T:.1f} deg). The difference is the coupling the static decoupling leaves: "
        f"Khat_W z* acts at once while Kp_W F follows z* through eq. (8)'s dynamics and 0.3 s delay, so the "
        f"force sinusoid leaves a {coupling:.2f} degC residual in T, in quadrature with T*, which shifts the "
        f"fitted lag by {alone.lag_deg - both.lag_deg:.1f} deg. The paper's 44 deg is the single-loop value "
        "(Fig. 15).",
        f"* Fig. 26's force lag: Table 1 gives {F_lag.lag_deg:.1f} deg (simulated cell {sim_lag_F:.1f} deg), not "
        "the paper's 53 deg (Fig. 18). With Kp_Z = 0 the temperature loop does not reach the force, so this is "
        "the single force loop. Candidates for 53 deg: Td_F = "
        + (f"{td53:.3f} s" if td53 else "none")
        + " alone, or Kc_F = "
        + (f"{kc53:.5f} mm/(N s)" if kc53 else "none")
        + " alone; neither is what Table 1 states.",
    ]


def _force_lag(recipe: Recipe, Kc_F: float | None = None, **model_changes: float) -> float:
    g = recipe.controller("integral")
    g = g if Kc_F is None else dataclasses.replace(g, Kc_F=Kc_F)
    L = integral_loops(recipe.model.replace(**model_changes), g)["force"]
    return Tracking.of(closed_loop_response(L, 0.1)[0]).lag_deg


def cnc_section() -> list[str]:
    """Section 5.2: the Fig. 21 command on the CNC mill (85 ms), model against the paper's ~40 deg / ~1.3."""
    cnc = cnc_recipe()
    m, g = cnc.model, cnc.controller("integral")

    def track(Kc_T: float, tau_T: float) -> Tracking:
        L = integral_loops(m.replace(tau_T=tau_T), dataclasses.replace(g, Kc_T=Kc_T))["temperature"]
        return Tracking.of(closed_loop_response(L, 0.2)[0])

    model = track(g.Kc_T, m.tau_T)
    sim = simulate(cnc, SCENARIOS["fig21"], "integral").metrics
    k40 = solve_for(lambda k: track(k, m.tau_T).lag_deg, 40.0, g.Kc_T, 10 * g.Kc_T)
    t40 = track(k40, m.tau_T) if k40 else None
    mill = analyze_loop(integral_loops(m, g)["temperature"])
    gm0 = mill.gain_margin_db
    robot_recipe = load_recipe()
    robot = Tracking.of(closed_loop_response(integral_loops(robot_recipe.model, g)["temperature"], 0.2)[0])
    k_crit = g.Kc_T * 10 ** (gm0 / 20)  # the integral gain at the stability limit
    sup = max(track(k, m.tau_T).ratio for k in np.geomspace(g.Kc_T, 0.99 * k_crit, 80))
    K, tau = fsolve(lambda x: [track(*x).lag_deg - 40.0, track(*x).ratio - 1.3], [60.0, 0.5])
    fit = track(K, tau)
    mill_tag = f"{REPRODUCED} from {ASSUMED} inputs (differs)"
    gm_fit = analyze_loop(integral_loops(m.replace(tau_T=tau), dataclasses.replace(g, Kc_T=K))["temperature"])
    return [
        "## Section 5.2: the temperature loop on a CNC mill",
        "",
        f"The paper reports the Fig. 21 command (10 degC at 0.2 Hz) on its CNC mill, delay 85 ms: phase lag "
        f"about 40 deg, magnitude ratio about 1.3. `fswmpc/data/cnc_mill.toml` carries the mill (Td_T = "
        f"{m.Td_T:g} s from the paper; every other temperature number {ASSUMED} as the robot's, Kc_T = "
        f"{g.Kc_T:g} rpm/(degC s)).",
        "",
        row("quantity", "paper (CNC mill)", "model, exact", "simulated cell", "tag"),
        row("---", "---", "---", "---", "---"),
        row("phase lag at 0.2 Hz [deg]", "~40", fmt(model.lag_deg), fmt(sim.phase_lag_T_deg), mill_tag),
        row("magnitude ratio", "~1.3", fmt(model.ratio, 2), fmt(sim.magnitude_ratio_T, 2), mill_tag),
        "",
        "With Table 1's thermal model and the paper's gain, cutting the delay to 85 ms does not give the "
        f"mill's numbers. The loop gain Kc_T Kp_T = {g.Kc_T * m.Kp_T:g} 1/s puts the crossover near "
        f"{mill.crossover_hz:.2f} Hz, below the 0.2 Hz command, whatever the delay; on the robot the "
        f"{robot_recipe.model.Td_T:g} s delay lifts the closed loop's magnitude near 0.2 Hz, which is why the "
        f"robot's ratio ({robot.ratio:.2f}) is higher than the mill's (GM {gm0:.0f} dB, no peak). The "
        "paper's mill figures need another thermal model or gain, which it does not give (its ref. [4]). "
        f"Raising Kc_T alone reaches a 40 deg lag at Kc_T = {fmt(k40, 0)} rpm/(degC s), with ratio "
        f"{fmt(t40.ratio if t40 else None, 2)}; no stable Kc_T (up to {k_crit:.0f}) gives a ratio above "
        f"{sup:.2f}, because a "
        "first-order lag with 85 ms of delay peaks only near its (much higher) crossover. Both numbers are "
        f"met by Kc_T = {K:.0f} rpm/(degC s) with a slower thermal pole tau_T = {tau:.2f} s ({fit.lag_deg:.1f} deg, "
        f"{fit.ratio:.2f}, GM {gm_fit.gain_margin_db:.1f} dB): a candidate, not a finding.",
        "",
    ]
