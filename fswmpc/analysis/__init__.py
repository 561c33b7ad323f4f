"""Frequency-domain analysis with exact delays: margins, bandwidth, the Fig. 32 map.

All responses are evaluated as exp(-j w Td) times the rational part, with the
phase summed factor by factor (:class:`fswmpc.process.Factors`), so
crossings are found on a continuous phase and refined with Brent's method.
Results are objects with a ``stable`` flag callers check.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from fswmpc.process import Factors, force_factors, temperature_factors
from fswmpc.recipe import IntegralParams, ModelParams, Recipe

W_MIN, W_MAX, N_GRID = 1e-4, 1e3, 6000


def _grid() -> np.ndarray:
    return np.logspace(math.log10(W_MIN), math.log10(W_MAX), N_GRID)


def _crossings(f, w: np.ndarray, values: np.ndarray) -> list[float]:
    """Refined roots of f between grid points where ``values`` changes sign."""
    idx = np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)
    return [brentq(f, w[i], w[i + 1], xtol=1e-12, rtol=1e-12) for i in idx]


@dataclass(frozen=True)
class LoopAnalysis:
    """Margins of one loop L(jw) = controller x process, exact delay."""

    loop: str
    gain_margin_db: float
    phase_margin_deg: float
    crossover_hz: float
    phase_crossover_hz: float
    bandwidth_hz: float
    stable: bool

    def as_dict(self) -> dict:
        d = asdict(self)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def analyze_loop(L: Factors, name: str = "") -> LoopAnalysis:
    """Gain and phase margins, crossovers and closed-loop -3 dB bandwidth of L.

    Gain margin: smallest 1/|L| over all frequencies where the phase crosses an
    odd multiple of -180 deg. Phase margin: smallest 180 + phase over the gain
    crossovers. ``stable``: every phase crossing has |L| < 1 (Nyquist for an
    open loop without right-half-plane poles and a single gain crossover).
    """
    w = _grid()
    logmag = np.log(L.magnitude(w))
    phase = L.phase(w)
    wc_list = _crossings(lambda x: float(np.log(L.magnitude(np.array([x]))[0])), w, logmag)
    w180: list[float] = []
    levels = np.arange(-np.pi, phase.min() - np.pi, -2 * np.pi)
    for level in levels:
        w180 += _crossings(lambda x, lv=level: float(L.phase(np.array([x]))[0] - lv), w, phase - level)
    if w180:
        mags = L.magnitude(np.array(w180))
        i = int(np.argmax(mags))
        gm_db = float(-20 * np.log10(mags[i]))
        w_pc = w180[i]
    else:
        gm_db, w_pc = math.inf, math.nan
    if wc_list:
        pms = [(math.degrees(float(L.phase(np.array([x]))[0])) + 180.0 + 180.0) % 360.0 - 180.0 for x in wc_list]
        j = int(np.argmin(pms))
        pm, wc = pms[j], wc_list[j]
    else:
        pm, wc = math.inf, math.nan
    stable = not w180 or bool(np.all(L.magnitude(np.array(w180)) < 1.0))
    return LoopAnalysis(
        loop=name,
        gain_margin_db=gm_db,
        phase_margin_deg=float(pm),
        crossover_hz=wc / (2 * math.pi),
        phase_crossover_hz=w_pc / (2 * math.pi),
        bandwidth_hz=closed_loop_bandwidth(L) / (2 * math.pi),
        stable=stable,
    )


def closed_loop_bandwidth(L: Factors) -> float:
    """Lowest frequency [rad/s] where |L/(1+L)| falls 3 dB below its DC value (1 with integral action)."""
    w = _grid()

    def excess(x: float | np.ndarray) -> np.ndarray:
        Lj = L.response(np.atleast_1d(x))
        return np.abs(Lj / (1 + Lj)) - 1 / math.sqrt(2)

    vals = excess(w)
    roots = _crossings(lambda x: float(excess(x)[0]), w, vals)
    down = [r for r, i in zip(roots, range(len(roots)), strict=False) if excess(r * 1.0001)[0] < 0]
    return down[0] if down else math.nan


def integral_loops(model: ModelParams, gains: IntegralParams) -> dict[str, Factors]:
    """Open loops of the paper's controller: Kc_T/s x eq. (7), Kc_F/s x eq. (8)."""
    return {
        "temperature": temperature_factors(model).with_integrator(gains.Kc_T),
        "force": force_factors(model).with_integrator(gains.Kc_F),
    }


