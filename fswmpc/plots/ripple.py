"""Fig. 20's detail: the raw thermocouple and force samples, with the ripple at spindle frequency fitted.

The paper reports the ripple's amplitudes; the figure draws them as bands around each fitted mean,
so the model's ripple and the paper's can be read side by side.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from fswmpc.plots.layout import legend_above_data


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
        legend_above_data(ax, max_cols=2)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return fitted
