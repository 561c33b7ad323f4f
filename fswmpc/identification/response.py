"""The response model: equations (7)-(8) sampled at a log's rows, exactly.

* **Exact delays.** Each block is discretised by :func:`zoh_delayed` with its
  fractional delay, so the delays are continuous parameters of the fit.
* **The revolution average.** The logged (or conditioned) signals are means
  over the last spindle revolution; the model output is the same mean (exact,
  by an integrator appended to each block), which also makes the sampled
  response, and so the criterion, smooth in the delays.
* **The couplings.** Kp_W F enters the temperature block and Kp_Z T the force
  block, inside the cell's io latencies (:mod:`fswmpc.identification.timing`);
  the coupled response is solved by fixed-point iteration over the whole log
  (exact: the loop holds a delay, so each pass fixes a longer prefix).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.signal import lfilter, ss2tf

from fswmpc.identification.params import unit_block
from fswmpc.identification.timing import CellTiming, robot_hold
from fswmpc.models.discrete import zoh_delayed
from fswmpc.process import force_state_space, temperature_state_space
from fswmpc.recipe import ModelParams


def _difference_equation(A, B, C, D, h: float, delay: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) in powers of z^-1 of the exact ZOH discretisation with input delay ``delay``."""
    z = zoh_delayed(A, B, C, D, h, delay)
    n = z.Phi.shape[0]
    zero = np.zeros((1, 1))
    num0, den = ss2tf(z.Phi, z.G0, z.C, zero)
    num1, _ = ss2tf(z.Phi, z.G1, z.C, zero)
    b = np.zeros(max(z.m + n + 2, z.m_out + n + 1))
    b[z.m : z.m + n + 1] += num0[0]
    b[z.m + 1 : z.m + n + 2] += num1[0]
    d = float(z.D.ravel()[0])
    if d:
        b[z.m_out : z.m_out + n + 1] += d * den
    return b, den


@lru_cache(maxsize=8192)
def _coeffs_cached(
    kind: str, p1: float, p2: float, p3: float, h: float, delay: float, window: float
) -> tuple[np.ndarray, np.ndarray]:
    if kind == "T":
        A, B, C, D = temperature_state_space(unit_block(tau_T=p1))
    else:
        A, B, C, D = force_state_space(unit_block(tau_z=p1, zeta=p2, fn_hz=p3))
    if window <= 0.0:
        return _difference_equation(A, B, C, D, h, delay)
    # Mean over (t - window, t] = (I(t) - I(t - window)) / window with I the integral of the
    # output: the block with an integrator appended, at two delays; the pole at z = 1 cancels.
    n = A.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = A
    Aa[n, :n] = C.ravel()
    Ba = np.vstack([B, D])
    Ca = np.zeros((1, n + 1))
    Ca[0, n] = 1.0
    b1, a1 = _difference_equation(Aa, Ba, Ca, np.zeros((1, 1)), h, delay - 0.5 * window)
    b2, _ = _difference_equation(Aa, Ba, Ca, np.zeros((1, 1)), h, delay + 0.5 * window)
    L = max(len(b1), len(b2))
    bd = (np.pad(b1, (0, L - len(b1))) - np.pad(b2, (0, L - len(b2)))) / window
    return np.cumsum(bd)[:-1], np.cumsum(a1)[:-1]


def block_filter(
    kind: str, m: ModelParams, h: float, delay: float, window: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """lfilter coefficients (b, a) of one unit-gain block of (7) (``"T"``) or (8) (``"F"``).

    Exact ZOH at sample time ``h`` with fractional input delay ``delay`` [s]
    (x+ = Phi x + G0 u(k-m) + G1 u(k-m-1), y = C x + D u(k-m_out) as one
    difference equation, so a whole log is filtered in one call). With
    ``window`` > 0 the output is its mean over the last ``window`` seconds (the
    revolution average), centred so that ``delay`` stays the total delay;
    this also makes the sampled response smooth in the delay.
    """
    if kind == "T":
        key = (float(m.tau_T), 0.0, 0.0)
    else:
        key = (float(m.tau_z), float(m.zeta), float(m.fn_hz))
    return _coeffs_cached(kind, *key, float(h), float(delay), float(window))


def simulate_response(
    m: ModelParams, w: np.ndarray, z: np.ndarray, timing: CellTiming, phase: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(T, F) deviations of model ``m`` at the log's instants for command deviations (w*, z*).

    ``w``, ``z``: logged commands minus their values at the start (rpm, mm), the
    cell at rest before. Row k's output depends on commands up to k-1 only.
    """
    h = timing.period_s
    w_r = robot_hold(np.asarray(w, float), timing.hold, phase)
    z_r = robot_hold(np.asarray(z, float), timing.hold, phase)
    ext = timing.hold_shift_s
    W = timing.window_s
    bT, aT = block_filter("T", m, h, m.Td_T - ext, W)
    bF, aF = block_filter("F", m, h, m.Td_F - ext, W)
    T_ext = m.Kp_T * lfilter(bT, aT, w_r)
    F_ext = m.K_F * lfilter(bF, aF, z_r)
    if m.Kp_W == 0.0 and m.Kp_Z == 0.0:
        return T_ext, F_ext
    # Coupling inside the io latencies; the held coupling signal lags h/2, the delay compensates.
    bTc, aTc = block_filter("T", m, h, max(m.Td_T - timing.io_delay_s - 0.5 * h, 0.0))
    bFc, aFc = block_filter("F", m, h, max(m.Td_F - timing.io_delay_s - 0.5 * h, 0.0))
    gT, gF = m.Kp_T * m.Kp_W, m.K_F * m.Kp_Z
    F = F_ext
    T = T_ext + gT * lfilter(bTc, aTc, F) if gT else T_ext
    if gF == 0.0:
        return T, F
    loop_delay = max(m.Td_T + m.Td_F - 2 * timing.io_delay_s - h, h)
    passes = int(math.ceil(len(w) * h / loop_delay)) + 2
    scale = 1e-11 * (np.max(np.abs(T_ext)) + np.max(np.abs(F_ext)) + 1e-12)
    for _ in range(passes):
        F_new = F_ext + gF * lfilter(bFc, aFc, T)
        T_new = T_ext + gT * lfilter(bTc, aTc, F_new) if gT else T_ext
        change = max(np.max(np.abs(T_new - T)), np.max(np.abs(F_new - F)))
        T, F = T_new, F_new
        if change <= scale:
            break
    return T, F
