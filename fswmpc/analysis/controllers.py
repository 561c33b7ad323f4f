"""Frequency-domain figures of merit of each controller: margins, sensitivity peak, bandwidth.

Every loop is analysed loop-at-a-time: it is broken at the plant input of its own command
(w* for the temperature loop, z* for the force loop) with the other loop closed, so what the
other loop does through the coupling and the decoupling is in the figure. With the recipe's
K_pZ = 0 nothing runs from w* back to the force, and the paper's law gives exactly its SISO
margins (Kc_T/s x eq. (7), Kc_F/s x eq. (8)).

Two evaluations, named in every result:

* ``continuous`` -- the controller's continuous-time law on the plant (7)-(8) with exact delays
  exp(-j w Td) (no Pade): the paper's law Kc/s, and the Smith predictor with its two models
  inside (the whole model, and the model with each delay cut to one control period), sampling
  left out as in the paper's own analysis;
* ``sampled`` -- the discrete controller as it runs at the control period (the linear law of
  :mod:`fswmpc.robustness.linear`: integrators, predictor models, the MPC's Kalman filter and
  unconstrained first move) against the exactly sampled plant (zero-order hold, fractional
  delays exact, :func:`fswmpc.models.discrete.discretize`), evaluated on the unit circle
  z = exp(j w Ts) up to the Nyquist frequency. The MPC exists only in this form.

Margins: gain margin the smallest 1/|L| at a phase crossing of an odd multiple of -180 deg,
phase margin the smallest angular distance of L to -180 deg at a unity-gain crossing (lead or
lag: a loop crossing unity gain at +90 deg is 90 deg from the critical point, not -90);
Ms = max |1/(1 + L)|; the bandwidth is the lowest frequency where |L/(1 + L)| falls to -3 dB. ``stable`` comes from the
eigenvalues of the whole sampled closed loop (both loops closed), not from the margins.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from fswmpc.analysis import N_GRID, W_MAX, W_MIN
from fswmpc.process import frequency_response
from fswmpc.recipe import Recipe

LOOPS = ("temperature", "force")
#: integral_ff: the paper's law with a set-point feedforward outside the loop, so its loops are the law's.
CONTROLLERS = ("integral", "integral_ff", "smith", "mpc")


@dataclass(frozen=True)
class LoopFigures:
    """Figures of merit of one loop (broken at its command, the other loop closed)."""

    loop: str
    gain_margin_db: float
    phase_margin_deg: float
    crossover_hz: float
    phase_crossover_hz: float
    ms: float  # sensitivity peak max |1/(1+L)|
    ms_hz: float
    bandwidth_hz: float

    def as_dict(self) -> dict:
        d = asdict(self)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


@dataclass(frozen=True)
class ControllerFigures:
    """One controller's loops in one evaluation, with the closed loop's stability."""

    controller: str
    evaluation: str  # "continuous" or "sampled"
    loops: dict[str, LoopFigures]
    stable: bool
    spectral_radius: float
    response: dict = field(default_factory=dict, repr=False, compare=False)  # loop -> callable L(w rad/s)
    w_max: float = W_MAX

    def as_dict(self) -> dict:
        return {
            "controller": self.controller,
            "evaluation": self.evaluation,
            "stable": self.stable,
            "spectral_radius": self.spectral_radius,
            "loops": {k: v.as_dict() for k, v in self.loops.items()},
        }


# ------------------------------------------------------------------ generic margins
def _roots(f, w: np.ndarray, values: np.ndarray) -> list[float]:
    idx = np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)
    return [brentq(f, w[i], w[i + 1], xtol=1e-12, rtol=1e-12) for i in idx]


def loop_figures(L, name: str, w_max: float = W_MAX) -> LoopFigures:
    """Margins, Ms and bandwidth of a loop given by its response ``L(w)`` (complex, w in rad/s).

    The phase is unwrapped on a dense logarithmic grid (steps far below pi up to ``w_max``) and
    each crossing refined by Brent's method on the response itself.
    """
    w = np.logspace(math.log10(W_MIN), math.log10(w_max), N_GRID)
    Lw = L(w)
    phase = np.unwrap(np.angle(Lw))

    def ph(x: float) -> float:  # unwrapped phase at x, continued from the nearest grid point
        i = min(int(np.searchsorted(w, x)), len(w) - 1)
        return float(phase[i] + np.angle(L(np.array([x]))[0] / Lw[i]))

    def logmag(x: float) -> float:
        return float(np.log(abs(L(np.array([x]))[0])))

    wc = _roots(logmag, w, np.log(np.abs(Lw)))
    w180: list[float] = []
    top = math.floor((phase.max() + math.pi) / (2 * math.pi))
    for k in range(top, math.floor((phase.min() + math.pi) / (2 * math.pi)) - 1, -1):
        level = -math.pi + 2 * math.pi * k
        w180 += _roots(lambda x, lv=level: ph(x) - lv, w, phase - level)
    if w180:
        mags = np.abs(L(np.array(w180)))
        i = int(np.argmax(mags))
        gm, wpc = float(-20 * np.log10(mags[i])), w180[i]
    else:
        gm, wpc = math.inf, math.nan
    if wc:
        pms = [abs((math.degrees(ph(x)) + 360.0) % 360.0 - 180.0) for x in wc]
        j = int(np.argmin(pms))
        pm, wgc = pms[j], wc[j]
    else:
        pm, wgc = math.inf, math.nan
    S = np.abs(1.0 / (1.0 + Lw))
    i = int(np.argmax(S))
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)]
    r = minimize_scalar(lambda x: -abs(1.0 / (1.0 + L(np.array([x]))[0])), bounds=(lo, hi), method="bounded")
    ms, wms = (float(-r.fun), float(r.x)) if -r.fun > S[i] else (float(S[i]), float(w[i]))
    T = np.abs(Lw / (1.0 + Lw)) - 1 / math.sqrt(2)

    def t_ex(x: float) -> float:
        Lx = L(np.array([x]))[0]
        return float(abs(Lx / (1 + Lx)) - 1 / math.sqrt(2))

    down = [x for x in _roots(t_ex, w, T) if t_ex(x * 1.0001) < 0]
    bw = down[0] if down else math.nan
    return LoopFigures(
        name, gm, float(pm), wgc / (2 * math.pi), wpc / (2 * math.pi), ms, wms / (2 * math.pi), bw / (2 * math.pi)
    )


def loop_at_a_time(Li: np.ndarray, i: int) -> np.ndarray:
    """Loop i of the input loop matrix Li (..., 2, 2) with the other loop closed.

    With u = -Li u around the loop, breaking input i and closing input j gives
    L = Li_ii - Li_ij Li_ji / (1 + Li_jj).
    """
    j = 1 - i
    return Li[..., i, i] - Li[..., i, j] * Li[..., j, i] / (1.0 + Li[..., j, j])


# ------------------------------------------------------------------ continuous laws
def _decoupling_matrix(gains) -> np.ndarray:
    """(w*, z*) = M (u_T, u_F): w* = u_T - Khat_W z*, z* = u_F - Khat_Z w*."""
    return np.linalg.inv(np.array([[1.0, gains.Khat_W], [gains.Khat_Z, 1.0]]))


def continuous_input_loops(recipe: Recipe, controller: str, w: np.ndarray) -> np.ndarray:
    """Li(jw) = K(jw) P(jw), shape (len(w), 2, 2), for u = -K y: the integral law (``integral``)
    or the same law on Smith-corrected errors (``smith``), exact delays throughout."""
    from fswmpc.controllers.smith import delay_free_params

    if controller not in ("integral", "integral_ff", "smith"):
        raise KeyError(f"no continuous-time law for {controller!r}")
    g = recipe.controller(controller)
    w = np.atleast_1d(np.asarray(w, float))
    P = frequency_response(recipe.model, w)
    C = np.zeros((len(w), 2, 2), complex)
    C[:, 0, 0], C[:, 1, 1] = g.Kc_T / (1j * w), g.Kc_F / (1j * w)
    K = _decoupling_matrix(g) @ C  # u = -K e_y
    if controller == "smith":
        # e = r - (y - Gm u + Gf u): u = -K (y + (Gf - Gm) u) -> u = -(I + K (Gf - Gm))^-1 K y
        Gf = frequency_response(delay_free_params(recipe.model, recipe.control_period_s), w)
        K = np.linalg.solve(np.eye(2) + K @ (Gf - P), K)
    return K @ P


# ------------------------------------------------------------------ sampled laws
@dataclass(frozen=True)
class DiscreteLaw:
    """u(k) = Cc xc(k) + Dc y(k), xc(k+1) = Ac xc(k) + Bc y(k): a controller's linear law."""

    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray


