"""Tuning: the largest gains whose exact-delay margins hold, and the MPC's documented search.

**Integral and Smith** (:func:`tune_gains`). Each loop is tuned alone (with Table 1's
``Kp_Z = 0`` the coupled loops are triangular, so each loop's stability is its own):
the largest integral gain ``Kc_T`` / ``Kc_F`` whose loop has at least the asked gain
margin and phase margin, with the delay exact (``exp(-j w Td)``, no Pade). For the
Smith predictor the loop is the integral law around the predictor, ``C / (1 + C (G_fast
- G_delayed))`` with both model copies from ``[model]``, closed around the plant; on the
nominal plant that is ``C G_fast``. With ``robust``, the margins must hold on every plant
of :func:`robust_plants` (the corners of the loop's uncertain ``[model]`` keys, the
nominal, and seeded draws from inside), and the discrete closed loop at 20 Hz must be
stable on each (:mod:`fswmpc.robustness.linear`); the gain is the smallest of the
plants' largest, and the plant that sets it is reported.

The feasible gains are found by a scan upward from 1/1000 of the recipe's gain, the
first infeasible one bracketed and bisected to 0.01 %.

**MPC** (:func:`tune_mpc`): a search over a small documented grid of move weights and
observer drift settings (:data:`MPC_GRID`). Stage 1 screens every candidate with the
linear closed loop on the uncertainty's corners (stable everywhere, least damping at
least :data:`MPC_MIN_DAMPING`); stage 2 runs a short robustness sweep on the best
screened candidates and keeps the best by the sweep score
(:func:`fswmpc.robustness.summary.ranking`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import brentq

from fswmpc.process import force_factors, temperature_factors
from fswmpc.recipe import ModelParams, Recipe

#: Defaults of ``fswmpc tune``: a common robust-control rule of thumb.
DEFAULT_GM_DB = 6.0
DEFAULT_PM_DEG = 45.0
LOOP_KEYS = {
    "temperature": ("Kc_T", ("Kp_T", "tau_T", "Td_T")),
    "force": ("Kc_F", ("K_F", "tau_z", "zeta", "fn_hz", "Td_F")),
}
#: Frequency grid of the margin search [rad/s]: dense enough that exp(-j w Td) turns less
#: than a quarter turn between points up to w = 300 rad/s for Td <= 1 s.
W_GRID = np.logspace(-3, np.log10(300.0), 8000)
#: Random draws added to the corners by ``robust`` (seeded: the same plants every time).
ROBUST_DRAWS = 16


@dataclass(frozen=True)
class Margins:
    gain_margin_db: float
    phase_margin_deg: float
    crossover_hz: float
    bandwidth_hz: float


def margins(L: Callable[[np.ndarray], np.ndarray], w: np.ndarray = W_GRID) -> Margins:
    """Gain and phase margins, crossover and closed-loop -3 dB bandwidth of the open loop ``L(w)``.

    The phase is unwrapped along the grid and crossings are refined on ``L`` itself, so the
    figures are those of the exact response (delays included), not of the grid.
    """
    Lw = L(w)
    logmag = np.log(np.abs(Lw))
    phase = np.unwrap(np.angle(Lw))

    def phase_at(x: float, i: int) -> float:
        return float(phase[i] + np.angle(L(np.array([x]))[0] / Lw[i]))

    def refine(values: np.ndarray, fun: Callable[[float, int], float]) -> list[tuple[float, int]]:
        idx = np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)
        return [(brentq(lambda x, i=i: fun(x, i), w[i], w[i + 1], xtol=1e-10), i) for i in idx]

    gain_x = refine(logmag, lambda x, i: float(np.log(np.abs(L(np.array([x]))[0]))))
    gm_db = math.inf
    for level in np.arange(-np.pi, phase.min() - np.pi, -2 * np.pi):
        for x, _ in refine(phase - level, lambda x, i, lv=level: phase_at(x, i) - lv):
            gm_db = min(gm_db, float(-20 * np.log10(np.abs(L(np.array([x]))[0]))))
    pm, wc = math.inf, math.nan
    for x, i in gain_x:
        p = (math.degrees(phase_at(x, i)) + 360.0) % 360.0 - 180.0
        if p < pm:
            pm, wc = p, x
    T = np.abs(Lw / (1 + Lw))
    below = np.flatnonzero(T < 1 / math.sqrt(2))
    bw = float(w[below[0]]) if len(below) else math.nan
    return Margins(gm_db, pm, wc / (2 * math.pi), bw / (2 * math.pi))


def process_response(plant: ModelParams, loop: str) -> Callable[[np.ndarray], np.ndarray]:
    f = temperature_factors(plant) if loop == "temperature" else force_factors(plant)
    return f.response


def loop_response(recipe: Recipe, controller: str, loop: str, Kc: float, plant: ModelParams):
    """Open loop of one integral loop (``smith``: around the predictor) on ``plant``."""
    P = process_response(plant, loop)
    if controller in ("integral", "integral_ff"):  # integral_ff: the same loop, its set-point path outside it
        return lambda w: Kc / (1j * w) * P(w)
    from fswmpc.controllers.smith import delay_free_params

    Gd = process_response(recipe.model, loop)
    Gf = process_response(delay_free_params(recipe.model, recipe.control_period_s), loop)

    def L(w: np.ndarray) -> np.ndarray:
        C = Kc / (1j * w)
        return C / (1 + C * (Gf(w) - Gd(w))) * P(w)

    return L


def robust_plants(recipe: Recipe, loop: str) -> list[ModelParams]:
    """The nominal model, the corners of the loop's uncertain keys and :data:`ROBUST_DRAWS` draws."""
    u = recipe.uncertainty
    keys = tuple(k for k in LOOP_KEYS[loop][1] if not u[k].fixed)
    return [recipe.model, *u.corners(keys), *u.draws(ROBUST_DRAWS, seed=0)]


