"""The figure of a robustness sweep: error distributions per scenario and controller."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fswmpc.robustness.summary import ControllerSummary
from fswmpc.robustness.sweep import SweepResult

COLOURS = {"integral": "tab:blue", "smith": "tab:orange", "mpc": "tab:green", "mpc_robust": "tab:purple"}


def plot_sweep(result: SweepResult, summaries: list[ControllerSummary], path: str | Path) -> None:
    """Box plots of the largest temperature and force errors of every run (draws x scenarios),
    grouped by scenario, one colour per controller, the quality windows dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = result.spec
    weld = spec.recipe().weld
    scenarios = list(spec.scenarios)
    names = list(spec.controllers)
    fig, axes = plt.subplots(2, 1, figsize=(max(7.0, 1.1 * len(scenarios) + 2), 6.5), sharex=True)
    width = 0.8 / len(names)
    panels = (
        ("peak_T_degC", "peak |T - T*| [degC]", weld.T_window_degC),
        ("peak_F_N", "peak |F - F*| [N]", weld.F_window_N),
    )
    for ax, (metric, label, window) in zip(axes, panels, strict=True):
        for j, name in enumerate(names):
            data = [
                [
                    getattr(r, metric)
                    for r in result.runs
                    if r.controller == name and r.scenario == sc and not r.error and getattr(r, metric) > 0
                ]  # 0: that loop is open in the scenario
                for sc in scenarios
            ]
            pos = np.arange(len(scenarios)) + (j - (len(names) - 1) / 2) * width
            colour = COLOURS.get(name, f"C{j}")
            ax.boxplot(
                [d if d else [np.nan] for d in data],
                positions=pos,
                widths=0.9 * width,
                whis=(0, 100),
                patch_artist=True,
                boxprops={"facecolor": colour, "alpha": 0.45, "edgecolor": colour},
                medianprops={"color": "black"},
                whiskerprops={"color": colour},
                capprops={"color": colour},
            )
        ax.axhline(window, color="grey", ls="--", lw=1)
        ax.text(len(scenarios) - 0.5, window, f" window {window:g}", va="bottom", ha="right", color="grey", fontsize=8)
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.grid(True, axis="y", alpha=0.3, which="both")
    axes[-1].set_xticks(np.arange(len(scenarios)), scenarios)
    axes[-1].set_xlabel(
        "scenario (boxes: quartiles, whiskers: best and worst draw; peaks after settling, not counting "
        f"{weld.window_grace_s:g} s after a set-point step)"
    )
    handles = [
        plt.Rectangle((0, 0), 1, 1, color=COLOURS.get(s.controller, f"C{j}"), alpha=0.45)
        for j, s in enumerate(summaries)
    ]
    labels = [
        f"{s.controller}: weld verdict ok {100 * s.ok:.0f} %, linear stable {100 * s.linear_stable:.0f} %, "
        f"inside windows {100 * s.inside:.0f} %, "
        f"no violation {100 * s.violation_free:.0f} %"
        for s in summaries
    ]
    axes[0].legend(handles, labels, fontsize=8, loc="upper left")
    fig.suptitle(
        f"Robustness of {Path(spec.source).stem}: {len(result.draws)} plants drawn from [uncertainty] "
        f"(seed {spec.seed}); controllers keep [model]",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
