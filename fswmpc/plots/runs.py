"""One or several simulated runs of one scenario: probe temperature, axial force, w* and z* commands.

A single run and a controller comparison look alike. For a single run the raw 333 Hz thermocouple
and 2500 Hz force samples (with the ripple at spindle frequency) are drawn faintly behind the
revolution averages, as the paper shows them, and the shoulder thermocouple beside the probe. A
loop that is open is labelled "no control" and gets no set-point line; legends sit in a band above
the curves, never over them.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import to_hex
from matplotlib.ticker import MaxNLocator

from fswmpc.plots.layout import legend_above_data, limit_lines, zoom
from fswmpc.plots.style import COLORS, CONTROLLER_NAMES, LOOP_NAMES, NO_CONTROL, SHOULDER_COLOR, pretty


def _run_colors(results: Sequence) -> list[str]:
    """Grey for a run without control, the controller's colour otherwise; a colour is never reused."""
    cycle = [to_hex(c) for c in plt.rcParams["axes.prop_cycle"].by_key()["color"]]
    spare = [c for c in cycle if c not in COLORS.values()]
    used: list[str] = []
    for res in results:
        c = COLORS["none"] if res.scenario.loops == "none" else COLORS.get(res.controller, "")
        if not c or (c in used and c != COLORS["none"]):
            c = next(x for x in spare if x not in used)
        used.append(c)
    return used


def _run_label(res, with_loops: bool) -> str:
    """A run's legend name: "no control" without loops, else its controller (and its loops if they differ)."""
    if res.scenario.loops == "none":
        return NO_CONTROL
    name = CONTROLLER_NAMES.get(res.controller, res.controller)
    return f"{name}, {LOOP_NAMES[res.scenario.loops]}" if with_loops else name


def _channel_label(res, closed: bool, quantity: str, single: bool, with_loops: bool) -> str:
    """Legend name of one run's temperature or force: "no control" where that loop is open in the run."""
    run = _run_label(res, with_loops)
    if closed or run == NO_CONTROL:
        return run
    return NO_CONTROL if single else f"{run}: no {quantity} control"


def _draw_runs(axes, results: Sequence, t: np.ndarray, raw: bool, single: bool) -> tuple[list, list]:
    """Each run's curves on the four panels; returns the raw samples, which the y-ranges must include."""
    axT, axF, axW, axZ = axes
    bands_T: list[np.ndarray] = []
    bands_F: list[np.ndarray] = []
    closed = [r for r in results if r.scenario.loops != "none"]
    with_loops = len({r.scenario.loops for r in closed}) > 1
    for res, c in zip(results, _run_colors(results), strict=True):
        tr = res.trace
        if raw:
            tt, probe, _, _ = res.cell.thermocouple_samples(0.0, t[-1])
            axT.plot(tt, probe, color=c, lw=0.25, alpha=0.3, label="probe, raw 333 Hz (ripple at spindle frequency)")
            tf, fr = res.cell.force_samples(0.0, t[-1])
            axF.plot(tf, fr / 1e3, color=c, lw=0.2, alpha=0.25, label="raw 2500 Hz (ripple at spindle frequency)")
            bands_T.append(probe)
            bands_F.append(fr / 1e3)
        avg = ", revolution average" if raw else ""
        lab_T = _channel_label(res, res.scenario.temperature_loop, "temperature", single, with_loops)
        lab_F = _channel_label(res, res.scenario.force_loop, "force", single, with_loops)
        axT.plot(t, tr["T_degC"], color=c, lw=1.4, label=f"probe, {lab_T}{avg}")
        if single and "T_shoulder_degC" in tr:
            axT.plot(t, tr["T_shoulder_degC"], color=SHOULDER_COLOR, lw=1.1, label=f"shoulder{avg}")
            bands_T.append(tr["T_shoulder_degC"])
        axF.plot(t, tr["F_N"] / 1e3, color=c, lw=1.4, label=f"{lab_F}{avg}")
        axW.step(t, tr["rpm_cmd"], where="post", color=c, lw=1.2, label=lab_T)
        axZ.step(t, tr["z_cmd_mm"], where="post", color=c, lw=1.2, label=lab_F)
    return bands_T, bands_F