def discrete_law(recipe: Recipe, controller: str) -> tuple[DiscreteLaw, object, float]:
    """The controller's law read off its linear closed loop around the recipe's own model.

    :func:`fswmpc.robustness.linear.closed_loop` stacks [plant; controller] states with the
    measurement noise as input, where the controller reads y + v: so the controller's input
    matrix is the noise input of its rows, and its command is what the plant's rows receive.
    Both identities are checked against the closed loop's plant columns.
    Returns (law, the sampled plant, the closed loop's spectral radius).
    """
    from fswmpc.models.discrete import discretize
    from fswmpc.robustness.linear import closed_loop

    Ts = recipe.control_period_s
    cl = closed_loop(recipe, controller, recipe.model, (True, True))
    pm = discretize(recipe.model, Ts)
    n = pm.nx
    Bp = np.linalg.pinv(pm.B)
    law = DiscreteLaw(cl.A[n:, n:], cl.B_noise[n:], Bp @ cl.A[:n, n:], Bp @ cl.B_noise[:n])
    # the loop must be plant + this law and nothing else
    assert np.allclose(cl.A[:n, :n], pm.A + pm.B @ law.Dc @ pm.C, atol=1e-9 * max(1.0, np.abs(cl.A).max()))
    assert np.allclose(cl.A[n:, :n], law.Bc @ pm.C, atol=1e-9 * max(1.0, np.abs(cl.A).max()))
    assert np.allclose(pm.B @ law.Cc, cl.A[:n, n:], atol=1e-9 * max(1.0, np.abs(cl.A).max()))
    radius = float(np.abs(np.linalg.eigvals(cl.A)).max())
    return law, pm, radius