def with_settings(recipe: Recipe, controller: str, **settings: Any) -> Recipe:
    """``recipe`` with ``[controller.NAME]`` changed by ``settings`` (the model and the rest kept)."""
    params = dataclasses.replace(recipe.controller(controller), **settings)
    return dataclasses.replace(recipe, controllers={**recipe.controllers, controller: params})


@dataclass(frozen=True)
class LoopTuning:
    loop: str
    key: str
    gain: float
    margins: Margins  # on the nominal plant
    binding: str  # which asked margin (or stability) stops a higher gain
    beyond: Margins | None  # the binding plant's margins 0.01 % above the gain (where it breaks)
    binding_plant: dict[str, float] | None  # with robust: the plant that sets the gain

    def as_dict(self) -> dict[str, Any]:
        return {
            "loop": self.loop,
            "key": self.key,
            "gain": self.gain,
            **dataclasses.asdict(self.margins),
            "binding": self.binding,
            "beyond": dataclasses.asdict(self.beyond) if self.beyond else None,
            "binding_plant": self.binding_plant,
        }


def _failure(
    recipe: Recipe, controller: str, loop: str, Kc: float, plant: ModelParams, gm_db: float, pm_deg: float, check
) -> str:
    """Why ``Kc`` is not acceptable on ``plant`` ("" if it is)."""
    m = margins(loop_response(recipe, controller, loop, Kc, plant))
    if m.gain_margin_db < gm_db:
        return f"gain margin {gm_db:g} dB"
    if m.phase_margin_deg < pm_deg:
        return f"phase margin {pm_deg:g} deg"
    if check and not _stable(recipe, controller, loop, Kc, plant):
        return "closed-loop stability at the control rate"
    return ""


def _stable(recipe: Recipe, controller: str, loop: str, Kc: float, plant: ModelParams) -> bool:
    from fswmpc.robustness.linear import linear_verdict

    loops = (loop == "temperature", loop == "force")
    tuned = with_settings(recipe, controller, **{LOOP_KEYS[loop][0]: Kc})
    return linear_verdict(tuned, controller, plant, loops).stable


#: Upper end of the search, as a multiple of the recipe's gain.
MAX_GAIN_FACTOR = 1e4


