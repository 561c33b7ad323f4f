"""Bode plots with exact delays exp(-j w Td): the process (Fig. 12), the open loops with their margins
(Figs. 14, 17), the closed loops with their bandwidths (Figs. 15, 18) and model variants (Fig. 31).

What the paper reports (margins, bandwidths, the experiments' frequencies) is marked with the
paper's value beside the model's.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import NullFormatter

from fswmpc.plots.style import pretty, series_color

_F_GRID_HZ = np.logspace(-2, 2, 2000)


def _decades(ax) -> None:
    """Snap a log magnitude axis to whole decades and label only those, so every panel reads alike."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(10 ** np.floor(np.log10(lo)), 10 ** np.ceil(np.log10(hi)))
    ax.yaxis.set_minor_formatter(NullFormatter())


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
    from fswmpc.process import force_factors

    fig, axes = _bode_axes(title)
    axm, axp = axes[0, 0], axes[1, 0]
    for i, (m, label) in enumerate(zip(models, labels, strict=True)):
        _draw_bode(axm, axp, force_factors(m), color=series_color("", i), label=label)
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
    from fswmpc.process import force_factors, temperature_factors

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
        c = series_color("", i + 2)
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


def _draw_loop_column(axm, axp, axn, f: np.ndarray, L: np.ndarray, a, response, name: str) -> None:
    """One loop's magnitude and phase with its margins and bandwidth, so each loop's column reads alike."""
    axm.loglog(f, np.abs(L), color="#1f77b4", label="open loop L")
    S = np.abs(1 / (1 + L))
    axm.loglog(f, S, color="#ff7f0e", lw=0.9, label=f"sensitivity |1/(1+L)|, Ms {a.ms:.2f} at {a.ms_hz:.2f} Hz")
    axm.axhline(1.0, color="0.4", lw=0.8)
    axp.semilogx(f, np.degrees(np.unwrap(np.angle(L))), color="#1f77b4")
    for k in range(-5, 3):
        axp.axhline(-180.0 + 360.0 * k, color="0.4", lw=0.6)
    fc, fp = a.crossover_hz, a.phase_crossover_hz
    if np.isfinite(fp):
        mp = abs(response(np.array([2 * np.pi * fp]))[0])
        axm.plot([fp], [mp], "o", color="#d62728", label=f"gain margin {a.gain_margin_db:.2f} dB at {fp:.2f} Hz")
        axm.annotate("", (fp, 1.0), (fp, mp), arrowprops={"arrowstyle": "<->", "color": "#d62728"})
    if np.isfinite(fc):
        Lc = response(np.array([2 * np.pi * fc]))[0]
        i = int(np.argmin(np.abs(f - fc)))
        ph_c = np.degrees(np.unwrap(np.angle(L)))[i]
        axp.plot([fc], [ph_c], "o", color="#2ca02c", label=f"phase margin {a.phase_margin_deg:.2f} deg at {fc:.3f} Hz")
        axn.plot([Lc.real], [Lc.imag], "o", color="#2ca02c", label="PM point")
    if np.isfinite(a.bandwidth_hz):
        for ax in (axm, axp):
            ax.axvline(a.bandwidth_hz, color="0.3", ls="--", lw=0.8)
        axm.plot([], [], color="0.3", ls="--", lw=0.8, label=f"closed-loop -3 dB bandwidth {a.bandwidth_hz:.3f} Hz")
    axm.set_title(f"{name} loop", fontsize=9)
    axm.set_ylabel("Magnitude")
    axm.set_ylim(1e-3, 1e3)
    axm.yaxis.set_minor_formatter(NullFormatter())
    axp.set_ylabel("Phase [deg]")
    axp.set_xlabel("Frequency [Hz]")
    lo = np.degrees(np.unwrap(np.angle(L))).min()
    axp.set_ylim(max(-720.0, 90 * np.floor(lo / 90)), 90)
    axp.set_yticks(np.arange(max(-720.0, 90 * np.floor(lo / 90)), 91, 90))
    if np.isfinite(fc):
        axp.legend(fontsize=8, loc="lower left")
    for ax in (axm, axp):
        ax.grid(True, which="both", lw=0.4, alpha=0.5)
        ax.set_xlim(f[0], f[-1])
    axm.legend(fontsize=7.5, loc="lower left")


def _draw_nyquist(axn, L: np.ndarray, a) -> None:
    """Nyquist near the critical point, with the 1/Ms circle the curve touches and the gain-margin point."""
    axn.plot(L.real, L.imag, color="#1f77b4", lw=1.0, label="L from 0.01 Hz")
    t = np.linspace(0, 2 * np.pi, 200)
    axn.plot(np.cos(t), np.sin(t), color="0.6", lw=0.7, ls=":", label="unit circle")
    axn.plot(-1 + np.cos(t) / a.ms, np.sin(t) / a.ms, color="#ff7f0e", lw=0.9, label=f"radius 1/Ms = {1 / a.ms:.2f}")
    axn.plot([-1], [0], "k+", ms=10)
    if np.isfinite(a.phase_crossover_hz):
        gm_pt = -(10 ** (-a.gain_margin_db / 20))
        axn.plot([gm_pt], [0], "o", color="#d62728", label=f"GM point {gm_pt:.2f}")
    axn.set_xlim(-3, 1.5)
    axn.set_ylim(-2.5, 1.5)
    axn.set_aspect("equal")
    axn.set_xlabel("Re L")
    axn.set_ylabel("Im L")
    axn.grid(True, lw=0.4, alpha=0.5)
    axn.legend(fontsize=7.5, loc="center left", bbox_to_anchor=(1.02, 0.5))


def plot_controller_loops(figs, path: str, recipe_name: str = "") -> None:
    """Bode (magnitude, phase) and Nyquist of each loop of one controller, margins and Ms marked.

    ``figs`` is a :class:`fswmpc.analysis.controllers.ControllerFigures`: each loop is drawn
    broken at its command with the other loop closed. Marked: gain crossover (phase margin),
    phase crossover (gain margin), the sensitivity peak Ms (the circle of radius 1/Ms about -1
    that the Nyquist curve touches) and the closed-loop -3 dB bandwidth.
    """
    loops = list(figs.loops)
    fig, axes = plt.subplots(3, len(loops), figsize=(6.0 * len(loops), 9.5), squeeze=False, constrained_layout=True)
    where = f" on {recipe_name}" if recipe_name else ""
    fig.suptitle(
        pretty(
            f"{figs.controller}: each loop broken at its command, the other closed "
            f"({figs.evaluation}, exact delays){where}"
        ),
        fontsize=10,
    )
    f_hi = min(100.0, figs.w_max / (2 * np.pi))
    f = np.logspace(-2, np.log10(f_hi), 3000)
    for col, name in enumerate(loops):
        a = figs.loops[name]
        L = figs.response[name](2 * np.pi * f)
        _draw_loop_column(axes[0, col], axes[1, col], axes[2, col], f, L, a, figs.response[name], name)
        _draw_nyquist(axes[2, col], L, a)
    fig.savefig(path, dpi=120)
    plt.close(fig)