def analyze_paper_controller(recipe: Recipe) -> dict[str, LoopAnalysis]:
    """Margins of both loops of ``[controller.integral]`` on the recipe's ``[model]``."""
    loops = integral_loops(recipe.model, recipe.controller("integral"))
    return {name: analyze_loop(L, name) for name, L in loops.items()}


def closed_loop_response(L: Factors, f_hz: float | np.ndarray) -> np.ndarray:
    """Closed loop L/(1+L) at ``f_hz`` (complex): the set-point to output response of a single loop."""
    Lj = L.response(2 * math.pi * np.atleast_1d(np.asarray(f_hz, float)))
    return Lj / (1 + Lj)


@dataclass(frozen=True)
class Tracking:
    """Phase lag [deg] and magnitude ratio of an output behind a sinusoidal set-point."""

    lag_deg: float
    ratio: float

    @classmethod
    def of(cls, H: complex) -> Tracking:
        return cls(float(-math.degrees(np.angle(H))), float(abs(H)))


def combined_response(model: ModelParams, gains: IntegralParams, f_hz: float) -> np.ndarray:
    """2x2 closed loop of the combined controller with its static decoupling, eq. (7)-(8), at f_hz.

    Returns H with [T, F] = H @ [T*, F*] (complex, exact delays): w* = Kc_T/s e_T - Khat_W z*,
    z* = Kc_F/s e_F - Khat_Z w*, T = P_T (w* + Kp_W F), F = P_F (z* + Kp_Z T).
    """
    w = np.array([2 * math.pi * f_hz])
    P_T = complex(temperature_factors(model).response(w)[0])
    P_F = complex(force_factors(model).response(w)[0])
    C_T, C_F = gains.Kc_T / (1j * w[0]), gains.Kc_F / (1j * w[0])
    # unknowns x = [T, F, w*, z*]; A x = B [T*, F*]
    A = np.array(
        [
            [1, -P_T * model.Kp_W, -P_T, 0],
            [-P_F * model.Kp_Z, 1, 0, -P_F],
            [C_T, 0, 1, gains.Khat_W],
            [0, C_F, gains.Khat_Z, 1],
        ],
        complex,
    )
    B = np.array([[0, 0], [0, 0], [C_T, 0], [0, C_F]], complex)
    return np.linalg.solve(A, B)[:2]


def solve_for(metric, target: float, lo: float, hi: float) -> float | None:
    """The parameter value in [lo, hi] where ``metric(value) == target`` (Brent), or None if not bracketed."""
    a, b = metric(lo) - target, metric(hi) - target
    if not (math.isfinite(a) and math.isfinite(b)) or a * b > 0:
        return None
    return float(brentq(lambda x: metric(x) - target, lo, hi, xtol=1e-9, rtol=1e-9))


# ---------------------------------------------------------------- Fig. 32 map
@dataclass(frozen=True)
class CrossoverMap:
    """The integral force loop's stability limit per (delay, fn); shapes (len(delays_s), len(fn_hz)).

    ``limit_hz`` is what Fig. 32 maps: the critical gain in loop units, Kc_crit K_F / (2 pi) [Hz],
    the crossover of the loop's integral asymptote Kc K_F / s at the stability limit. It is as
    smooth as the critical gain. ``crossover_hz``, the lowest unity-gain crossing at the critical
    gain, is kept but not mapped: where the lightly damped resonance lifts |L| back above 1 it
    jumps between crossings (at fn 0.7 Hz from 0.727 to 0.393 Hz between 0.095 and 0.100 s of
    delay, while Kc_crit goes from 0.00350 to 0.00346 mm/(N s)).
    """

    delays_s: np.ndarray
    fn_hz: np.ndarray
    crossover_hz: np.ndarray  # lowest crossover at the critical gain [Hz]
    Kc_max: np.ndarray  # critical integral gain [mm/(N s)]
    limit_hz: np.ndarray  # Kc_max K_F / (2 pi) [Hz]

    def as_dict(self) -> dict:
        return {
            "delays_s": self.delays_s.tolist(),
            "fn_hz": self.fn_hz.tolist(),
            "limit_hz": _finite_or_none(self.limit_hz),
            "crossover_hz": _finite_or_none(self.crossover_hz),
            "Kc_max_mm_per_Ns": _finite_or_none(self.Kc_max),
        }


