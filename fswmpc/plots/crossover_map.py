"""Fig. 32: the largest stable crossover of an integral force loop over delay and natural frequency."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.patches import Patch
from matplotlib.ticker import FormatStrFormatter


def plot_crossover_map(m, points: Sequence[tuple[str, float, float]], path: str) -> dict[str, tuple[float, float]]:
    """Fig. 32: the largest stable crossover [Hz] over delay (x) and natural frequency (y), as the paper.

    ``points`` are (label, delay s, fn Hz) of machines drawn on the map, annotated with their numbers.
    The colour scale spans the finite values; where an integral loop has no stability limit (phase
    never reaches -180 deg) the map is hatched. Returns the drawn markers as {label: (delay s, fn Hz)},
    read back from the figure.
    """
    fig, ax = plt.subplots(figsize=(7.0, 5.2), constrained_layout=True)
    D, Fn = np.meshgrid(m.delays_s, m.fn_hz, indexing="ij")
    finite = np.isfinite(m.crossover_hz)
    z = np.where(finite, m.crossover_hz, np.nan)
    lo, hi = float(np.nanmin(z)), float(np.nanmax(z))
    levels = np.geomspace(lo * 0.999, hi * 1.001, 25)
    cs = ax.contourf(D, Fn, z, levels=levels, cmap="viridis", norm=LogNorm(lo, hi))
    lines = ax.contour(D, Fn, z, levels=[0.3, 0.5, 1.0, 2.0, 5.0], colors="k", linewidths=0.5)
    ax.clabel(lines, fmt="%g Hz", fontsize=7)
    handles = []
    if not finite.all():
        ax.contourf(D, Fn, (~finite).astype(float), levels=[0.5, 1.5], colors="none", hatches=["//"])
        handles.append(Patch(facecolor="w", edgecolor="k", hatch="//", label="no stability limit"))
    ticks = [v for v in (0.2, 0.3, 0.5, 1, 2, 5, 10, 20) if lo <= v <= hi]
    fig.colorbar(cs, ax=ax, label="Maximum crossover frequency [Hz]", ticks=ticks, format="%g")
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
    ax.set_xlabel("Time delay [s]")
    ax.set_ylabel("Natural frequency [Hz]")
    drawn: dict[str, tuple[float, float]] = {}
    for label, d, fn in points:
        (line,) = ax.plot([d], [fn], "wo", mec="k", ms=7)
        x, y = line.get_data()
        drawn[label] = (float(x[0]), float(y[0]))
        right = d > 0.7 * float(np.max(m.delays_s))  # near the right edge the label goes to the left
        ax.annotate(
            f"{label}\n{d * 1e3:.0f} ms, {fn:.2f} Hz",
            (d, fn),
            textcoords="offset points",
            xytext=(-7, -7) if right else (7, 5),
            ha="right" if right else "left",
            va="top" if right else "bottom",
            color="w",
            fontsize=8,
            bbox={"fc": "0.2", "alpha": 0.6, "lw": 0},
        )
    if handles:
        ax.legend(handles=handles, loc="lower left", fontsize=8)
    ax.set_title("Fig. 32: largest stable crossover of an integral force loop (Table 1, exact delay)", fontsize=10)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return drawn
