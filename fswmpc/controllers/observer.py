"""Disturbance model and steady-state Kalman filter for offset-free control.

The process model (:func:`fswmpc.models.discrete.discretize`) is augmented with
unmeasured input disturbances that enter like the commands (the scenarios'
``heat_rpm`` and ``surface_mm`` are of exactly that kind), each modelled as a
*drifting* signal: a level d that integrates a slope s,

    x+ = A x + B u + E d,    d+ = d + Ts s,    s+ = s,    y = C x.

A level-only (random-walk) model removes steady offsets after steps; the slope
state also removes the lasting error a ramp leaves (the surface ramps of
Fig. 23 and 27, the heat loss of Fig. 29), because a constant slope is then an
equilibrium of the estimator, not a persistent innovation. With one level per
measured output and a DC gain matrix that is invertible the augmented system
is observable (checked when the filter is built).

The filter runs in "current estimate" form every control period: correct the
prior with the measurement taken now, hand the estimate to the controller,
then predict with the command actually sent. Its gain is the stationary
Kalman gain, computed once (discrete algebraic Riccati equation), so a step
costs a few small matrix-vector products.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

from fswmpc.models.discrete import DiscreteModel


@dataclass(frozen=True)
class AugmentedModel:
    """x_a = [x (plant), d (input disturbance levels), s (their slopes)], y = C_a x_a."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Ts: float
    nx_plant: int
    n_dist: int
    state_names: tuple[str, ...]

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @property
    def level(self) -> slice:
        """Indices of the disturbance levels d (input units: rpm, mm)."""
        return slice(self.nx_plant, self.nx_plant + self.n_dist)

    @property
    def slope(self) -> slice:
        """Indices of the disturbance slopes s (input units per second)."""
        return slice(self.nx_plant + self.n_dist, self.nx_plant + 2 * self.n_dist)


def augment_input_disturbances(model: DiscreteModel) -> AugmentedModel:
    """The model with drifting input disturbances (level + slope per input) as states."""
    nx, nu = model.B.shape
    nd = model.E.shape[1]
    n = nx + 2 * nd
    A = np.zeros((n, n))
    A[:nx, :nx] = model.A
    A[:nx, nx : nx + nd] = model.E
    A[nx : nx + nd, nx : nx + nd] = np.eye(nd)
    A[nx : nx + nd, nx + nd :] = model.Ts * np.eye(nd)
    A[nx + nd :, nx + nd :] = np.eye(nd)
    B = np.zeros((n, nu))
    B[:nx] = model.B
    C = np.zeros((model.C.shape[0], n))
    C[:, :nx] = model.C
    inputs = ("w", "z")[:nd] if nd <= 2 else tuple(str(i) for i in range(nd))
    names = (*model.state_names, *(f"d_{i}" for i in inputs), *(f"s_{i}" for i in inputs))
    return AugmentedModel(A, B, C, model.Ts, nx, nd, names)


def kalman_gain(aug: AugmentedModel, meas_std: np.ndarray, level_std: np.ndarray, slope_std: np.ndarray) -> np.ndarray:
    """Stationary Kalman filter gain (current-estimate form) for an :class:`AugmentedModel`.

    Noise intensities are physical: ``meas_std`` per output (degC, N) for the
    revolution-averaged measurement, ``level_std`` per input in input units
    per sqrt(s) (how fast a disturbance level may wander) and ``slope_std`` in
    input units per s per sqrt(s) (how fast a ramp may change its rate).
    Everything else the model gets wrong is left for the disturbances to absorb.
    """
    Ts = aug.Ts
    n = aug.nx
    Q = np.zeros((n, n))
    Q[aug.level, aug.level] = np.diag(np.asarray(level_std, float) ** 2 * Ts)
    Q[aug.slope, aug.slope] = np.diag(np.asarray(slope_std, float) ** 2 * Ts)
    # A tiny floor keeps the Riccati equation well posed on the delay-line states.
    Q[: aug.nx_plant, : aug.nx_plant] += 1e-9 * np.eye(aug.nx_plant)
    R = np.diag(np.asarray(meas_std, float) ** 2)
    undetectable = "augmented disturbance model is not detectable from the measured outputs"
    try:
        P = solve_discrete_are(aug.A.T, aug.C.T, Q, R)  # prior covariance
    except (np.linalg.LinAlgError, ValueError):
        raise ValueError(undetectable) from None
    S = aug.C @ P @ aug.C.T + R
    K = np.linalg.solve(S, aug.C @ P).T  # x(k|k) = x(k|k-1) + K (y - C x(k|k-1))
    # The filter must converge: its error x(k+1|k) follows (A - A K C). A rank test on the model
    # itself (PBH) depends on the states' scaling; this does not.
    if max(abs(np.linalg.eigvals(aug.A - aug.A @ K @ aug.C))) >= 1.0:
        raise ValueError(undetectable)
    return K


class DisturbanceObserver:
    """Kalman filter with a fixed gain on an :class:`AugmentedModel` (see :func:`kalman_gain`).

    Per step: :meth:`correct` with the measurement taken now (gives x(k|k)),
    then :meth:`predict` with the command sent; a few small products each.
    """

    def __init__(self, aug: AugmentedModel, K: np.ndarray):
        if K.shape != (aug.nx, aug.C.shape[0]):
            raise ValueError(f"gain has shape {K.shape}, expected {(aug.nx, aug.C.shape[0])}")
        self.aug = aug
        self.K = np.ascontiguousarray(K)
        self._A = np.ascontiguousarray(aug.A)
        self._B = np.ascontiguousarray(aug.B)
        self._C = np.ascontiguousarray(aug.C)
        self.x_prior = np.zeros(aug.nx)
        self.x = np.zeros(aug.nx)
        self.innovation = np.zeros(aug.C.shape[0])

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Start at rest (or at ``x0``), e.g. at the operating point taken when the loop closes."""
        self.x_prior[:] = 0.0 if x0 is None else x0
        self.x[:] = self.x_prior

    def correct(self, y: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
        """Measurement update with ``y`` (deviations); outputs flagged invalid are not used.

        An invalid channel (sensor fault) gets zero innovation, i.e. the
        estimate for it runs on the model alone until the sensor recovers.
        """
        nu = self.innovation
        np.subtract(y, self._C @ self.x_prior, out=nu)
        if valid is not None:
            nu[~valid] = 0.0
        np.add(self.x_prior, self.K @ nu, out=self.x)
        return self.x

    def predict(self, u: np.ndarray) -> None:
        """Time update with the command sent this period (deviations)."""
        np.add(self._A @ self.x, self._B @ u, out=self.x_prior)
