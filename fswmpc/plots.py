"""Figures in the paper's style: measured vs desired, and the two commands.

One function draws one or several simulated runs of the same scenario into a
four-panel figure (probe temperature, axial force, spindle speed command,
z* command), so a single run and a controller comparison look alike. Raw
thermocouple samples (with the ripple at spindle frequency) are drawn faintly
behind the revolution-averaged temperature for a single run, as the paper
shows them; the force panel shows the revolution average only, since its
+-750 N ripple would hide the signal at any readable scale.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

COLORS = {"integral": "#1f77b4", "smith": "#2ca02c", "mpc": "#d62728", "none": "#7f7f7f"}


def _color(name: str, i: int) -> str:
    return COLORS.get(name, plt.rcParams["axes.prop_cycle"].by_key()["color"][i % 10])


def plot_runs(results: Sequence, path: str, title: str | None = None, raw: bool | None = None) -> None:
    """Overlay ``results`` (SimResult of one scenario) in one figure written to ``path``."""
    if not results:
        raise ValueError("nothing to plot")
    sc = results[0].scenario
    recipe = results[0].recipe
    raw = len(results) == 1 if raw is None else raw
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 9.0), sharex=True, constrained_layout=True)
    axT, axF, axW, axZ = axes
    tr0 = results[0].trace
    t = tr0["t_s"]
    for i, res in enumerate(results):
        tr = res.trace
        c = _color(res.controller, i)
        label = res.controller
        if raw:
            tt, probe, _, _ = res.cell.thermocouple_samples(0.0, t[-1])
            axT.plot(tt, probe, color=c, lw=0.25, alpha=0.18, label="raw 333 Hz (ripple at spindle frequency)")
        axT.plot(t, tr["T_degC"], color=c, lw=1.4, label=f"{label} (measured)")
        axF.plot(t, tr["F_N"] / 1e3, color=c, lw=1.4, label=f"{label} (measured)")
        axW.step(t, tr["rpm_cmd"], where="post", color=c, lw=1.2, label=label)
        axZ.step(t, tr["z_cmd_mm"], where="post", color=c, lw=1.2, label=label)
    axT.plot(t, tr0["T_ref_degC"], "k--", lw=1.1, label="desired")
    axF.plot(t, tr0["F_ref_N"] / 1e3, "k--", lw=1.1, label="desired")
    L = recipe.limits
    for ax, lo, hi in ((axW, L.rpm_min, L.rpm_max), (axZ, L.z_min_mm, L.z_max_mm)):
        ax.axhline(lo, color="0.6", lw=0.8, ls=":")
        ax.axhline(hi, color="0.6", lw=0.8, ls=":")
    for ax in axes:
        ax.axvspan(t[0], sc.settle_s, color="0.92", zorder=0)
        for te, text in sc.events:
            ax.axvline(te, color="0.3", lw=0.8, ls="-.")
            if ax is axT:
                ax.annotate(text, (te, 1.0), xycoords=("data", "axes fraction"), ha="center", va="bottom", fontsize=8)
        ax.grid(True, lw=0.4, alpha=0.5)
    axT.set_ylabel("Probe temperature [°C]")
    axF.set_ylabel("Axial force [kN]")
    axW.set_ylabel("Spindle speed\ncommand [rpm]")
    axZ.set_ylabel("Vertical tool position\ncommand z* [mm]")
    axZ.set_xlabel("Time [s]")
    axZ.set_xlim(t[0], t[-1])
    _zoom(axT, [r.trace["T_degC"] for r in results] + [tr0["T_ref_degC"]])
    _zoom(axF, [r.trace["F_N"] / 1e3 for r in results] + [tr0["F_ref_N"] / 1e3])
    axT.legend(loc="best", fontsize=8, ncol=2)
    if len(results) > 1:
        axW.legend(loc="best", fontsize=8)
    fig.suptitle(title or sc.title, fontsize=10)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _zoom(ax, series: list[np.ndarray]) -> None:
    """Fit the y-range to the averaged signals, so raw ripple does not squash them."""
    lo = min(float(np.nanmin(s)) for s in series)
    hi = max(float(np.nanmax(s)) for s in series)
    pad = max(0.15 * (hi - lo), 1e-3 * max(abs(hi), 1.0))
    ax.set_ylim(lo - pad, hi + pad)


def plot_crossover_map(m, recipe, path: str) -> None:
    """Fig. 32: contours of the largest stable crossover [Hz] over delay and natural frequency."""
    fig, ax = plt.subplots(figsize=(6.5, 5.0), constrained_layout=True)
    D, Fn = np.meshgrid(m.delays_s, m.fn_hz, indexing="ij")
    z = np.where(np.isfinite(m.crossover_hz), m.crossover_hz, np.nan)
    levels = np.geomspace(0.1, 10.0, 21)
    cs = ax.contourf(Fn, D, np.clip(z, levels[0], levels[-1]), levels=levels, cmap="viridis", norm=LogNorm())
    ax.contour(Fn, D, z, levels=[0.2, 0.3, 0.5, 1.0, 2.0, 5.0], colors="k", linewidths=0.5)
    fig.colorbar(cs, ax=ax, label="Maximum crossover frequency [Hz]", ticks=[0.1, 0.2, 0.5, 1, 2, 5, 10], format="%g")
    ax.set_xscale("log")
    ax.set_xlabel("Natural frequency [Hz]")
    ax.set_ylabel("Time delay [s]")
    model = recipe.model
    ax.plot([model.fn_hz], [min(model.Td_F, m.delays_s[-1])], "wo", mec="k")
    ax.annotate(
        "robot", (model.fn_hz, min(model.Td_F, m.delays_s[-1])), textcoords="offset points", xytext=(6, -12), color="w"
    )
    fn_cnc = model.fn_hz * np.sqrt(20.0)  # 0.05 mm/kN vs 1 mm/kN
    if m.fn_hz[0] <= fn_cnc <= m.fn_hz[-1]:
        ax.plot([fn_cnc], [m.delays_s[0]], "ws", mec="k")
        ax.annotate("CNC mill", (fn_cnc, m.delays_s[0]), textcoords="offset points", xytext=(-30, 8), color="w")
    ax.set_title("Largest stable crossover of an integral force loop (exact delay)", fontsize=10)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_force_bode(models: Sequence, labels: Sequence[str], path: str, title: str) -> None:
    """Fig. 31: Bode plot of the force model F/z* (exact delay) for several model variants."""
    from fswmpc.models.process import force_factors

    f = np.logspace(-2, 2, 2000)
    w = 2 * np.pi * f
    fig, (axm, axp) = plt.subplots(2, 1, figsize=(6.5, 6.0), sharex=True, constrained_layout=True)
    for i, (m, label) in enumerate(zip(models, labels, strict=True)):
        fac = force_factors(m)
        axm.loglog(f, fac.magnitude(w), color=_color("", i), label=label)
        axp.semilogx(f, np.degrees(fac.phase(w)), color=_color("", i), label=label)
    axm.set_ylabel("Magnitude [N/mm]")
    axp.set_ylabel("Phase [deg]")
    axp.set_xlabel("Frequency [Hz]")
    axp.set_ylim(-360, 90)
    for ax in (axm, axp):
        ax.grid(True, which="both", lw=0.4, alpha=0.5)
    axm.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_identification(result, path: str) -> None:
    """Measured vs identified model for each log (columns): T, F and the two commands.

    The model is drawn over the fitted segments (shaded alternately), with
    each segment's fitted offset; NRMSE per output in the titles.
    """
    n = len(result.logs)
    fig, axes = plt.subplots(
        4, n, figsize=(8.0 * n, 9.0), sharex="col", squeeze=False, constrained_layout=True
    )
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
