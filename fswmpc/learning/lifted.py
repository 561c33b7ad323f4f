"""The shared model over a whole weld as one matrix ("lifted" form), delays included.

With the commands of a weld stacked as u = [w*(0..N-1); z*(0..N-1)] and the outputs as
y = [T(0..N-1); F(0..N-1)] (deviations from rest at the weld's start), the recipe's discrete model
(:func:`fswmpc.models.discrete.discretize`, whole-cell delays as states) is y = G u with G made
of four lower-triangular Toeplitz blocks of its Markov parameters C A^(i-1) B. A row of the log
holds the measurement at t_k and the command sent right after it, so y(k) sees u(k-1) and earlier:
exactly the model's x(k+1) = A x(k) + B u(k), y(k) = C x(k).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.linalg import toeplitz

from fswmpc.models.discrete import discretize
from fswmpc.recipe import ModelParams


@functools.lru_cache(maxsize=8)
def markov_parameters(model: ModelParams, Ts: float, n: int) -> np.ndarray:
    """h[i] = C A^(i-1) B for i = 0..n-1 (h[0] = 0: no feedthrough), shape (n, 2 outputs, 2 inputs)."""
    m = discretize(model, Ts)
    h = np.zeros((n, m.C.shape[0], m.B.shape[1]))
    AiB = m.B.copy()
    for i in range(1, n):
        h[i] = m.C @ AiB
        AiB = m.A @ AiB
    return h


@functools.lru_cache(maxsize=8)
def lifted_blocks(model: ModelParams, Ts: float, n: int) -> np.ndarray:
    """G[o, c]: the (n, n) block from command c to output o over n periods (read-only, cached)."""
    h = markov_parameters(model, Ts, n)
    G = np.zeros((2, 2, n, n))
    zeros = np.zeros(n)
    for o in (0, 1):
        for c in (0, 1):
            G[o, c] = toeplitz(h[:, o, c], zeros)
    G.setflags(write=False)
    return G
