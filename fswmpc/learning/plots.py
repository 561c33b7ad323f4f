"""The convergence figure of repeated welds: errors along the seam, the learned table, dips per weld.

Four panels: the temperature error along the seam of the first and the last weld of the first
series; the table after the last weld (rpm and z* offsets by position); the temperature dip
(largest |T* - T| after settling) of every weld of every series, beside the floor its part's
shift sets for a table at the nominal place (:mod:`fswmpc.learning.floor`; a table learned from
jittered welds sits off that place, so a weld whose part sits near the table's can dip less);
the normalised error the stopping rule reads, with a cross where learning stopped.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fswmpc.plots.style import series_color as _color  # noqa: E402


def _label(res, many_scenarios: bool) -> str:
    return f"{res.controller} on {res.scenario.name}" if many_scenarios else res.controller


def plot_convergence(results: Sequence, path: str, title: str | None = None) -> None:
    """Draw one or several :class:`~fswmpc.learning.repeat.RepeatResult` into ``path``."""
    if not results:
        raise ValueError("nothing to plot")
    many = len({r.scenario.name for r in results}) > 1
    fig, axes = plt.subplots(2, 2, figsize=(10.0, 7.0), constrained_layout=True)
    (axE, axU), (axD, axN) = axes
    first = results[0]
    for it, style in ((first.iterations[0], ":"), (first.iterations[-1], "-")):
        tr = it.trace
        if tr is None:
            continue
        axE.plot(tr["position_mm"], tr["T_ref_degC"] - tr["T_degC"], style, lw=1.0, label=f"weld {it.index + 1}")
    axE.set_xlabel("Position along the seam [mm]")
    axE.set_ylabel("T* - T [degC]")
    axE.set_title(f"(a) temperature error, {_label(first, many)}", fontsize=10)
    axE.legend(fontsize=8)
    ff = first.feedforward
    if ff is not None:
        axU.plot(ff.position_mm, ff.rpm, color="#1f77b4", lw=1.2)
        axZ = axU.twinx()
        axZ.plot(ff.position_mm, ff.z_mm, color="#ff7f0e", lw=1.2)
        axZ.set_ylabel("z* offset [mm]", color="#ff7f0e")
    axU.set_xlabel("Position along the seam [mm]")
    axU.set_ylabel("spindle speed offset [rpm]", color="#1f77b4")
    axU.set_title("(b) learned feedforward after the last weld", fontsize=10)
    for i, res in enumerate(results):
        n = np.arange(1, len(res.iterations) + 1)
        color = _color(res.controller, i)
        dips = [it.metrics.max_abs_err_T for it in res.iterations]
        errs = [it.error for it in res.iterations]
        ls = "-" if not many or res.scenario.name == first.scenario.name else "--"
        axD.plot(n, dips, ls, marker="o", ms=3, color=color, label=_label(res, many))
        floors = [it.floor_degC for it in res.iterations]
        if any(floors):  # what no controller gets below on that weld with a table learned in place
            label = "floor, table at the nominal place" if i == 0 else None
            axD.plot(n, floors, "_", ms=12, mew=1.5, color="0.45", label=label)
        axN.semilogy(n, errs, ls, marker="o", ms=3, color=color, label=_label(res, many))
        stop = next((it.index for it in res.iterations if it.stopped), None)
        if stop is not None:
            axN.plot(stop + 1, errs[stop], "x", color="k", ms=8)
    axD.set_xlabel("Weld")
    axD.set_ylabel("largest |T* - T| [degC]")
    axD.set_title("(c) temperature dip of each weld", fontsize=10)
    axD.set_ylim(bottom=0)
    axD.legend(fontsize=8)
    axN.set_xlabel("Weld")
    axN.set_ylabel("normalised RMS error")
    axN.set_title("(d) error per weld (x: learning stopped)", fontsize=10)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=130)
    plt.close(fig)