def _ss_response(A, B, C, D, z: np.ndarray) -> np.ndarray:
    eye = np.eye(A.shape[0])
    out = np.empty((len(z), C.shape[0], B.shape[1]), complex)
    for k, zk in enumerate(z):
        out[k] = C @ np.linalg.solve(zk * eye - A, B) + D
    return out


def sampled_input_loops(law: DiscreteLaw, pm, Ts: float, w: np.ndarray) -> np.ndarray:
    """Li(e^{jwTs}) = -K(z) G(z) for u = K y: the discrete law against the exactly sampled plant."""
    z = np.exp(1j * np.atleast_1d(np.asarray(w, float)) * Ts)
    G = _ss_response(pm.A, pm.B, pm.C, np.zeros((2, 2)), z)
    K = _ss_response(law.Ac, law.Bc, law.Cc, law.Dc, z)
    return -K @ G


# ------------------------------------------------------------------ per controller
def controller_figures(recipe: Recipe, controller: str, evaluation: str | None = None) -> ControllerFigures:
    """Both loops of ``controller`` (one of :data:`CONTROLLERS`) on the recipe's own model.

    ``evaluation`` defaults to ``continuous`` for the integral and Smith laws and ``sampled``
    for the MPC (which has no continuous form).
    """
    if controller not in CONTROLLERS:
        raise KeyError(f"no frequency analysis for controller {controller!r}; choose from {', '.join(CONTROLLERS)}")
    evaluation = evaluation or ("sampled" if controller == "mpc" else "continuous")
    Ts = recipe.control_period_s
    law, pm, radius = discrete_law(recipe, controller)
    if evaluation == "continuous":
        if controller == "mpc":
            raise ValueError("the MPC is discrete: evaluate it 'sampled'")
        w_max = W_MAX

        def Li(w):
            return continuous_input_loops(recipe, controller, w)
    elif evaluation == "sampled":
        w_max = 0.999 * math.pi / Ts

        def Li(w):
            return sampled_input_loops(law, pm, Ts, w)
    else:
        raise ValueError(f"evaluation must be 'continuous' or 'sampled', not {evaluation!r}")
    responses = {name: (lambda w, i=i: loop_at_a_time(Li(w), i)) for i, name in enumerate(LOOPS)}
    loops = {name: loop_figures(responses[name], name, w_max) for name in LOOPS}
    return ControllerFigures(controller, evaluation, loops, radius < 1.0 - 1e-9, radius, responses, w_max)
