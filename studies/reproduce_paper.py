"""Reproduce the paper's numbers with fswmpc and write docs/reproduction.md with its figures.

Run:  python studies/reproduce_paper.py [--out docs]
Every number is computed from the shipped recipes (fswmpc/data/paper.toml, cnc_mill.toml);
nothing is copied in. The parts live in studies/reproduction/.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from reproduction.calibration import calibration_section
from reproduction.common import ASSUMED, CALIBRATED, REPRODUCED, Figures
from reproduction.frequency import cnc_section, margins_section
from reproduction.limits import limits_section
from reproduction.time_domain import time_domain_section
from reproduction.upgrade import upgrade_section

from fswmpc.recipe import load_recipe
from fswmpc.recipe.delays import delay_budget


def delay_section(recipe) -> list[str]:
    from reproduction.common import row

    lines = [
        "## The cell's delay budget",
        "",
        row("loop", "Td (Table 1)", "link", "robot wait", "filter", "process transport"),
        row("---", "---", "---", "---", "---", "---"),
    ]
    for loop in ("T", "F"):
        b = delay_budget(recipe, loop)
        lines.append(
            row(
                loop,
                f"{b.total_s:.3f} s",
                f"{b.link_s:.3f}",
                f"{b.robot_wait_s:.3f}",
                f"{b.filter_s:.3f}",
                f"{b.transport_s:.3f}",
            )
        )
    return lines + [
        "",
        f"Table 1's delays are read as the whole cell's ({ASSUMED}: the paper identified them from command to "
        "measured signal), so the simulated process delay is what is left after the serial "
        f"link ({recipe.cell.link_latency_s * 1e3:g} ms, {ASSUMED}), the robot's mean wait for its "
        f"{recipe.cell.robot_rate_hz:g} Hz tick and the half revolution of the "
        "revolution-average filter; a test measures the command-to-measurement delay of the simulated cell and "
        "finds Td.",
        "",
        cross_path_note(recipe),
        "",
    ]


def cross_path_note(recipe) -> str:
    """The z* -> temperature path: the cell's sum against eqs. (7)-(8)'s Td_F + Td_T."""
    bT, bF = delay_budget(recipe, "T"), delay_budget(recipe, "F")
    to_force = bF.link_s + bF.robot_wait_s + bF.transport_s  # z* sent -> the process force
    cross = to_force + bT.transport_s + bT.filter_s  # -> heat input -> the measured temperature
    eq = recipe.model.Td_F + recipe.model.Td_T
    return (
        f"The cross path z* -> temperature is shorter in the simulated cell than in the equations: "
        f"{cross:.3f} s (link {bF.link_s:.3f} + robot wait {bF.robot_wait_s:.3f} + force transport "
        f"{bF.transport_s:.3f} to the process force, then temperature transport {bT.transport_s:.3f} + filter "
        f"{bT.filter_s:.3f}), because the heat input follows the process force, not the measured one (the "
        "force filter is not on this path), and the temperature loop's link and robot tick act on w* only. "
        f"Equations (7)-(8), the controllers' models and the linear analysis chain the two whole-cell delays, "
        f"Td_F + Td_T = {eq:.3f} s: on this path the models are {eq - cross:.3f} s late. Kept as a known "
        "model error (the paper's equations are what the controllers are built on)."
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs", help="output folder (default docs)")
    args = ap.parse_args()
    start = time.perf_counter()
    out = Path(args.out)
    figs = Figures(out)
    recipe = load_recipe()
    time_lines, fig29_sweep = time_domain_section(recipe, figs)
    lines = [
        "# Reproducing the paper with fswmpc",
        "",
        "Written by `python studies/reproduce_paper.py` from the shipped recipes (`fswmpc/data/paper.toml`, "
        "Table 1; `fswmpc/data/cnc_mill.toml`, section 5.2's mill). Paper: Fehrenbacher et al., *Combined "
        "temperature and force control for robotic friction stir welding*.",
        "",
        f"Every number is tagged: **{REPRODUCED}** -- derived from Table 1 and the paper's gains and inputs, "
        f"then compared with the paper; **{CALIBRATED}** -- follows from a free input that was chosen so that a "
        f"paper's figure comes out (the input and its target are named); **{ASSUMED}** -- an input the paper "
        "does not give. Inputs the paper prints (ripple amplitudes, ramps, set-points) are marked 'from the "
        "paper' and are never results. The last section lists every calibrated and assumed input and how the "
        "results move with it.",
        "",
        *margins_section(recipe, figs),
        *cnc_section(),
        *delay_section(recipe),
        *time_lines,
        *limits_section(recipe, figs),
        *calibration_section(recipe, fig29_sweep),
        *upgrade_section(recipe, figs),
    ]
    (out / "reproduction.md").write_text("\n".join(lines) + "\n")
    # figures an earlier run of this study wrote and this one did not (other studies' figures share the
    # folder: studies/learning.py writes learning_*.png)
    for old in figs.dir.glob("*.png"):
        if old.name not in figs.written and not old.name.startswith("learning_"):
            old.unlink()
    n = len(figs.written)
    print(f"wrote {out / 'reproduction.md'} and {n} figures in {figs.dir} in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