def _draw_set_points(axT, axF, results: Sequence, t: np.ndarray, tolerance_degC: float | None) -> None:
    """Set-points and quality windows, only for a loop that some run closes."""
    tr0 = results[0].trace
    recipe = results[0].recipe
    tolerance_degC = recipe.weld.T_window_degC if tolerance_degC is None else tolerance_degC
    if any(r.scenario.temperature_loop for r in results):
        axT.plot(t, tr0["T_ref_degC"], "k--", lw=1.1, label="desired (probe)")
        if tolerance_degC:
            axT.fill_between(
                t,
                tr0["T_ref_degC"] - tolerance_degC,
                tr0["T_ref_degC"] + tolerance_degC,
                color="k",
                alpha=0.07,
                lw=0,
                label=f"quality window ±{tolerance_degC:g} °C",
            )
    if any(r.scenario.force_loop for r in results):
        axF.plot(t, tr0["F_ref_N"] / 1e3, "k--", lw=1.1, label="desired")
        w = recipe.weld.F_window_N
        axF.fill_between(
            t,
            (tr0["F_ref_N"] - w) / 1e3,
            (tr0["F_ref_N"] + w) / 1e3,
            color="k",
            alpha=0.07,
            lw=0,
            label=f"quality window ±{w:g} N",
        )


def _dress_axes(axes, t: np.ndarray, sc) -> None:
    """Ticks, settling window, events, grid and axis labels, shared by every figure of runs."""
    axT, axF, axW, axZ = axes
    for ax in axes:
        ax.yaxis.set_major_locator(MaxNLocator(nbins=8, steps=[1, 2, 2.5, 5, 10]))
        ax.axvspan(t[0], sc.settle_s, color="0.93", zorder=0)
        for te, text in sc.events:
            ax.axvline(te, color="0.3", lw=0.8, ls="-.")
            if ax is axT:
                ax.annotate(text, (te, 1.0), xycoords=("data", "axes fraction"), ha="center", va="bottom", fontsize=8)
        ax.grid(True, lw=0.4, alpha=0.5)
    axT.set_ylabel("Interface temperature [°C]")
    axF.set_ylabel("Axial force [kN]")
    axW.set_ylabel("Spindle speed\ncommand w* [rpm]")
    axZ.set_ylabel("Vertical tool position\ncommand z* [mm]")
    axZ.set_xlabel("Time [s]   (grey: settling window, not scored)")
    axZ.set_xlim(t[0], t[-1])


def _zoom_temperature(axT, results: Sequence, t: np.ndarray, bands_T: list, T_top_degC: float | None) -> None:
    """Fit the temperature axis to the data, capped at ``T_top_degC`` with each run leaving it marked."""
    series_T = [r.trace["T_degC"] for r in results] + [results[0].trace["T_ref_degC"]] + bands_T
    if T_top_degC is not None:
        series_T = [np.minimum(s, T_top_degC) for s in series_T]
    zoom(axT, series_T, 20.0)
    if T_top_degC is None:
        return
    axT.set_ylim(axT.get_ylim()[0], T_top_degC)
    for res, c in zip(results, _run_colors(results), strict=True):
        peak = float(np.nanmax(res.trace["T_degC"]))
        if peak > T_top_degC:
            k = int(np.nanargmax(res.trace["T_degC"] > T_top_degC))
            axT.annotate(
                f"off scale: peaks at {peak:.0f} °C",
                (t[k], T_top_degC),
                xytext=(6, -4),
                textcoords="offset points",
                ha="left",
                va="top",
                fontsize=8,
                color=c,
            )


