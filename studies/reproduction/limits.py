"""Limits of the integral controller: Fig. 31 (delay, stiffness) and Fig. 32 (the crossover map)."""

from __future__ import annotations

from fswmpc.analysis import crossover_map, integral_limit_hz, machine_points, map_axes, max_stable_crossover
from fswmpc.models.mechanics import with_stiffness
from fswmpc.plots.bode import plot_force_bode
from fswmpc.plots.crossover_map import plot_crossover_map
from fswmpc.recipe import ModelParams, Recipe

from .common import ASSUMED, REPRODUCED, Figures, fmt, row

#: Fig. 32's machines as machine_points gives them: (label, Td_F s, fn Hz) of the robot, then of the CNC mill.
Machines = tuple[tuple[str, float, float], ...]


def limits_section(recipe: Recipe, figs: Figures) -> list[str]:
    """Fig. 31-32 redrawn, and the paper's reading of the map (stiffness limits the robot) put to the test."""
    m = recipe.model
    points = _draw_figures(recipe, figs)
    return [
        *_map_lines(m, points),
        *_machine_lines(m, points),
        figs.link("fig31a", "Fig. 31a"),
        figs.link("fig31b", "Fig. 31b"),
        figs.link("fig32", "Fig. 32"),
        "",
    ]


def _draw_figures(recipe: Recipe, figs: Figures) -> Machines:
    """Fig. 31a/b (delay, stiffness) and Fig. 32 (the crossover map); the machines the map marks."""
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
    points = machine_points(recipe)
    delays_s, fn_hz = map_axes(points)
    cm = crossover_map(m, delays_s, fn_hz)
    plot_crossover_map(cm, points, figs.path("fig32"), m.K_F, "paper.toml")
    return points


def _map_lines(m: ModelParams, points: Machines) -> list[str]:
    """What Fig. 31 varies and what Fig. 32 maps (and why not the loop's own crossover)."""
    (_, d_rob, fn_rob), (_, d_cnc, fn_cnc) = points
    kc_a, xo_a = max_stable_crossover(m.replace(Td_F=0.095))
    kc_b, xo_b = max_stable_crossover(m.replace(Td_F=0.100))
    return [
        "## Limits of the integral controller (Fig. 31-32)",
        "",
        f"Fig. 31 ({REPRODUCED} in shape) comes from the same model: delays varied directly, stiffness through "
        "the lumped 1-DOF mechanics (springs scaled, mass and dampers fixed, so K_F, fn, zeta and tau_z move "
        "together). Fig. 32 (`fswmpc map`) maps the stability limit of an integral force loop over delay and "
        "natural frequency, the other parameters (K_F, zeta = 0.2, tau_z) from Table 1, as a frequency: the "
        "critical gain times K_F / (2 pi), the crossover of the loop's integral asymptote Kc K_F / s at the "
        "limit (the paper's axis is 'maximum crossover frequency'). The loop's own lowest crossover at the "
        "critical gain is not mapped: it jumps where the resonance's hump crosses unity gain (at "
        f"fn {m.fn_hz:g} Hz from {xo_a:.3f} Hz at 0.095 s to {xo_b:.3f} Hz at 0.100 s of delay, while the "
        f"critical gain goes from {kc_a:.5f} to {kc_b:.5f} mm/(N s)), which would make the map ridged and leave "
        "isolated cells (a test checks that no cell of the mapped quantity differs from both neighbours by "
        "more than 30 % away from the no-limit edge). The default view is the paper's axes (0-0.25 s, "
        "1-4 Hz) widened to hold the robot's point. At (near) zero delay and higher fn the phase never "
        "reaches -180 deg (the double zero's lead wins), so there is no limit (hatched; the limit rises "
        "like 1/delay towards that edge). The machines on the map come from their recipes: the robot "
        f"(`paper.toml`: {fn_rob:g} Hz, {d_rob:g} s) and the CNC mill (`cnc_mill.toml`: {fn_cnc:g} Hz, the "
        f"paper's {d_cnc * 1e3:.0f} ms delay; its fn is {ASSUMED} from the 0.05 mm/kN compliance by the "
        "lumped mechanics). The paper's compliances are one spring's, 1/k: the robot's 1 mm/kN gives "
        "K_F = k/2 = 500 N/mm (2 mm/kN at the tool, two springs in series), the mill's 0.05 mm/kN "
        "K_F = 10000 N/mm (0.1 mm/kN at the tool).",
        "",
    ]


def _machine_lines(m: ModelParams, points: Machines) -> list[str]:
    """The robot and the mill on the map, crossed: which of stiffness and delay limits each."""
    (_, d_rob, fn_rob), (_, d_cnc, fn_cnc) = points

    def wc(fn: float, d: float, **kw) -> float:
        return integral_limit_hz(m.replace(fn_hz=fn, Td_F=d, **kw))

    def wc_lumped(fn: float, d: float) -> float:
        return integral_limit_hz(with_stiffness(m, (fn / m.fn_hz) ** 2).replace(Td_F=d))

    cases = [
        ("robot fn, robot delay", fn_rob, d_rob),
        ("robot fn, mill delay", fn_rob, d_cnc),
        ("mill fn, robot delay", fn_cnc, d_rob),
        ("mill fn, mill delay", fn_cnc, d_cnc),
    ]
    lines = [
        "The paper's reading of Fig. 32 -- stiffness limits the robot, delay limits a stiff machine -- tested "
        f"on the map (stability limit Kc_crit K_F / (2 pi) [Hz]; {REPRODUCED} from Table 1 at the listed fn "
        f"and delay, the mill's fn {ASSUMED}; the lumped-scaling and zeta 0.7 columns are what-ifs the paper "
        "does not give):",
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
        f"Stiffness limits the robot, as the paper says: at the robot's fn, cutting the delay from {d_rob:g} s "
        f"to {d_cnc:g} s raises the limit only from {wc(fn_rob, d_rob):.2f} to {wc(fn_rob, d_cnc):.2f} Hz, "
        f"while the mill's fn at the robot's delay gives {wc(fn_cnc, d_rob):.2f} Hz. (The loop's own lowest "
        f"crossover at the critical gain reads {max_stable_crossover(m.replace(fn_hz=fn_rob, Td_F=d_cnc))[1]:.2f} Hz "
        "in the 'robot fn, mill delay' case: the hump's crossing, not a faster loop.) On the stiff machine "
        "the map agrees with the paper only with the lumped scaling: "
        f"there the mill's zeta is {with_stiffness(m, (fn_cnc / fn_rob) ** 2).zeta:.3f} and its zero "
        f"tau_z/20, and the delay dominates ({wc_lumped(fn_cnc, d_cnc):.2f} Hz at {d_cnc:g} s against "
        f"{wc_lumped(fn_cnc, d_rob):.2f} Hz at {d_rob:g} s), as it does with a well-damped resonance "
        f"(zeta 0.7: {wc(fn_cnc, d_cnc, zeta=0.7):.2f} against {wc(fn_cnc, d_rob, zeta=0.7):.2f} Hz). With "
        f"Table 1's zeta = {m.zeta:g} and tau_z kept at the mill's fn it does not: the map allows "
        f"{wc(fn_cnc, d_cnc):.2f} Hz at {d_cnc:g} s but {wc(fn_cnc, d_rob):.2f} Hz at {d_rob:g} s, more delay "
        "allowing a faster loop, because with the short delay the -180 deg crossing falls onto the resonance "
        "peak, where |F/z*| is about 1/(2 zeta) times K_F, and with 0.3 s it moves below the resonance.",
        "",
    ]
    return lines
