"""Scenarios of the multi-stage MPC: which plants, one shared state layout, one observer each.

The scenarios are the corners of the recipe's ``[uncertainty]`` over
``[controller.<mpc>] robust_keys`` (every combination of the interval ends of those
keys, the other keys at their ``[model]`` value), plus the nominal ``[model]`` when
``robust_nominal_weight`` > 0. Corners, not random draws: for the gains, the
natural frequency and the delays, the corners are where the loop is least damped
(``benchmarks/mismatch_sweep.py``), and they are the same every run.

Plants whose delays differ have delay lines of different lengths
(:func:`fswmpc.models.discrete.discretize`). Every scenario's model is padded to
the longest temperature and force delay lines among them (the extra delay-line
states continue the shift and are read by nothing), so all scenarios share one
state layout and the QP's parameter vector holds S estimates of one size.

Each scenario has its own stationary Kalman filter on its own model: an estimate
of a plant's state is only consistent with the measurements under that plant's
model, and its disturbance estimate is what makes that scenario's prediction
offset-free on the real plant.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from fswmpc.controllers.observer import AugmentedModel, augment_input_disturbances, kalman_gain
from fswmpc.models.discrete import DiscreteModel, discretize
from fswmpc.recipe import ModelParams, MPCParams, Recipe


@dataclass(frozen=True)
class ScenarioSet:
    """The plants the multi-stage MPC predicts for, with the weights of the expected cost (sum 1)."""

    plants: tuple[ModelParams, ...]
    weights: tuple[float, ...]
    labels: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.plants)


def nominal_set(model: ModelParams) -> ScenarioSet:
    """One scenario: the recipe's model (the nominal MPC)."""
    return ScenarioSet((model,), (1.0,), ("nominal",))


def _label(plant: ModelParams, model: ModelParams, keys: tuple[str, ...]) -> str:
    return " ".join(f"{k}{'+' if getattr(plant, k) > getattr(model, k) else '-'}" for k in keys)


def scenario_set(recipe: Recipe, params: MPCParams) -> ScenarioSet:
    """The scenarios of ``params`` (nominal only when ``robust = "off"``; module docstring)."""
    if params.robust == "off":
        return nominal_set(recipe.model)
    unc = recipe.uncertainty
    keys = tuple(k for k in params.robust_keys if not unc[k].fixed)
    corners = unc.corners(keys) if keys else []
    plants: list[ModelParams] = []
    weights: list[float] = []
    labels: list[str] = []
    if params.robust_nominal_weight > 0 or not corners:
        plants.append(recipe.model)
        weights.append(params.robust_nominal_weight if corners else 1.0)
        labels.append("nominal")
    for plant in corners:
        plants.append(plant)
        weights.append(1.0)
        labels.append(_label(plant, recipe.model, keys))
    total = sum(weights)
    return ScenarioSet(tuple(plants), tuple(w / total for w in weights), tuple(labels))


def _lines(dm: DiscreteModel) -> tuple[int, int, int]:
    """(dynamic states, temperature delay line, force delay line) of a discretised model."""
    hT = sum(name.startswith("uT_in[") for name in dm.state_names)
    hF = sum(name.startswith("uF_in[") for name in dm.state_names)
    return dm.nx - hT - hF, hT, hF


def pad_delay_lines(dm: DiscreteModel, hT: int, hF: int) -> DiscreteModel:
    """``dm`` with its delay lines lengthened to ``hT``/``hF`` samples (same input-output behaviour)."""
    n_dyn, hT0, hF0 = _lines(dm)
    if (hT0, hF0) == (hT, hF):
        return dm
    if hT < hT0 or hF < hF0:
        raise ValueError(f"cannot shorten delay lines ({hT0}, {hF0}) to ({hT}, {hF})")
    nx = n_dyn + hT + hF
    old = np.r_[np.arange(n_dyn + hT0), n_dyn + hT + np.arange(hF0)]  # new index of each old state
    A = np.zeros((nx, nx))
    A[np.ix_(old, old)] = dm.A
    for start, h0, h in ((n_dyn, hT0, hT), (n_dyn + hT, hF0, hF)):
        for j in range(h0, h):  # the padding continues the shift
            A[start + j, start + j - 1] = 1.0
    B = np.zeros((nx, dm.B.shape[1]))
    B[old] = dm.B
    E = np.zeros((nx, dm.E.shape[1]))
    E[old] = dm.E
    C = np.zeros((dm.C.shape[0], nx))
    C[:, old] = dm.C
    names = list(dm.state_names[:n_dyn])
    names += [f"uT_in[k-{j + 1}]" for j in range(hT)] + [f"uF_in[k-{j + 1}]" for j in range(hF)]
    return DiscreteModel(A, B, E, C, dm.D, dm.Ts, tuple(names))


@functools.lru_cache(maxsize=32)
def scenario_models(plants: tuple[ModelParams, ...], Ts: float) -> tuple[AugmentedModel, ...]:
    """Every plant's augmented model in one shared layout (delay lines of the longest)."""
    dms = [discretize(p, Ts) for p in plants]
    lines = [_lines(d) for d in dms]
    hT = max(line[1] for line in lines)
    hF = max(line[2] for line in lines)
    return tuple(augment_input_disturbances(pad_delay_lines(d, hT, hF)) for d in dms)


@functools.lru_cache(maxsize=32)
def scenario_observer_gains(
    plants: tuple[ModelParams, ...], params: MPCParams, Ts: float
) -> tuple[tuple[AugmentedModel, np.ndarray], ...]:
    """(augmented model, stationary Kalman gain) of every scenario (solved once)."""
    noise = {
        "meas_std": np.array([params.obs_T_std_degC, params.obs_F_std_N]),
        "level_std": np.array([params.obs_heat_level_rpm, params.obs_surface_level_mm]),
        "slope_std": np.array([params.obs_heat_slope_rpm, params.obs_surface_slope_mm]),
    }
    out = []
    for plant, aug in zip(plants, scenario_models(plants, Ts), strict=True):
        try:
            out.append((aug, kalman_gain(aug, **noise)))
        except ValueError as exc:
            raise ValueError(f"scenario plant {plant}: {exc}") from None
    return tuple(out)
