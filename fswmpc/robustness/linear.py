"""Linear closed-loop stability of each controller against a plant that is not its model.

Each controller's law, without bounds and rate limits, is a discrete linear system
from the measured outputs (T, F) to the commands (w*, z*) at the control period.
Closed around the plant's discrete model (:func:`fswmpc.models.discrete.discretize`,
fractional delays exact), the loop is stable when every eigenvalue lies inside the
unit circle. This is what "stable" means in a robustness sweep: it does not depend on
a scenario's disturbances or on how long a simulation runs, and a slowly growing
oscillation that a 40 s run would not show is still found.

What it leaves out (the simulations keep them): the robot's 10 Hz update tick and the
revolution-average filter (both inside Table 1's whole-cell delays, which the model
keeps), bounds and rate limits (they can only bound a divergence, not cause stability),
and the force softening near the solidus.

An open loop's command is held: its integrator (or the MPC's held channel) gives an
exact eigenvalue 1 that says nothing about stability and is removed.

The same closed loop, with the sensors' noise as its input (:func:`noise_gains`), says
how much of that noise a controller passes on to the process's own T and F: the price
of a faster loop at the noise level.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from fswmpc.models.discrete import DiscreteModel, discretize
from fswmpc.recipe import ModelParams, Recipe

#: A loop counts as stable when its spectral radius is below this.
STABLE_RADIUS = 1.0 - 1e-9


@dataclass(frozen=True)
class LinearVerdict:
    """Spectral radius and the least damped oscillatory mode of a closed loop."""

    radius: float
    damping: float  # damping ratio of the least damped oscillatory mode (1.0 if none)
    freq_hz: float  # its frequency

    @property
    def stable(self) -> bool:
        return self.radius < STABLE_RADIUS


@functools.lru_cache(maxsize=512)
def _discrete(model: ModelParams, Ts: float) -> DiscreteModel:
    """``discretize`` once per plant: sweeps and tuning ask for the same plants again and again
    (the returned arrays are shared: read only)."""
    return discretize(model, Ts)


def _decoupling(gains, loops: tuple[bool, bool]) -> np.ndarray:
    """(dw, dz) = M (u_T, u_F): the integral law's own command map (its static decoupling; an open
    loop's command held at its program, a constant, so no deviation), read off the law itself."""
    from fswmpc.controllers.integral import DecoupledIntegral

    law = DecoupledIntegral(gains, 1.0)
    law.start(0.0, 0.0)
    M = np.zeros((2, 2))
    for j in (0, 1):
        law.u_T, law.u_F = float(j == 0), float(j == 1)
        M[:, j] = law.command(None if loops[0] else 0.0, None if loops[1] else 0.0)
    return M


@dataclass(frozen=True)
class ClosedLoop:
    """x+ = A x + B_noise v, y_process = C_process x: a controller closed around a plant, with the
    measurement noise v = (T, F) where the controller reads the measured outputs."""

    A: np.ndarray
    B_noise: np.ndarray
    C_process: np.ndarray


def _integral_loop(recipe: Recipe, name: str, plant: ModelParams, loops: tuple[bool, bool]) -> ClosedLoop:
    """Closed loop of the integral law (``smith``: on Smith-corrected errors) around ``plant``."""
    from fswmpc.controllers.smith import delay_free_params

    Ts = recipe.control_period_s
    gains = recipe.controller(name)
    G = Ts * np.diag([gains.Kc_T if loops[0] else 0.0, gains.Kc_F if loops[1] else 0.0])
    Mdec = _decoupling(gains, loops)
    pm = _discrete(plant, Ts)
    blocks = [(pm.A, pm.B, -pm.C)]  # (A, B, contribution to the error e = r - y_corrected)
    if name == "smith":
        md = _discrete(recipe.model, Ts)
        mf = _discrete(delay_free_params(recipe.model, Ts), Ts)
        blocks += [(md.A, md.B, md.C), (mf.A, mf.B, -mf.C)]
    sizes = [b[0].shape[0] for b in blocks]
    n = sum(sizes) + 2
    E = np.zeros((2, n))  # error at step k as a function of [x..., s(k-1)]
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    i = 0
    for (Ab, Bb, Eb), size in zip(blocks, sizes, strict=True):
        A[i : i + size, i : i + size] = Ab
        B[i : i + size] = Bb
        E[:, i : i + size] = Eb
        i += size
    S = np.zeros((2, n))  # integrators after this step's update: s(k) = s(k-1) + G e(k)
    S[:, i:] = np.eye(2)
    S += G @ E
    U = Mdec @ S  # command u(k)
    Acl = A + B @ U
    Acl[i:, :] = S
    Sv = -G  # the integrators' update per unit of measurement noise (it enters the error as -v)
    Bn = B @ Mdec @ Sv
    Bn[i:] = Sv
    Cp = np.zeros((2, n))
    Cp[:, : sizes[0]] = pm.C
    return ClosedLoop(Acl, Bn, Cp)


