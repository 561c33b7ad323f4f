"""Measured vs identified model (eq. 7-8), one column per log."""

from __future__ import annotations

import matplotlib.pyplot as plt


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
