"""The revolution average of many draws at once, each over its own spindle revolution.

:func:`fswmpc.signals.revolution_average` is the definition: the mean over exactly the last
revolution (60/rpm s) of the linearly joined samples, ending at the newest sample; without a
sample before the window, the plain mean of the window's samples. Here the draws share one
sample grid (the sensors sample at the same instants in every draw) but each turns at its
own speed, so each draw's sample set and window start elsewhere: the partial first
trapezoid is computed per draw, the whole ones as a reversed cumulative sum read at each
draw's window start, the plain mean as a masked one.

(The per-draw cell hands the force average samples from a revolution and two samples
before ``t_now``; its newest sample is a plant sample (1 ms) older than ``t_now``, more than
two force samples (0.8 ms), so the force takes the plain-mean branch there; the batch
takes the same sets, so both engines average alike.)
"""

from __future__ import annotations

import numpy as np


def revolution_average_batch(t: np.ndarray, x: np.ndarray, rpm: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Mean of each row of ``x`` (N, K) over its revolution at ``rpm`` (N,), samples at ``t`` (K,) s,
    the window ending at the newest sample ``t[-1]``; row i's samples start at ``first[i]``."""
    N, K = x.shape
    period = 60.0 / np.maximum(np.abs(rpm), 1e-6)
    t_lo = t[-1] - period
    lo = np.searchsorted(t, t_lo, side="right")  # first sample inside each window
    rows = np.arange(N)
    lo_c = np.clip(lo, 1, K - 1)
    t0, t1 = t[lo_c - 1], t[lo_c]
    x0, x1 = x[rows, lo_c - 1], x[rows, lo_c]
    x_lo = x0 + (x1 - x0) * (t_lo - t0) / (t1 - t0)
    area = 0.5 * (x_lo + x1) * (t1 - t_lo)
    traps = 0.5 * (t[1:] - t[:-1]) * (x[:, 1:] + x[:, :-1])  # (N, K-1): trapezoid i spans samples i, i+1
    tail = np.concatenate([np.cumsum(traps[:, ::-1], axis=1)[:, ::-1], np.zeros((N, 1))], axis=1)
    exact = (area + tail[rows, lo_c]) / period
    mine = np.arange(K) >= first[:, None]
    plain = np.sum(np.where(mine, x, 0.0), axis=1) / np.count_nonzero(mine, axis=1)
    out = np.where(lo <= first, plain, exact)
    return np.where(lo >= K - 1, x[:, -1], out)