def _mpc_loop(recipe: Recipe, plant: ModelParams, loops: tuple[bool, bool], name: str = "mpc") -> ClosedLoop:
    """Plant + Kalman filter(s) + the MPC's unconstrained law (the QP's first move, linear in its parameters).

    The multi-stage MPC (``mpc_robust``, or ``robust = "multistage"``) has one filter per scenario,
    each driven by the measured outputs and the command sent: all of them are states of the loop.
    """
    from fswmpc.controllers.mpc import build_qp, scenario_set
    from fswmpc.controllers.mpc.scenarios import scenario_observer_gains

    Ts = recipe.control_period_s
    prm = recipe.controller(name)
    sc = scenario_set(recipe, prm)
    qp = build_qp(recipe.model, prm, recipe.limits, Ts, *loops, sc if len(sc) > 1 else None)
    gains = scenario_observer_gains(sc.plants, prm, Ts)
    P = qp.P.toarray()
    P = P + np.triu(P, 1).T
    Mq = qp.M[: qp.n] if isinstance(qp.M, np.ndarray) else qp.M[: qp.n].toarray()
    G = -np.linalg.solve(P, Mq)  # unconstrained optimum w = G p (+ const)
    lay = qp.layout
    Fx, Fu = np.zeros((2, lay.nxa)), np.zeros((2, 2))
    for ch in (0, 1):
        if qp.first[ch] is not None:
            Fx[ch] = G[qp.first[ch]][lay.xa] * qp.scale[ch]
            Fu[ch] = G[qp.first[ch]][lay.u_prev] * qp.scale[ch]
    pm = _discrete(plant, Ts)
    npl, na, S = pm.nx, gains[0][0].nx, len(gains)
    N = npl + S * na + 2
    ip, iu = slice(0, npl), slice(npl + S * na, N)
    ih = [slice(npl + s * na, npl + (s + 1) * na) for s in range(S)]
    # corrected estimate s = Xp_s x_plant + Xh_s x_prior_s; command = Up x + sum Uh_s xh_s + Uu u_prev
    Xp = [K @ pm.C for _, K in gains]
    Xh = [np.eye(na) - K @ aug.C for aug, K in gains]
    Fs = [Fx[:, lay.xa_of(s)] for s in range(S)]
    Up = sum(F @ X for F, X in zip(Fs, Xp, strict=True))
    Uh = [F @ X for F, X in zip(Fs, Xh, strict=True)]
    Uu = np.eye(2) + Fu
    A = np.zeros((N, N))
    A[ip, ip], A[ip, iu] = pm.A + pm.B @ Up, pm.B @ Uu
    A[iu, ip], A[iu, iu] = Up, Uu
    for s, (aug, _) in enumerate(gains):
        A[ip, ih[s]] = pm.B @ Uh[s]
        A[iu, ih[s]] = Uh[s]
        A[ih[s], ip] = aug.A @ Xp[s] + aug.B @ Up
        A[ih[s], iu] = aug.B @ Uu
        for r in range(S):
            A[ih[s], ih[r]] = aug.B @ Uh[r] + (aug.A @ Xh[s] if r == s else 0.0)
    # measurement noise v: it enters every filter's correction where the plant's outputs C x do
    Uv = sum(F @ K for F, (_, K) in zip(Fs, gains, strict=True))
    Bn = np.zeros((N, 2))
    Bn[ip], Bn[iu] = pm.B @ Uv, Uv
    for s, (aug, K) in enumerate(gains):
        Bn[ih[s]] = aug.A @ K + aug.B @ Uv
    Cp = np.zeros((2, N))
    Cp[:, ip] = pm.C
    return ClosedLoop(A, Bn, Cp)


