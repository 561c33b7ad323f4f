"""Panel helpers shared by the time-domain figures: y-ranges that show small moves, legends in a
band of their own above the curves (never over them), and labelled command limits."""

from __future__ import annotations

import numpy as np
from matplotlib.lines import Line2D


def zoom(ax, series: list[np.ndarray], min_span: float) -> None:
    """Fit the y-range to ``series`` (raw bands included), at least ``min_span`` wide, so 1 mm moves show."""
    lo = min(float(np.nanmin(s)) for s in series if len(s))
    hi = max(float(np.nanmax(s)) for s in series if len(s))
    if hi - lo < min_span:
        mid = 0.5 * (hi + lo)
        lo, hi = mid - 0.5 * min_span, mid + 0.5 * min_span
    pad = 0.06 * (hi - lo)
    ax.set_ylim(lo - pad, hi + pad)


def legend_above_data(ax, max_cols: int = 3, fontsize: float = 7) -> list[str]:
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


def limit_lines(ax, lo: float, hi: float, unit: str) -> None:
    """Dotted command limits, labelled, drawn only where they fall inside the panel's range.

    The label goes to the end of the panel (right or left) and the side of its line (above or
    below) where the curves already drawn run farthest from it, so it does not sit on a curve
    that rides along the limit.
    """
    y0, y1 = ax.get_ylim()
    x0, x1 = ax.get_xlim()
    curves = [(np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)) for ln in ax.get_lines()]
    for value in (lo, hi):
        if not y0 <= value <= y1:
            continue
        ax.axhline(value, color="0.45", lw=0.9, ls=":")
        best = None
        for end, (a, b) in (("right", (x1 - 0.18 * (x1 - x0), x1)), ("left", (x0, x0 + 0.18 * (x1 - x0)))):
            for side, sign in (("bottom", 1.0), ("top", -1.0)):
                near_top, near_bottom = value > y0 + 0.9 * (y1 - y0), value < y0 + 0.1 * (y1 - y0)
                if (side == "bottom" and near_top) or (side == "top" and near_bottom):
                    continue
                # the label's box: 18 % of the width, about 7 % of the height on its side of the line
                band = sorted((value, value + sign * 0.07 * (y1 - y0)))
                hits = sum(
                    int(np.count_nonzero((x >= a) & (x <= b) & (y >= band[0]) & (y <= band[1]))) for x, y in curves
                )
                if best is None or hits < best[0]:
                    best = (hits, end, side)
        _, end, side = best
        ax.annotate(
            f"limit {value:g} {unit}",
            (1.0 if end == "right" else 0.0, value),
            xycoords=("axes fraction", "data"),
            xytext=(-2 if end == "right" else 2, 1 if side == "bottom" else -1),
            textcoords="offset points",
            ha=end,
            va=side,
            fontsize=7,
            color="0.35",
        )
