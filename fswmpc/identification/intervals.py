"""95 % intervals of the fitted parameters, and how they were made.

The plain linearised interval, cov = s^2 (J^T J)^-1, assumes white residuals
and a model that fits exactly. Step-test residuals are neither: the revolution
average and the unmodelled parts of a real cell (sensor sample timing, a
window that follows the spindle speed, slow drift) leave residuals that are
correlated within a step's response, and the same small model error repeats
at every step. On fswmpc's own cell (Table 1, 20 Hz logs) the linearised
interval, even inflated for lag-1 correlation, held the true Kp_T, tau_T and
Td_T in none of 8 noise seeds: their errors, mostly a bias from sensor timing
the model does not represent, were 1.6-2 times its half-width
(``benchmarks/identify_coverage.py`` measures the coverage).

The interval used is therefore the **segment-clustered sandwich** in its
jackknife form (CR3): with A = J^T J, and for segment s (its T and F
residuals together, offsets projected out) A_s = J_s^T J_s and the
leave-one-segment-out score g_s = J_s^T (I - J_s A^-1 J_s^T)^-1 r_s
(= (I - A_s A^-1)^-1 J_s^T r_s, the segment's leverages capped at 0.5),

    cov = (G - 1) / G * A^-1 (sum_s g_s g_s^T) A^-1,

which stays right for any correlation within a segment and for model error
that differs between steps (up against down, speed against z*); the
jackknife form does not shrink with the few (16-20) segments a test has,
as the plain one does (that held Kp_Z in 88 % of 40 seeds on Table 1).
Quantiles are Student-t on G_p - 1 degrees of freedom (G_p: the segments
that step the input identifying parameter p). Where the result is narrower
than the linearised interval inflated for the residuals' lag-1
autocorrelation, that one is used (the wider of the two, per parameter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import stdtrit

from fswmpc.identification.params import NEEDS_INPUT, PARAM_NAMES
from fswmpc.identification.problem import Problem

METHOD_CLUSTER = "segment-clustered sandwich (jackknife) 95 %"
METHOD_LINEAR = "linearised, lag-1 inflated 95 %"
#: Largest leverage of one segment the jackknife correction takes (its factor is at most 2).
MAX_LEVERAGE = 0.5


@dataclass(frozen=True)
class Intervals:
    """Half-widths and standard errors per parameter, and the method that gave each."""

    se: np.ndarray
    half: np.ndarray
    method: tuple[str, ...]
    residual_autocorr: float


def jacobian(prob: Problem, theta: np.ndarray, typ: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian of the weighted residuals (one-sided at a bound)."""
    r0 = prob(theta)
    J = np.empty((len(r0), len(theta)))
    for i in range(len(theta)):
        step = 1e-5 * typ[i]
        up, dn = theta.copy(), theta.copy()
        up[i] = min(theta[i] + step, hi[i])
        dn[i] = max(theta[i] - step, lo[i])
        J[:, i] = (prob(up) - prob(dn)) / (up[i] - dn[i])
    return J


def lag1(parts: list[np.ndarray]) -> float:
    """Lag-1 autocorrelation of residuals pooled over segments."""
    num = sum(float(p[1:] @ p[:-1]) for p in parts if len(p) > 1)
    den = sum(float(p @ p) for p in parts)
    return num / den if den > 0 else 0.0


def intervals(prob: Problem, J: np.ndarray, r: np.ndarray) -> Intervals:
    """Per-parameter 95 % half-widths at the optimum (see the module docstring)."""
    slices = prob.segment_slices()
    n_seg = len(slices) // 2
    A_inv = np.linalg.pinv(J.T @ J)
    # linearised, lag-1 inflated
    n_off = len(slices)
    dof = max(len(r) - J.shape[1] - n_off, 1)
    s2 = float(r @ r) / dof
    rho = lag1([r[s] for s in slices])
    inflate = (1 + rho) / (1 - rho) if 0 < rho < 1 else 1.0
    se_lin = np.sqrt(np.maximum(np.diag(A_inv) * s2 * inflate, 0.0))
    half_lin = float(stdtrit(dof, 0.975)) * se_lin
    # clustered by segment: T and F blocks of one time segment form one cluster
    A = J.T @ J
    w, V = np.linalg.eigh(A)
    keep = w > 1e-12 * max(float(w[-1]), 1e-300)
    A_half = (V[:, keep] * np.sqrt(w[keep])) @ V[:, keep].T  # A^1/2 and A^-1/2 on A's range
    A_mhalf = (V[:, keep] / np.sqrt(w[keep])) @ V[:, keep].T
    scores = []
    per_log = [2 * len(d.segs) for d in prob.datas]
    i = 0
    for n in per_log:
        blocks = slices[i : i + n]
        half_n = n // 2
        for j in range(half_n):
            Js = np.vstack([J[blocks[j]], J[blocks[half_n + j]]])
            rs = np.concatenate([r[blocks[j]], r[blocks[half_n + j]]])
            scores.append(_jackknife_score(Js.T @ rs, Js.T @ Js, A_half, A_mhalf))
        i += n
    S = np.array(scores)
    G = max(n_seg, 2)
    cov_cl = ((G - 1) / G) * A_inv @ (S.T @ S) @ A_inv
    se_cl = np.sqrt(np.maximum(np.diag(cov_cl), 0.0))
    # degrees of freedom: the segments that step the input identifying each parameter
    dof_cl = np.array([max(g, 2) - 1 for g in _informative_segments(prob, J.shape[1])])
    half_cl = stdtrit(dof_cl, 0.975) * se_cl
    wider = half_cl >= half_lin
    return Intervals(
        se=np.where(wider, se_cl, se_lin),
        half=np.where(wider, half_cl, half_lin),
        method=tuple(METHOD_CLUSTER if w else METHOD_LINEAR for w in wider),
        residual_autocorr=rho,
    )


def _jackknife_score(g: np.ndarray, A_s: np.ndarray, A_half: np.ndarray, A_mhalf: np.ndarray) -> np.ndarray:
    """Leave-one-segment-out score (I - A_s A^-1)^-1 g = J_s^T (I - H_ss)^-1 r_s.

    The segment's leverages (eigenvalues of A^-1/2 A_s A^-1/2) are capped at
    MAX_LEVERAGE: a segment that alone identifies a direction would make the
    correction unbounded.
    """
    lev, U = np.linalg.eigh(A_mhalf @ A_s @ A_mhalf)
    lev = np.clip(lev, 0.0, MAX_LEVERAGE)
    inv = A_half @ (U / (1.0 - lev)) @ U.T @ A_mhalf
    return inv @ g


def _informative_segments(prob: Problem, n_theta: int) -> list[int]:
    """Per parameter, the number of segments with a step of the input that identifies it."""
    counts = dict.fromkeys(NEEDS_INPUT, 0)
    for d in prob.datas:
        for seg in d.segments:
            for col in {e.input for e in seg.steps}:
                counts[col] += 1
    total = sum(len(d.segs) for d in prob.datas)
    out = []
    for i in range(n_theta):
        name = PARAM_NAMES[i] if i < len(PARAM_NAMES) else ""
        col = next((c for c, names in NEEDS_INPUT.items() if name in names), None)
        out.append(counts[col] if col and counts[col] else total)
    return out