def closed_loop(recipe: Recipe, controller: str, plant: ModelParams, loops: tuple[bool, bool]) -> ClosedLoop:
    """``controller`` (tuned on ``recipe.model``) closed around ``plant``, with its noise input."""
    if controller in ("integral", "smith", "integral_ff"):  # integral_ff: the set-point path is outside the loop
        return _integral_loop(recipe, controller, plant, loops)
    if controller in ("mpc", "mpc_robust", "nmpc"):  # nmpc: below the soften onset its cost is the MPC's
        return _mpc_loop(recipe, plant, loops, controller)
    raise KeyError(f"no linear law for controller {controller!r}")


def closed_loop_eigenvalues(
    recipe: Recipe, controller: str, plant: ModelParams, loops: tuple[bool, bool] = (True, True)
) -> np.ndarray:
    """Eigenvalues of ``controller`` (tuned on ``recipe.model``) closed around ``plant``."""
    if not any(loops):
        return np.zeros(0)
    ev = np.linalg.eigvals(closed_loop(recipe, controller, plant, loops).A)
    if not all(loops):  # the held channel's exact eigenvalue 1
        i = int(np.argmin(np.abs(ev - 1.0)))
        if abs(ev[i] - 1.0) < 1e-8:
            ev = np.delete(ev, i)
    return ev


def noise_gains(
    recipe: Recipe, controller: str, plant: ModelParams, loops: tuple[bool, bool] = (True, True)
) -> np.ndarray:
    """What the loop makes of the sensors' noise: ``g[i, j]`` is the rms of the process's output i
    (T, F) per unit rms of white noise on measured output j, sample to sample at the control period
    (the revolution-averaged noise). inf if the loop is unstable.

    This is why a faster loop's process error is larger at the noise level: the force loop that
    rejects a surface ramp within a second also moves z* on the force sensor's noise. (What the
    revolution average leaves of the spindle-frequency ripple is not white: it sits near a third
    of the control rate, where a slow loop passes less than this figure says.)
    """
    cl = closed_loop(recipe, controller, plant, loops)
    # X = sum_k A^k Q A'^k by doubling (an open loop's held command, eigenvalue 1, is not driven by
    # the noise, so it adds nothing; a Lyapunov solver would call that A singular)
    b = cl.B_noise.T
    A, X = cl.A.copy(), b[:, :, None] * b[:, None, :]  # (noise input, n, n): one Q = b b' per input
    for _ in range(40):
        if not np.all(np.isfinite(A)) or np.abs(A).max() > 1e12:
            return np.full((2, 2), math.inf)
        step = A @ X @ A.T
        X = X + step
        A = A @ A
        if np.abs(step).max() <= 1e-13 * max(np.abs(X).max(), 1e-300):
            break
    else:
        return np.full((2, 2), math.inf)
    out = np.einsum("in,jnm,im->ij", cl.C_process, X, cl.C_process)
    return np.sqrt(np.maximum(out, 0.0))


def least_damping(ev: np.ndarray, Ts: float) -> tuple[float, float]:
    """(damping ratio, frequency Hz) of the least damped oscillatory mode; (1, 0) if there is none."""
    osc = ev[(np.abs(np.angle(ev)) > 0.02) & (np.abs(ev) > 1e-9)]
    if len(osc) == 0:
        return 1.0, 0.0
    s = np.log(osc) / Ts
    zeta = -s.real / np.abs(s)
    i = int(np.argmin(zeta))
    return float(zeta[i]), float(abs(s[i].imag) / (2 * np.pi))


def linear_verdict(
    recipe: Recipe, controller: str, plant: ModelParams, loops: tuple[bool, bool] = (True, True)
) -> LinearVerdict:
    ev = closed_loop_eigenvalues(recipe, controller, plant, loops)
    if len(ev) == 0:
        return LinearVerdict(0.0, 1.0, 0.0)
    zeta, f = least_damping(ev, recipe.control_period_s)
    return LinearVerdict(float(np.abs(ev).max()), zeta, f)