def largest_gain(
    recipe: Recipe,
    controller: str,
    loop: str,
    plant: ModelParams,
    gm_db: float,
    pm_deg: float,
    check: bool = False,
    start: float | None = None,
) -> tuple[float, str]:
    """The largest acceptable gain on one plant, and the margin that binds it.

    Stepped by factors of 1.25 from ``start`` (default: the recipe's gain) until the
    acceptable / unacceptable boundary is bracketed, then bisected to 0.01 %.
    """
    key = LOOP_KEYS[loop][0]
    recipe_gain = getattr(recipe.controller(controller), key)
    top, bottom = recipe_gain * MAX_GAIN_FACTOR, recipe_gain / MAX_GAIN_FACTOR
    g = start or recipe_gain

    def why(x: float) -> str:
        return _failure(recipe, controller, loop, x, plant, gm_db, pm_deg, check)

    reason = why(g)
    if reason:  # step down to an acceptable gain
        hi, binding = g, reason
        while True:
            g /= 1.25
            if g < bottom:
                raise ValueError(
                    f"{controller} {loop} loop: even {g:.3g} ({key}) breaks the {binding}; "
                    "the asked margins cannot be met on this plant"
                )
            reason = why(g)
            if not reason:
                lo = g
                break
            hi, binding = g, reason
    else:  # step up to an unacceptable one
        lo = g
        while True:
            g *= 1.25
            if g > top:
                return lo, f"none up to {MAX_GAIN_FACTOR:g} x the recipe's gain"
            reason = why(g)
            if reason:
                hi, binding = g, reason
                break
            lo = g
    while hi / lo > 1.0001:
        mid = math.sqrt(lo * hi)
        reason = why(mid)
        if reason:
            hi, binding = mid, reason
        else:
            lo = mid
    return lo, binding


def tune_gains(
    recipe: Recipe,
    controller: str,
    gm_db: float = DEFAULT_GM_DB,
    pm_deg: float = DEFAULT_PM_DEG,
    robust: bool = False,
) -> dict[str, LoopTuning]:
    """Largest gains of both loops of ``integral`` or ``smith`` (module docstring)."""
    if controller not in ("integral", "smith", "integral_ff"):
        raise ValueError(f"tune_gains tunes integral, integral_ff or smith, not {controller!r}")
    out = {}
    for loop, (key, keys) in LOOP_KEYS.items():
        nominal_gain, nominal_why = largest_gain(recipe, controller, loop, recipe.model, gm_db, pm_deg, check=True)
        best, binding, where = nominal_gain, nominal_why, recipe.model
        if robust:
            # margins on every plant first (fast); the closed-loop check at the gain found, and only
            # where it fails a search with the check (margins on a stable open loop imply stability)
            plants = robust_plants(recipe, loop)
            for plant in plants[1:]:
                if not _failure(recipe, controller, loop, best, plant, gm_db, pm_deg, False):
                    continue  # this plant takes at least the gain found so far
                best, binding = largest_gain(recipe, controller, loop, plant, gm_db, pm_deg, start=best)
                where = plant
            for plant in plants:
                if not _stable(recipe, controller, loop, best, plant):
                    best, binding = largest_gain(recipe, controller, loop, plant, gm_db, pm_deg, True, best)
                    where = plant
        nominal = margins(loop_response(recipe, controller, loop, best, recipe.model))
        beyond = margins(loop_response(recipe, controller, loop, best * 1.0001, where))
        plant_dict = {k: getattr(where, k) for k in keys} if robust else None
        out[loop] = LoopTuning(loop, key, best, nominal, binding, beyond, plant_dict)
    return out


def decoupling_changes(recipe: Recipe, controller: str) -> dict[str, float]:
    """The model's static decoupling (:mod:`fswmpc.recipe.decoupling`) for a tuned ``integral`` or
    ``smith`` section: a tuning writes it, so a recipe copied from another model's loses its stale one."""
    from fswmpc.recipe.decoupling import DECOUPLED_CONTROLLERS, model_decoupling

    return model_decoupling(recipe.model) if controller in DECOUPLED_CONTROLLERS else {}


