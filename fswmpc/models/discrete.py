"""Discrete-time forms of the process model, delays included exactly.

* :func:`zoh_delayed` -- zero-order-hold discretisation of a block with an
  input delay that need not be a whole number of samples (modified z-transform:
  the delay d = m Ts + f splits the held input between u(k-m) and u(k-m-1)).
* :class:`DelayedBlock` -- one SISO block advanced many samples at a time by
  precomputed chunk matrices, used by the simulated cell at >= 1 kHz.
* :func:`discretize` -- the coupled MIMO model (7)-(8) as one state-space
  system x+ = A x + B u + E d, y = C x + D u at the control sample time, with
  the delay lines as states; the prediction model of the MPC and observers.

The coupling signals (Kp_W F into the temperature input, Kp_Z T into the force
input) are sampled and held at Ts, which is exact when they are zero and well
below the model's accuracy at the control rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from fswmpc.process import force_state_space, temperature_state_space
from fswmpc.recipe import ModelParams


def _integrals(A: np.ndarray, B: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{At}, int_0^t e^{As} ds B) by one matrix exponential."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * t)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class ZOHDelayed:
    """x(k+1) = Phi x(k) + G0 u(k-m) + G1 u(k-m-1); y(k) = C x(k) + D u(k - m_out)."""

    Phi: np.ndarray
    G0: np.ndarray
    G1: np.ndarray
    C: np.ndarray
    D: np.ndarray
    m: int
    frac_s: float

    @property
    def m_out(self) -> int:
        """Lag of the input that the feedthrough term sees."""
        return self.m + (1 if self.frac_s > 0 else 0)

    @property
    def history(self) -> int:
        """How many past inputs the block needs (u(k-1) .. u(k-history))."""
        return self.m + (1 if self.frac_s > 0 else 0)


def zoh_delayed(A, B, C, D, Ts: float, delay_s: float) -> ZOHDelayed:
    """Exact ZOH discretisation of (A, B, C, D) with input delay ``delay_s``."""
    if delay_s < 0:
        raise ValueError(f"delay must be >= 0, got {delay_s}")
    m = int(math.floor(delay_s / Ts + 1e-9))
    f = delay_s - m * Ts
    if f < 1e-9 * Ts:
        f = 0.0
    Phi, G_full = _integrals(A, B, Ts)
    if f == 0.0:
        G0, G1 = G_full, np.zeros_like(G_full)
    else:
        Phi_a, G0 = _integrals(A, B, Ts - f)
        _, Gf = _integrals(A, B, f)
        G1 = Phi_a @ Gf
    return ZOHDelayed(Phi, G0, G1, np.asarray(C, float), np.asarray(D, float), m, f)


class DelayedBlock:
    """A SISO block with input delay, advanced in chunks at the plant rate.

    The caller keeps the whole input history ``u`` (one array for the run) and
    asks for outputs over [k0, k0+n); the block needs u only up to k0+n-1-m, so
    a chunk may be at most ``max_chunk`` samples long. A chunk of n samples is
    two small matrix products with matrices built once per chunk length:
    y = O x0 + M u_seg and x_next = P x0 + R u_seg with u_seg = u[k0-m-1 : k0-m+n].
    """

    _CACHE_SIZES = 32

    def __init__(self, A, B, C, D, Ts: float, delay_s: float):
        self.z = zoh_delayed(A, B, C, D, Ts, delay_s)
        self.n = self.z.Phi.shape[0]
        self.state = np.zeros(self.n)
        self._mats: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}

    @property
    def max_chunk(self) -> int:
        """Longest chunk whose inputs are already in the history (the whole-sample delay)."""
        return self.z.m

    def reset(self, x0: np.ndarray | None = None) -> None:
        self.state = np.zeros(self.n) if x0 is None else np.asarray(x0, float).copy()

    def steady_state(self, u0: float) -> None:
        """Put the block at rest for a constant input u0."""
        x = np.linalg.solve(np.eye(self.n) - self.z.Phi, (self.z.G0 + self.z.G1).ravel() * u0)
        self.reset(x)

    def chunk_matrices(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(O, M, P, R) of a chunk of ``n`` samples (class docstring): the batched simulator stacks
        them over its draws to advance every plant by the same recursion."""
        return self._matrices(n)

    def _matrices(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        mats = self._mats.get(n)
        if mats is not None:
            return mats
        z = self.z
        Phi, G0, G1 = z.Phi, z.G0.ravel(), z.G1.ravel()
        C = z.C.ravel()
        powers = np.empty((n + 1, self.n, self.n))
        powers[0] = np.eye(self.n)
        for j in range(1, n + 1):
            powers[j] = powers[j - 1] @ Phi
        O = np.einsum("i,jik->jk", C, powers[:n])  # rows C Phi^j
        h0 = O @ G0  # h0[j] = C Phi^j G0
        h1 = O @ G1
        # y(k0+j) collects inputs i < j: G0 u0_i (column i+1) and G1 u1_i (column i), lag j-1-i
        lag = np.subtract.outer(np.arange(n), np.arange(n)) - 1
        causal = lag >= 0
        lag = np.where(causal, lag, 0)
        M = np.zeros((n, n + 1))  # columns: u[k0-m-1], u[k0-m], ..., u[k0-m+n-1]
        M[:, 1:] += np.where(causal, h0[lag], 0.0)
        M[:, :-1] += np.where(causal, h1[lag], 0.0)
        d = float(z.D.ravel()[0])
        if z.m_out == z.m:
            M[np.arange(n), np.arange(1, n + 1)] += d
        else:
            M[np.arange(n), np.arange(n)] += d
        P = powers[n]
        R = np.zeros((self.n, n + 1))  # x(k0+n) = P x0 + R u_seg
        R[:, 1:] += (powers[n - 1 :: -1] @ G0).T
        R[:, :-1] += (powers[n - 1 :: -1] @ G1).T
        mats = (O, M, P, R)
        if len(self._mats) >= self._CACHE_SIZES:
            self._mats.pop(next(iter(self._mats)))
        self._mats[n] = mats
        return mats

    def advance(self, u: np.ndarray, k0: int, n: int) -> np.ndarray:
        """Outputs y(k0) .. y(k0+n-1); u is the full input history array."""
        m = self.z.m
        if n > m:
            raise ValueError(f"chunk of {n} samples exceeds the block delay of {m} samples")
        if k0 - m - 1 < 0:
            raise ValueError("input history too short: pad the history by the block delay + 1")
        O, M, P, R = self._matrices(n)
        seg = u[k0 - m - 1 : k0 - m + n]
        x0 = self.state
        y = O @ x0 + M @ seg
        self.state = P @ x0 + R @ seg
        return y


@dataclass(frozen=True)
class DiscreteModel:
    """Coupled model at sample time Ts with delay lines as states.

    x+ = A x + B u + E d ; y = C x + D u, where u = [w*, z*] (rpm, mm), d = the
    same-unit input disturbances [d_w, d_z], y = [T, F] (degC, N), all deviations.
    ``state_names`` documents the ordering.
    """

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Ts: float
    state_names: tuple[str, ...]

    @property
    def nx(self) -> int:
        return self.A.shape[0]


def discretize(model: ModelParams, Ts: float) -> DiscreteModel:
    """The MIMO model (7)-(8) at sample time ``Ts`` [s], delays as states."""
    if min(model.Td_T, model.Td_F) < Ts:
        raise ValueError(f"delays ({model.Td_T}, {model.Td_F} s) must be at least one sample ({Ts} s)")
    bT = zoh_delayed(*temperature_state_space(model), Ts, model.Td_T)
    bF = zoh_delayed(*force_state_space(model), Ts, model.Td_F)
    nT, nF = bT.Phi.shape[0], bF.Phi.shape[0]
    hT, hF = bT.history, bF.history
    # state: [xT (nT), xF (nF), uT(k-1..k-hT), uF(k-1..k-hF)]
    iT, iF = 0, nT
    iuT, iuF = nT + nF, nT + nF + hT
    nx = nT + nF + hT + hF
    names = ["x_T"] + [f"x_F{i}" for i in range(nF)]
    names += [f"uT_in[k-{j + 1}]" for j in range(hT)] + [f"uF_in[k-{j + 1}]" for j in range(hF)]

    def lagged(i0: int, lag: int, cur: np.ndarray) -> np.ndarray:
        """Row vector (over [x; u]) selecting the coupled input with ``lag``."""
        if lag == 0:
            return cur
        r = np.zeros(nx + 2)
        r[i0 + lag - 1] = 1.0
        return r

    # outputs as rows over z = [x; u]
    T_row = np.zeros(nx + 2)
    T_row[iT : iT + nT] = bT.C.ravel()
    F_row = np.zeros(nx + 2)
    F_row[iF : iF + nF] = bF.C.ravel()
    F_row[iuF + bF.m_out - 1] += bF.D.ravel()[0]  # m_out >= 1 since Td_F >= Ts
    # coupled inputs now: uT_in(k) = w + Kp_W F(k); uF_in(k) = z + Kp_Z T(k)
    uT_now = model.Kp_W * F_row.copy()
    uT_now[nx + 0] += 1.0
    uF_now = model.Kp_Z * T_row.copy()
    uF_now[nx + 1] += 1.0
    M = np.zeros((nx, nx + 2))
    M[iT : iT + nT, iT : iT + nT] = bT.Phi
    M[iT : iT + nT] += np.outer(bT.G0.ravel(), lagged(iuT, bT.m, uT_now))
    if bT.frac_s > 0:
        M[iT : iT + nT] += np.outer(bT.G1.ravel(), lagged(iuT, bT.m + 1, uT_now))
    M[iF : iF + nF, iF : iF + nF] = bF.Phi
    M[iF : iF + nF] += np.outer(bF.G0.ravel(), lagged(iuF, bF.m, uF_now))
    if bF.frac_s > 0:
        M[iF : iF + nF] += np.outer(bF.G1.ravel(), lagged(iuF, bF.m + 1, uF_now))
    # delay lines shift
    M[iuT] = uT_now
    for j in range(1, hT):
        M[iuT + j, iuT + j - 1] = 1.0
    M[iuF] = uF_now
    for j in range(1, hF):
        M[iuF + j, iuF + j - 1] = 1.0
    A, B = M[:, :nx], M[:, nx:]
    Cz = np.vstack([T_row, F_row])
    C, D = Cz[:, :nx], Cz[:, nx:]
    if np.any(np.abs(D) > 0):
        raise AssertionError("outputs have no direct feedthrough when delays >= Ts")
    return DiscreteModel(A, B, B.copy(), C, D, Ts, tuple(names))


class ModelRun:
    """A :class:`DiscreteModel` run from its origin by the inputs it is given (deviations): the Smith
    predictor's models, the feedforward's reference model, the supervisor's analytical redundancy."""

    def __init__(self, m: DiscreteModel):
        self.A = np.ascontiguousarray(m.A)
        self.B = np.ascontiguousarray(m.B)
        self.C = np.ascontiguousarray(m.C)
        self.x = np.zeros(m.nx)

    def reset(self) -> None:
        self.x[:] = 0.0

    def output(self) -> np.ndarray:
        return self.C @ self.x

    def advance(self, u: np.ndarray) -> None:
        self.x = self.A @ self.x + self.B @ u