def _mark_solidus(axT, material) -> None:
    """Mark the solidus where the temperature axis reaches it: above it the model does not hold."""
    solidus = material.solidus_degC
    if axT.get_ylim()[1] > solidus:
        axT.axhline(solidus, color="#d62728", lw=0.9, ls=":", label=f"{material.name} solidus {solidus:g} °C")
        ylim = axT.get_ylim()
        axT.axhspan(solidus, 10 * solidus, color="#d62728", alpha=0.05, lw=0, label="above solidus: outside the model")
        axT.set_ylim(*ylim)  # the band runs off the top; it must not widen the range


def _heading(title: str | None, sc, recipe, note: str | None) -> str:
    """The figure's title with its recipe, ``note`` under it, a new line at each " | "."""
    heading = pretty(title or sc.title) + f"  [recipe {Path(str(recipe.source)).name}]"
    if note:
        heading += "".join(
            "\n" + textwrap.fill(part, 120, break_on_hyphens=False) for part in pretty(note).split(" | ")
        )
    return heading


def plot_runs(
    results: Sequence,
    path: str,
    title: str | None = None,
    raw: bool | None = None,
    note: str | None = None,
    tolerance_degC: float | None = None,
    T_top_degC: float | None = None,
) -> dict[str, list[str]]:
    """Overlay ``results`` (SimResult of one scenario) in one figure written to ``path``.

    A run without control is labelled "no control" and drawn grey; where a run closes one loop
    only, its other output is labelled "no control" too (named by the run when several are drawn),
    and set-points are drawn only when some run closes that loop. For a single run the raw 333 Hz
    probe samples and the raw 2500 Hz force samples are drawn faintly behind the revolution averages
    (the y-range includes them, so the ripple band is readable), with the shoulder thermocouple beside
    the probe. Command panels fit their data, so a 1 mm move of z* is visible. Legends sit in a band
    above the curves. ``note`` (e.g. the model's numbers against the paper's) goes under the title,
    " | " starting a new line. The recipe's quality windows (``[weld]`` T_window_degC, F_window_N,
    the paper's +-10 degC; ``tolerance_degC`` overrides the first) are shaded around each set-point
    of a closed loop, and the heading names the recipe. ``T_top_degC`` caps the temperature axis (a
    run leaving it is marked with its peak), so a run far above the solidus does not flatten the
    others. Returns the legend labels per panel (``T``, ``F``, ``rpm``, ``z``).
    """
    if not results:
        raise ValueError("nothing to plot")
    sc = results[0].scenario
    recipe = results[0].recipe
    single = len(results) == 1
    raw = single if raw is None else raw
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 10.0), sharex=True, constrained_layout=True)
    axT, axF, axW, axZ = axes
    tr0 = results[0].trace
    t = tr0["t_s"]
    bands_T, bands_F = _draw_runs(axes, results, t, raw, single)
    _draw_set_points(axT, axF, results, t, tolerance_degC)
    _dress_axes(axes, t, sc)
    _zoom_temperature(axT, results, t, bands_T, T_top_degC)
    zoom(axF, [r.trace["F_N"] / 1e3 for r in results] + [tr0["F_ref_N"] / 1e3] + bands_F, 0.5)
    zoom(axW, [r.trace["rpm_cmd"] for r in results], 100.0)
    zoom(axZ, [r.trace["z_cmd_mm"] for r in results], 0.5)
    _mark_solidus(axT, recipe.material)
    fig.suptitle(_heading(title, sc, recipe, note), fontsize=9)
    fig.get_layout_engine().execute(fig)  # panel sizes, so the legends can be measured against them
    open_T = single and not sc.temperature_loop
    open_F = single and not sc.force_loop
    labels = {
        "T": legend_above_data(axT),
        "F": legend_above_data(axF),
        "rpm": legend_above_data(axW) if not single or open_T else [],
        "z": legend_above_data(axZ) if not single or open_F else [],
    }
    L = recipe.limits
    limit_lines(axW, L.rpm_min, L.rpm_max, "rpm")
    limit_lines(axZ, L.z_min_mm, L.z_max_mm, "mm")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return labels
