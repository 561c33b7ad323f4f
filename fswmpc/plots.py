"""Figures in the paper's style: measured vs desired, the two commands, Bode plots and the Fig. 32 map.

One function draws one or several simulated runs of the same scenario into a
four-panel figure (probe temperature, axial force, spindle speed command w*,
z* command), so a single run and a controller comparison look alike. For a
single run the raw 333 Hz thermocouple and 2500 Hz force samples (with the
ripple at spindle frequency) are drawn faintly behind the revolution averages,
as the paper shows them, and the shoulder thermocouple beside the probe. A loop
that is open is labelled "no control" and gets no set-point line; legends sit
in a band above the curves, never over them. The frequency plots mark what the
paper reports (margins, bandwidths, the experiments' frequencies) with the
paper's value beside the model's.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm, to_hex  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

COLORS = {"integral": "#1f77b4", "smith": "#2ca02c", "mpc": "#d62728", "mpc_robust": "#9467bd", "none": "#7f7f7f"}
#: Legend names of the controllers, as a reader of the paper knows them.
CONTROLLER_NAMES = {
    "integral": "integral (paper)",
    "smith": "Smith predictor",
    "mpc": "delay-aware MPC",
    "mpc_robust": "multi-stage MPC",
}
LOOP_NAMES = {"temperature": "temperature loop only", "force": "force loop only", "both": "both loops"}
NO_CONTROL = "no control"
SHOULDER_COLOR = "#ff7f0e"


def pretty(text: str) -> str:
    """Typeset the plain-text units of titles and notes (degC, +-) for a figure."""
    return text.replace("degC", "°C").replace("+-", "±").replace(" -> ", " → ")


def _color(name: str, i: int) -> str:
    return COLORS.get(name, plt.rcParams["axes.prop_cycle"].by_key()["color"][i % 10])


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


def _zoom(ax, series: list[np.ndarray], min_span: float) -> None:
    """Fit the y-range to ``series`` (raw bands included), at least ``min_span`` wide, so 1 mm moves show."""
    lo = min(float(np.nanmin(s)) for s in series if len(s))
    hi = max(float(np.nanmax(s)) for s in series if len(s))
    if hi - lo < min_span:
        mid = 0.5 * (hi + lo)
        lo, hi = mid - 0.5 * min_span, mid + 0.5 * min_span
    pad = 0.06 * (hi - lo)
    ax.set_ylim(lo - pad, hi + pad)


def _legend_above_data(ax, max_cols: int = 3, fontsize: float = 7) -> list[str]:
    """A legend in a band of its own at the top of ``ax``: the y-range grows so that no curve runs under it.

    Labels drawn twice are listed once; the columns shrink until the legend fits the panel's width.
    Call after the figure's layout is set (the panel's size in pixels is measured). Returns the labels.
    """
    handles: dict[str, object] = {}
    for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
        handles.setdefault(label, h)
    if not handles:
        return []
    renderer = ax.figure.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    for ncol in range(min(max_cols, len(handles)), 0, -1):
        leg = ax.legend(list(handles.values()), list(handles), loc="upper left", fontsize=fontsize, ncol=ncol)
        box = leg.get_window_extent(renderer)
        if box.width <= 0.98 * frame.width:
            break
    for h in leg.legend_handles:  # a raw band's hairline would be invisible in the legend: show it as a band
        if isinstance(h, Line2D) and h.get_linewidth() < 0.5:
            h.set_linewidth(4.0)
    taken = (frame.y1 - box.y0) / frame.height + 0.02  # axes fraction from the top down to the legend's foot
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, lo + (hi - lo) / (1.0 - taken))
    return list(handles)


def _limit_lines(ax, lo: float, hi: float, unit: str) -> None:
    """Dotted command limits, labelled, drawn only where they fall inside the panel's range.

    The label sits above its line, or below it where the line runs along the panel's top edge.
    """
    y0, y1 = ax.get_ylim()
    for value in (lo, hi):
        if y0 <= value <= y1:
            ax.axhline(value, color="0.45", lw=0.9, ls=":")
            ax.annotate(
                f"limit {value:g} {unit}",
                (1.0, value),
                xycoords=("axes fraction", "data"),
                ha="right",
                va="top" if value > y0 + 0.9 * (y1 - y0) else "bottom",
                fontsize=7,
                color="0.35",
            )


def plot_runs(
    results: Sequence,
    path: str,
    title: str | None = None,
    raw: bool | None = None,
    note: str | None = None,
    tolerance_degC: float | None = None,
) -> dict[str, list[str]]:
    """Overlay ``results`` (SimResult of one scenario) in one figure written to ``path``.

    A run without control is labelled "no control" and drawn grey; where a run closes one loop
    only, its other output is labelled "no control" too (named by the run when several are drawn),
    and set-points are drawn only when some run closes that loop. For a single run the raw 333 Hz
    probe samples and the raw 2500 Hz force samples are drawn faintly behind the revolution averages
    (the y-range includes them, so the ripple band is readable), with the shoulder thermocouple beside
    the probe. Command panels fit their data, so a 1 mm move of z* is visible. Legends sit in a band
    above the curves. ``note`` (e.g. the model's numbers against the paper's) goes under the title,
    " | " starting a new line; ``tolerance_degC`` shades that band around the temperature set-point.
    Returns the legend labels per panel (``T``, ``F``, ``rpm``, ``z``).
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
                label=f"desired ±{tolerance_degC:g} °C",
            )
    if any(r.scenario.force_loop for r in results):
        axF.plot(t, tr0["F_ref_N"] / 1e3, "k--", lw=1.1, label="desired")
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
    _zoom(axT, [r.trace["T_degC"] for r in results] + [tr0["T_ref_degC"]] + bands_T, 20.0)
    _zoom(axF, [r.trace["F_N"] / 1e3 for r in results] + [tr0["F_ref_N"] / 1e3] + bands_F, 0.5)
    _zoom(axW, [r.trace["rpm_cmd"] for r in results], 100.0)
    _zoom(axZ, [r.trace["z_cmd_mm"] for r in results], 0.5)
    solidus = recipe.cell.solidus_degC
    if axT.get_ylim()[1] > solidus:
        axT.axhline(solidus, color="#d62728", lw=0.9, ls=":", label=f"6061 solidus {solidus:g} °C")
        axT.axhspan(solidus, 10 * solidus, color="#d62728", alpha=0.05, lw=0, label="above solidus: outside the model")
    heading = pretty(title or sc.title)
    if note:
        heading += "".join(
            "\n" + textwrap.fill(part, 120, break_on_hyphens=False) for part in pretty(note).split(" | ")
        )
    fig.suptitle(heading, fontsize=9)
    fig.get_layout_engine().execute(fig)  # panel sizes, so the legends can be measured against them
    open_T = single and not sc.temperature_loop
    open_F = single and not sc.force_loop
    labels = {
        "T": _legend_above_data(axT),
        "F": _legend_above_data(axF),
        "rpm": _legend_above_data(axW) if not single or open_T else [],
        "z": _legend_above_data(axZ) if not single or open_F else [],
    }
    L = recipe.limits
    _limit_lines(axW, L.rpm_min, L.rpm_max, "rpm")
    _limit_lines(axZ, L.z_min_mm, L.z_max_mm, "mm")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return labels


