"""Fig. 32: the stability limit of an integral force loop over delay and natural frequency."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.patches import Patch
from matplotlib.ticker import FormatStrFormatter


def _at(m, d: float, fn: float) -> float:
    """The map's value at (d, fn), bilinear in (delay, log fn)."""
    from scipy.interpolate import RegularGridInterpolator

    z = np.where(np.isfinite(m.limit_hz), m.limit_hz, np.nan)
    f = RegularGridInterpolator((m.delays_s, np.log(m.fn_hz)), z, bounds_error=False)
    return float(f([[d, np.log(fn)]])[0])


def plot_crossover_map(
    m, points: Sequence[tuple[str, float, float]], path: str, recipe_K_F: float = 500.0, recipe_name: str = ""
) -> dict[str, tuple[float, float]]:
    """Fig. 32 over delay (x) and natural frequency (y), as the paper: the integral loop's stability
    limit Kc_crit K_F / (2 pi) [Hz] (``m.limit_hz``), the crossover of its integral asymptote at the
    critical gain (see :class:`fswmpc.analysis.CrossoverMap` for why not the loop's own crossover).

    ``points`` are (label, delay s, fn Hz) of machines drawn on the map, annotated with their numbers.
    The colour scale spans the finite values up to 2 Hz (above: the top colour; the limit rises
    like 1/delay towards the no-limit edge and would leave the rest of the map one colour); where
    an integral loop has no stability limit (phase never reaches -180 deg) the map is hatched.
    Returns the drawn markers as {label: (delay s, fn Hz)},
    read back from the figure.
    """
    where = f" on {recipe_name}" if recipe_name else ""
    fig, ax = plt.subplots(figsize=(7.0, 5.2), constrained_layout=True)
    D, Fn = np.meshgrid(m.delays_s, m.fn_hz, indexing="ij")
    finite = np.isfinite(m.limit_hz)
    z = np.where(finite, m.limit_hz, np.nan)
    lo, top = float(np.nanmin(z)), float(np.nanmax(z))
    hi = max(min(top, 2.0), 1.5 * lo)
    levels = np.geomspace(lo * 0.999, hi * 1.001, 25)
    cs = ax.contourf(
        D,
        Fn,
        np.minimum(z, hi),
        levels=levels,
        cmap="viridis",
        norm=LogNorm(lo, hi),
        extend="max" if top > hi else "neither",
    )
    lines = ax.contour(D, Fn, z, levels=[0.25, 0.3, 0.4, 0.5, 0.7, 1.0, 2.0, 5.0], colors="k", linewidths=0.5)
    ax.clabel(lines, fmt="%g Hz", fontsize=7)
    handles = []
    if not finite.all():
        ax.contourf(D, Fn, (~finite).astype(float), levels=[0.5, 1.5], colors="none", hatches=["//"])
        handles.append(Patch(facecolor="w", edgecolor="k", hatch="//", label="no stability limit"))
    ticks = [v for v in (0.2, 0.25, 0.3, 0.4, 0.5, 0.7, 1, 2) if lo <= v <= hi]
    fig.colorbar(cs, ax=ax, label=r"Stability limit $K_{c,crit} K_F / 2\pi$ [Hz]", ticks=ticks, format="%g")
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
        low = fn < float(np.exp(np.log(m.fn_hz[0]) + 0.2 * np.log(m.fn_hz[-1] / m.fn_hz[0])))  # and above
        ax.annotate(
            f"{label}\n{d * 1e3:.0f} ms, {fn:.2f} Hz: {_at(m, d, fn):.2f} Hz",
            (d, fn),
            textcoords="offset points",
            xytext=(-7 if right else 7, 6 if low or not right else -7),
            ha="right" if right else "left",
            va="bottom" if low or not right else "top",
            color="w",
            fontsize=8,
            bbox={"fc": "0.2", "alpha": 0.6, "lw": 0},
        )
    if handles:
        ax.legend(handles=handles, loc="lower left", fontsize=8)
    ax.set_title(
        "Fig. 32: stability limit of an integral force loop, as the crossover of Kc K_F / s\n"
        f"(K_F {recipe_K_F:g} N/mm, zeta and tau_z of the recipe, exact delay){where}",
        fontsize=10,
    )
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return drawn