def tuned_recipe_table(raw: dict[str, Any], controller: str, changes: dict[str, Any]) -> dict[str, Any]:
    """A recipe's TOML table (``Recipe.raw``) with ``[controller.NAME]`` updated by ``changes``."""
    table = {k: (dict(v) if isinstance(v, dict) else v) for k, v in raw.items()}
    ctrl = {k: dict(v) for k, v in table.get("controller", {}).items()}
    ctrl[controller] = {**ctrl.get(controller, {}), **changes}
    table["controller"] = ctrl
    return table


# ---------------------------------------------------------------- MPC search
#: The MPC search grid: (weight_move_rpm, weight_move_z, obs_heat_slope_rpm, obs_surface_slope_mm).
#: Heavier move weights slow the MPC and widen its robustness; lighter observer drift makes
#: the disturbance estimate slower and calmer on a mismatched plant.
MPC_GRID: tuple[dict[str, float], ...] = tuple(
    {"weight_move_rpm": a, "weight_move_z": b, "obs_heat_slope_rpm": c, "obs_surface_slope_mm": d}
    for a in (3.0, 10.0, 30.0)
    for b in (10.0, 30.0, 100.0)
    for c, d in ((50.0, 0.01), (15.0, 0.003))
)
#: Stage 1 keeps candidates whose least damped mode on every corner has at least this damping ratio.
MPC_MIN_DAMPING = 0.1
#: Stage 2 sweeps this many of the best screened candidates.
MPC_FINALISTS = 4


@dataclass(frozen=True)
class MPCCandidate:
    settings: dict[str, float]
    worst_radius: float
    least_damping: float
    summary: Any = None  # ControllerSummary of stage 2 (finalists only)

    def as_dict(self) -> dict[str, Any]:
        out = {"settings": self.settings, "worst_radius": self.worst_radius, "least_damping": self.least_damping}
        if self.summary is not None:
            out["sweep"] = self.summary.as_dict()["score"]
        return out


def screen_mpc(recipe: Recipe, settings: dict[str, float]) -> MPCCandidate:
    """Stage 1: the candidate's linear closed loop on the nominal plant and every corner."""
    from fswmpc.robustness.linear import linear_verdict

    r = with_settings(recipe, "mpc", **settings)
    keys = tuple(k for k in ("Kp_T", "K_F", "fn_hz", "Td_T", "Td_F", "zeta") if not recipe.uncertainty[k].fixed)
    verdicts = [linear_verdict(r, "mpc", p) for p in [recipe.model, *recipe.uncertainty.corners(keys)]]
    return MPCCandidate(settings, max(v.radius for v in verdicts), min(v.damping for v in verdicts))


def tune_mpc(
    recipe: Recipe,
    samples: int = 8,
    seed: int = 1,
    scenarios: tuple[str, ...] | None = None,
    run: Callable | None = None,
) -> tuple[MPCCandidate, list[MPCCandidate]]:
    """The best MPC settings of :data:`MPC_GRID` (module docstring) and every candidate screened.

    ``run(spec) -> SweepResult`` runs stage 2's sweeps (default: on every local core).
    """
    from fswmpc.robustness.summary import summarize
    from fswmpc.robustness.sweep import SweepSpec, run_sweep

    screened = [screen_mpc(recipe, s) for s in MPC_GRID]
    ok = [c for c in screened if c.worst_radius < 1.0 and c.least_damping >= MPC_MIN_DAMPING]
    pool = sorted(ok or screened, key=lambda c: (-c.least_damping, c.worst_radius))[:MPC_FINALISTS]
    scenarios = scenarios or ("fig22", "fig25", "fig29", "corner")
    finalists = []
    for c in pool:
        table = tuned_recipe_table(recipe.raw, "mpc", c.settings)
        spec = SweepSpec(table, recipe.source, ("mpc",), scenarios, samples, seed)
        result = run(spec) if run is not None else run_sweep(spec)
        finalists.append(dataclasses.replace(c, summary=summarize(result)[0]))
    best = min(finalists, key=lambda c: c.summary.score_key())
    done = {id(c.settings) for c in finalists}
    return best, finalists + [c for c in screened if id(c.settings) not in done]