def ripple_amplitude(t_s: np.ndarray, y: np.ndarray, f_hz: float) -> float:
    """Amplitude of the sinusoid at ``f_hz`` in ``y`` (least squares with an offset and a slope)."""
    w = 2 * np.pi * f_hz
    A = np.column_stack([np.sin(w * t_s), np.cos(w * t_s), np.ones_like(t_s), t_s - t_s.mean()])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(np.hypot(coef[0], coef[1]))


def plot_ripple(result, path: str, t0_s: float, span_s: float, paper: dict[str, float]) -> dict[str, float]:
    """Fig. 20's point: the raw thermocouple and force samples over ``span_s``, ripple amplitudes fitted.

    ``paper`` gives the paper's amplitudes (``probe``, ``shoulder`` degC, ``force`` N), drawn as
    bands around each fitted mean. Returns the fitted amplitudes under the same keys.
    """
    cell, rpm = result.cell, float(result.trace["rpm_cmd"][0])
    f_spin = rpm / 60.0
    tt, probe, shoulder, _ = cell.thermocouple_samples(t0_s, t0_s + span_s)
    tf, force = cell.force_samples(t0_s, t0_s + span_s)
    fitted = {
        "probe": ripple_amplitude(tt, probe, f_spin),
        "shoulder": ripple_amplitude(tt, shoulder, f_spin),
        "force": ripple_amplitude(tf, force, f_spin),
    }
    fig, (axT, axF) = plt.subplots(2, 1, figsize=(8.0, 6.0), sharex=True, constrained_layout=True)
    for y, key, c in ((probe, "probe", "#1f77b4"), (shoulder, "shoulder", "#ff7f0e")):
        axT.plot(tt, y, ".-", color=c, lw=0.7, ms=3, label=f"{key}, 333 Hz samples: fitted ±{fitted[key]:.1f} °C")
        m = float(np.mean(y))
        axT.axhspan(m - paper[key], m + paper[key], color=c, alpha=0.12, label=f"{key}, paper: ±{paper[key]:g} °C")
    axF.plot(tf, force / 1e3, color="#1f77b4", lw=0.6, label=f"2500 Hz samples: fitted ±{fitted['force']:.0f} N")
    m = float(np.mean(force)) / 1e3
    axF.axhspan(
        m - paper["force"] / 1e3,
        m + paper["force"] / 1e3,
        color="#1f77b4",
        alpha=0.12,
        label=f"paper: ±{paper['force']:g} N",
    )
    axT.set_ylabel("Interface temperature [°C]")
    axF.set_ylabel("Axial force [kN]")
    axF.set_xlabel("Time [s]")
    fig.suptitle(
        f"Fig. 20 detail: ripple at the spindle frequency ({rpm:.0f} rpm = {f_spin:.1f} Hz), "
        f"{span_s:g} s of raw samples",
        fontsize=10,
    )
    fig.get_layout_engine().execute(fig)
    for ax in (axT, axF):
        ax.grid(True, lw=0.4, alpha=0.5)
        _legend_above_data(ax, max_cols=2)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return fitted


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
    ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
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