def _finite_or_none(a: np.ndarray) -> list:
    return [[float(v) if math.isfinite(v) else None for v in row] for row in a]


def max_stable_crossover(model: ModelParams) -> tuple[float, float]:
    """(critical Kc_F, crossover [Hz] at that gain) of an integral controller on eq. (8).

    The closed loop is stable for 0 < Kc < Kc_crit; the crossover frequency at
    Kc_crit is the largest a stable integral loop can reach.
    """
    L1 = force_factors(model).with_integrator(1.0)
    w = _grid()
    phase = L1.phase(w)
    w180: list[float] = []
    for level in np.arange(-np.pi, phase.min() - np.pi, -2 * np.pi):
        w180 += _crossings(lambda x, lv=level: float(L1.phase(np.array([x]))[0] - lv), w, phase - level)
    if not w180:
        return math.inf, math.inf
    Kc = float(1.0 / np.max(L1.magnitude(np.array(w180))))
    L = L1.scaled(Kc)
    logmag = np.log(L.magnitude(w))
    wc = _crossings(lambda x: float(np.log(L.magnitude(np.array([x]))[0])), w, logmag)
    return Kc, (wc[0] / (2 * math.pi) if wc else math.nan)


def integral_limit_hz(model: ModelParams) -> float:
    """Kc_crit K_F / (2 pi) [Hz]: the stability limit of an integral force loop on eq. (8) as the
    crossover of its integral asymptote (inf: no limit). The quantity Fig. 32 maps."""
    return max_stable_crossover(model)[0] * model.K_F / (2 * math.pi)


def map_axes(points, n_delays: int = 34, n_fn: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 32's default view: the paper's axes (delay 0-0.25 s, fn 1-4 Hz), widened to hold ``points``
    ((label, delay s, fn Hz), e.g. :func:`machine_points`) with a margin: delays linear, fn log."""
    d_hi = max(0.25, *(1.1 * d for _, d, _ in points))
    f_lo = min(1.0, *(0.9 * f for _, _, f in points))
    f_hi = max(4.0, *(1.1 * f for _, _, f in points))
    return np.linspace(0.0, round(d_hi, 3), n_delays), np.geomspace(round(f_lo, 3), round(f_hi, 3), n_fn)


def crossover_map(model: ModelParams, delays_s: np.ndarray, fn_hz: np.ndarray) -> CrossoverMap:
    """Fig. 32: the integral force loop's stability limit over delay and natural frequency.

    Only the two axes change: Td_F and fn_hz, with the force gain, damping ratio and zero of
    ``model`` kept. Where the phase never reaches -180 deg (no delay, high fn: the double zero's
    lead wins) an integral loop has no stability limit and the entry is inf.
    """
    delays_s = np.asarray(delays_s, float)
    fn_hz = np.asarray(fn_hz, float)
    out = np.zeros((len(delays_s), len(fn_hz)))
    kc = np.zeros_like(out)
    for i, d in enumerate(delays_s):
        for j, f in enumerate(fn_hz):
            cell = model.replace(Td_F=float(d), fn_hz=float(f))
            kc[i, j], out[i, j] = max_stable_crossover(cell)
    return CrossoverMap(delays_s, fn_hz, out, kc, kc * model.K_F / (2 * math.pi))


#: The shipped recipe of the stiff machine Fig. 32 compares the robot with (section 5.2 / 5.5).
CNC_RECIPE = "cnc_mill.toml"


def machine_points(recipe: Recipe) -> tuple[tuple[str, float, float], ...]:
    """Fig. 32's machines as (label, force delay Td_F s, fn Hz): ``recipe`` (the robot) and the CNC mill.

    The CNC mill's numbers come from the shipped ``cnc_mill.toml`` (the paper's 85 ms delay,
    0.05 mm/kN per spring, K_F = 10000 N/mm = 0.1 mm/kN at the tool), the one place they are kept.
    """
    from fswmpc.recipe import default_recipe_path, load_recipe

    cnc = load_recipe(default_recipe_path().with_name(CNC_RECIPE)).model
    name = Path(str(recipe.source)).stem
    label = "robot" if name == "paper" else name  # another recipe is its own machine, not the paper's robot
    return ((label, recipe.model.Td_F, recipe.model.fn_hz), ("CNC mill", cnc.Td_F, cnc.fn_hz))
