"""Limits of the integral controller: Fig. 31 (delay, stiffness) and Fig. 32 (the crossover map)."""

from __future__ import annotations

import numpy as np

from fswmpc.analysis import crossover_map, machine_points, max_stable_crossover
from fswmpc.models.mechanics import with_stiffness
from fswmpc.plots.bode import plot_force_bode
from fswmpc.plots.crossover_map import plot_crossover_map
from fswmpc.recipe import Recipe

from .common import ASSUMED, REPRODUCED, Figures, fmt, row

MAP_DELAYS_S = np.linspace(0.0, 0.35, 36)
MAP_FN_HZ = np.geomspace(0.5, 5.0, 24)


def limits_section(recipe: Recipe, figs: Figures) -> list[str]:
    m = recipe.model
    delays = [0.0, 0.0833, 0.1667, 0.25, 0.333]
    plot_force_bode(
        [m.replace(Td_F=d) for d in delays],
        [f"Td_F = {d:.3f} s" for d in delays],
        figs.path("fig31a"),
        "Fig. 31a: F/z* for varying delay (the magnitude is the same for every delay)",
    )
    factors = [0.5, 1, 2, 5, 10]
    stiff = [with_stiffness(m, k) for k in factors]
    plot_force_bode(
        stiff,
        [
            f"{k:g} k: K_F {v.K_F:.0f} N/mm, fn {v.fn_hz:.2f} Hz, zeta {v.zeta:.3f}"
            for k, v in zip(factors, stiff, strict=True)
        ],
        figs.path("fig31b"),
        "Fig. 31b: F/z* for varying stiffness k (lumped 1-DOF model, mass and dampers fixed)",
        legend_loc="upper right",
    )
    cm = crossover_map(m, MAP_DELAYS_S, MAP_FN_HZ)
    points = machine_points(recipe)
    plot_crossover_map(cm, points, figs.path("fig32"))
    (_, d_rob, fn_rob), (_, d_cnc, fn_cnc) = points

    def wc(fn: float, d: float, **kw) -> float:
        return max_stable_crossover(m.replace(fn_hz=fn, Td_F=d, **kw))[1]

    def wc_lumped(fn: float, d: float) -> float:
        return max_stable_crossover(with_stiffness(m, (fn / m.fn_hz) ** 2).replace(Td_F=d))[1]

    cases = [
        ("robot fn, robot delay", fn_rob, d_rob),
        ("robot fn, mill delay", fn_rob, d_cnc),
        ("mill fn, robot delay", fn_cnc, d_rob),
        ("mill fn, mill delay", fn_cnc, d_cnc),
    ]
    lines = [
        "## Limits of the integral controller (Fig. 31-32)",
        "",
        f"Fig. 31 ({REPRODUCED} in shape) comes from the same model: delays varied directly, stiffness through "
        "the lumped 1-DOF mechanics (springs scaled, mass and dampers fixed, so K_F, fn, zeta and tau_z move "
        "together). Fig. 32 (`fswmpc map`) is the largest crossover frequency of a stable integral force loop "
        "over delay and natural frequency, the other parameters (K_F, zeta = 0.2, tau_z) from Table 1. At "
        "(near) zero delay and higher fn the phase never reaches -180 deg (the double zero's lead wins), so "
        "there is no limit (hatched). The machines on the map come from their recipes: the robot "
        f"(`paper.toml`: {fn_rob:g} Hz, {d_rob:g} s) and the CNC mill (`cnc_mill.toml`: {fn_cnc:g} Hz, the "
        f"paper's {d_cnc * 1e3:.0f} ms delay; its fn is {ASSUMED} from the 0.05 mm/kN compliance by the "
        "lumped mechanics). The paper's compliances are one spring's, 1/k: the robot's 1 mm/kN gives "
        "K_F = k/2 = 500 N/mm (2 mm/kN at the tool, two springs in series), the mill's 0.05 mm/kN "
        "K_F = 10000 N/mm (0.1 mm/kN at the tool).",
        "",
        "The paper's reading of Fig. 32 -- stiffness limits the robot, delay limits a stiff machine -- tested "
        f"on the map (largest stable crossover [Hz]; {REPRODUCED} from Table 1 at the listed fn and delay, the "
        f"mill's fn {ASSUMED}; the lumped-scaling and zeta 0.7 columns are what-ifs the paper does not give):",
        "",
        row("case", "fn [Hz]", "delay [s]", "Table 1 (zeta 0.2)", "lumped scaling (zeta, tau_z with k)", "zeta 0.7"),
        row(*["---"] * 6),
    ]
    for label, fn, d in cases:
        lines.append(
            row(
                label, f"{fn:.2f}", f"{d:.3f}", fmt(wc(fn, d), 2), fmt(wc_lumped(fn, d), 2), fmt(wc(fn, d, zeta=0.7), 2)
            )
        )
    lines += [
        "",
        f"At the robot's fn the map agrees with the paper in direction: the mill's stiffness at the robot's delay "
        f"gives {wc(fn_cnc, d_rob):.2f} Hz against {wc(fn_rob, d_rob):.2f} Hz. At the mill's fn it does not: "
        f"the map allows {wc(fn_cnc, d_cnc):.2f} Hz at {d_cnc:g} s but {wc(fn_cnc, d_rob):.2f} Hz at {d_rob:g} s, "
        f"more delay allowing a faster loop. The reason is the lightly damped resonance (zeta = {m.zeta:g}, and "
        f"{with_stiffness(m, (fn_cnc / fn_rob) ** 2).zeta:.3f} with the lumped scaling): the stability limit is "
        "set where the phase crosses -180 deg, and "
        f"with {d_cnc:g} s of delay that crossing falls onto the resonance peak at fn, where |F/z*| is about "
        "1/(2 zeta) times higher, so the integral gain must stay low; with 0.3 s the crossing moves below the "
        "resonance, where the plant's gain is near K_F. The map is therefore ridged wherever the resonance's "
        "phase lines up with a multiple of 360 deg. With a well-damped resonance (zeta 0.7, last column) "
        "the map is monotone and behaves as the paper describes (delay dominates on the stiff machine). The "
        "paper's smooth Fig. 32 is consistent with a better-damped stiff machine than Table 1's zeta implies; "
        "it does not follow from Table 1 with zeta = 0.2.",
        "",
        figs.link("fig31a", "Fig. 31a"),
        figs.link("fig31b", "Fig. 31b"),
        figs.link("fig32", "Fig. 32"),
        "",
    ]
    return lines