_F_GRID_HZ = np.logspace(-2, 2, 2000)


def _decades(ax) -> None:
    """Snap a log magnitude axis to whole decades and label only those, so every panel reads alike."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(10 ** np.floor(np.log10(lo)), 10 ** np.ceil(np.log10(hi)))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())


def _phase_axis(ax, lo: int = -360, hi: int = 0) -> None:
    """The paper's phase axis: ``lo``..``hi`` deg in steps of 90 (the delay's phase runs off below)."""
    ax.set_ylim(lo, hi)
    ax.set_yticks(range(lo, hi + 1, 90))


def plot_force_bode(
    models: Sequence, labels: Sequence[str], path: str, title: str, legend_loc: str = "lower left"
) -> None:
    """Fig. 31: Bode plot of the force model F/z* (exact delay) for several model variants.

    The legend goes into the phase panel at ``legend_loc``, where the curves leave room.
    """
    from fswmpc.models.process import force_factors

    fig, axes = _bode_axes(title)
    axm, axp = axes[0, 0], axes[1, 0]
    for i, (m, label) in enumerate(zip(models, labels, strict=True)):
        _draw_bode(axm, axp, force_factors(m), color=_color("", i), label=label)
    axm.set_ylabel("Magnitude [N/mm]")
    _decades(axm)
    _phase_axis(axp, -360, 90)
    axp.legend(fontsize=8, loc=legend_loc)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _bode_axes(fig_title: str, ncols: int = 1):
    fig, axes = plt.subplots(2, ncols, figsize=(6.5 * ncols, 6.0), sharex=True, squeeze=False, constrained_layout=True)
    fig.suptitle(pretty(fig_title), fontsize=10)
    for ax in axes.ravel():
        ax.grid(True, which="both", lw=0.4, alpha=0.5)
    for ax in axes[1]:
        ax.set_xlabel("Frequency [Hz]")
        ax.set_ylabel("Phase [deg]")
    return fig, axes


def _draw_bode(axm, axp, fac, f_hz: np.ndarray = _F_GRID_HZ, **style) -> None:
    w = 2 * np.pi * f_hz
    axm.loglog(f_hz, fac.magnitude(w), **style)
    axp.semilogx(f_hz, np.degrees(fac.phase(w)), **style)


def plot_process_bode(model, path: str) -> None:
    """Fig. 12: the open-loop process model, (a) T/w* [degC/rpm] and (b) F/z* [N/mm], exact delays."""
    from fswmpc.models.process import force_factors, temperature_factors

    fig, axes = _bode_axes("Fig. 12: open-loop process model (Table 1, exact delays)", ncols=2)
    _draw_bode(axes[0, 0], axes[1, 0], temperature_factors(model), color="#1f77b4")
    _draw_bode(axes[0, 1], axes[1, 1], force_factors(model), color="#1f77b4")
    corner = 1.0 / (2 * np.pi * model.tau_T)
    axes[0, 0].axhline(model.Kp_T, color="0.5", ls=":", lw=0.9, label=f"Kp_T = {model.Kp_T:g} °C/rpm")
    axes[0, 0].axvline(corner, color="0.5", ls="--", lw=0.9, label=rf"$1/(2\pi\tau_T)$ = {corner:.1f} Hz")
    axes[0, 1].axhline(model.K_F, color="0.5", ls=":", lw=0.9, label=f"K_F = {model.K_F:g} N/mm")
    axes[0, 1].axvline(model.fn_hz, color="0.5", ls="--", lw=0.9, label=f"fn = {model.fn_hz:g} Hz (oscillatory mode)")
    axes[0, 0].set_ylabel("Magnitude [°C/rpm]")
    axes[0, 1].set_ylabel("Magnitude [N/mm]")
    axes[0, 0].set_title(f"(a) interface temperature / spindle speed, delay {model.Td_T:g} s", fontsize=9)
    axes[0, 1].set_title(f"(b) axial force / z*, delay {model.Td_F:g} s", fontsize=9)
    for ax in axes[0]:
        _decades(ax)
        ax.legend(fontsize=8, loc="lower left")
    for ax in axes[1]:
        _phase_axis(ax, -360, 90)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _mark_frequency(axes, f_hz: float, color: str) -> None:
    for ax in axes:
        ax.axvline(f_hz, color=color, lw=0.7, ls=":")


def plot_loop_bode(L, analysis, path: str, title: str, unit: str, paper_gm_db: float, paper_pm_deg: float) -> None:
    """Figs. 14 and 17: the compensated open loop with its gain and phase margins marked.

    Dotted verticals at the gain crossover (where the phase margin is read) and the phase
    crossover (where the gain margin is read), each margin with the paper's value beside it.
    """
    fig, axes = _bode_axes(title)
    axm, axp = axes[0, 0], axes[1, 0]
    _draw_bode(axm, axp, L, color="#1f77b4", label="open loop (Table 1, exact delay)")
    axm.axhline(1.0, color="0.4", lw=0.8)
    axp.axhline(-180.0, color="0.4", lw=0.8)
    fc, fp = analysis.crossover_hz, analysis.phase_crossover_hz
    _mark_frequency((axm, axp), fp, "#d62728")
    _mark_frequency((axm, axp), fc, "#2ca02c")
    mag_p = float(L.magnitude(np.array([2 * np.pi * fp]))[0])
    axm.annotate("", (fp, 1.0), (fp, mag_p), arrowprops={"arrowstyle": "<->", "color": "#d62728"})
    axm.plot(
        [fp],
        [mag_p],
        "o",
        color="#d62728",
        label=f"gain margin {analysis.gain_margin_db:.1f} dB at {fp:.2f} Hz (paper: {paper_gm_db:g} dB)",
    )
    ph_c = -180.0 + analysis.phase_margin_deg
    axp.annotate("", (fc, -180.0), (fc, ph_c), arrowprops={"arrowstyle": "<->", "color": "#2ca02c"})
    axp.plot(
        [fc],
        [ph_c],
        "o",
        color="#2ca02c",
        label=f"phase margin {analysis.phase_margin_deg:.1f} deg at {fc:.3f} Hz (paper: {paper_pm_deg:g} deg)",
    )
    axm.set_ylabel(f"Magnitude [{unit}]")
    axm.set_ylim(1e-4, 1e2)
    _decades(axm)
    _phase_axis(axp)
    axm.legend(fontsize=8)
    axp.legend(fontsize=8, loc="upper right")
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_closed_loop_bode(
    L,
    analysis,
    path: str,
    title: str,
    unit: str,
    paper_bw_hz: float,
    points: Sequence[tuple[float, str, float | None, float | None]] = (),
) -> None:
    """Figs. 15 and 18: the closed loop L/(1+L), -3 dB bandwidth and the experiments' frequencies marked.

    ``points`` are (frequency Hz, the experiment, the paper's magnitude ratio or None, the paper's
    phase lag [deg] or None) of sinusoid experiments: the model's ratio is marked on the magnitude
    and its lag on the phase, each with the paper's value where it gives one.
    """

    class _Closed:
        def magnitude(self, w):
            return np.abs(self.response(w))

        def phase(self, w):
            return np.unwrap(np.angle(self.response(w)))

        def response(self, w):
            Lj = L.response(w)
            return Lj / (1 + Lj)

    fig, axes = _bode_axes(title)
    axm, axp = axes[0, 0], axes[1, 0]
    _draw_bode(axm, axp, _Closed(), color="#1f77b4", label="closed loop (Table 1, exact delay)")
    bw = analysis.bandwidth_hz
    axm.axhline(1 / np.sqrt(2), color="0.5", lw=0.8, ls=":", label="-3 dB")
    axm.axvline(bw, color="#d62728", lw=1.0, ls="--", label=f"-3 dB bandwidth {bw:.3f} Hz (paper: ~{paper_bw_hz:g} Hz)")
    axp.axvline(bw, color="#d62728", lw=1.0, ls="--")
    for i, (f, experiment, paper_ratio, paper_lag) in enumerate(points):
        H = _Closed().response(np.array([2 * np.pi * f]))[0]
        c = _color("", i + 2)
        ratio = f"{f:g} Hz ({experiment}): ratio {abs(H):.2f}"
        ratio += f" (paper's simulation {paper_ratio:g})" if paper_ratio is not None else " (paper: not given)"
        lag = f"{f:g} Hz ({experiment}): lag {-np.degrees(np.angle(H)):.1f} deg"
        lag += f" (paper's simulation {paper_lag:g} deg)" if paper_lag is not None else " (paper: not given)"
        axm.plot([f], [abs(H)], "s", color=c, label=ratio)
        axp.plot([f], [np.degrees(np.angle(H))], "s", color=c, label=lag)
    axm.set_ylabel(f"Magnitude [{unit}]")
    axm.set_ylim(1e-3, 1e1)
    _decades(axm)
    _phase_axis(axp)
    axm.legend(fontsize=8, loc="lower left")
    axp.legend(fontsize=8, loc="upper right")
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_identification(result, path: str) -> None:
    """Measured vs identified model for each log (columns): T, F and the two commands.

    The model is drawn over the fitted segments (shaded alternately), with
    each segment's fitted offset; NRMSE per output in the titles.
    """
    n = len(result.logs)
    fig, axes = plt.subplots(4, n, figsize=(8.0 * n, 9.0), sharex="col", squeeze=False, constrained_layout=True)
    tcol = "T_probe_degC" if result.channel == "probe" else "T_shoulder_degC"
    for j, (log, (pT, pF)) in enumerate(zip(result.logs, result.predictions, strict=True)):
        axT, axF, axW, axZ = axes[:, j]
        t = log.t_s
        axT.plot(t, log.temperature(result.channel), color="0.45", lw=0.8, label="measured")
        axT.plot(t, pT, color="#d62728", lw=1.4, label="model")
        axF.plot(t, log.F_N / 1e3, color="0.45", lw=0.8, label="measured")
        axF.plot(t, pF / 1e3, color="#d62728", lw=1.4, label="model")
        axW.step(t, log.rpm_cmd, where="post", color="#1f77b4", lw=1.2)
        axZ.step(t, log.z_cmd_mm, where="post", color="#1f77b4", lw=1.2)
        for i, seg in enumerate(s for s in result.segments if s.log == j):
            for ax in axes[:, j]:
                ax.axvspan(seg.t0_s, seg.t1_s, color="0.93" if i % 2 else "0.97", zorder=0)
        for ax in axes[:, j]:
            ax.grid(True, lw=0.4, alpha=0.5)
        nrmse = f"NRMSE T {result.outputs[tcol].nrmse:.3f}, F {result.outputs['F_N'].nrmse:.3f}"
        axT.set_title(f"{log.source}\n{nrmse}", fontsize=9)
        axT.legend(loc="best", fontsize=8)
        axZ.set_xlabel("Time [s]")
    probe = "Probe" if result.channel == "probe" else "Shoulder"
    axes[0, 0].set_ylabel(f"{probe} temperature [°C]")
    axes[1, 0].set_ylabel("Axial force [kN]")
    axes[2, 0].set_ylabel("Spindle speed\ncommand [rpm]")
    axes[3, 0].set_ylabel("Vertical tool position\ncommand z* [mm]")
    fig.suptitle("Identified model (eq. 7-8) vs measured", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
