"""The fitted parameters, their units, what identifies them, and the fit's constants."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from fswmpc.recipe import ModelParams

#: The fitted parameters, named as in the recipe's [model] section.
PARAM_NAMES = ("Kp_T", "tau_T", "Td_T", "Kp_W", "K_F", "tau_z", "zeta", "fn_hz", "Td_F", "Kp_Z")
PARAM_UNITS = {
    "Kp_T": "degC/rpm",
    "tau_T": "s",
    "Td_T": "s",
    "Kp_W": "rpm/N",
    "K_F": "N/mm",
    "tau_z": "s",
    "zeta": "",
    "fn_hz": "Hz",
    "Td_F": "s",
    "Kp_Z": "mm/degC",
}
#: Which logged input must step for each parameter to be identifiable.
NEEDS_INPUT = {
    "rpm_cmd": ("Kp_T", "tau_T", "Td_T", "Kp_Z"),
    "z_cmd_mm": ("K_F", "tau_z", "zeta", "fn_hz", "Td_F", "Kp_W"),
}
#: Which measured output carries each parameter.
NEEDS_OUTPUT = {
    "T": ("Kp_T", "tau_T", "Td_T", "Kp_W"),
    "F": ("K_F", "tau_z", "zeta", "fn_hz", "Td_F", "Kp_Z"),
}
INPUT_UNITS = {"rpm_cmd": "rpm", "z_cmd_mm": "mm"}

#: A segment starts this long before its step [s] (the level before the step).
PRE_S = 1.0
#: Steps closer than this [s] share one segment.
MIN_PLATEAU_S = 1.0
#: A step counts if its predicted response is this many noise standard deviations.
MIN_STEP_SNR = 5.0
#: An output holding one exact value for this long [s] is taken as stuck or saturated.
FLAT_S = 1.0
#: Largest delay the fit considers [s] (the recipe's bound).
TD_MAX_S = 5.0
#: A step's response needs at least this many measurement samples of each output.
MIN_STEP_SAMPLES = 10


class IdentificationError(ValueError):
    """The logs cannot identify some parameters; the message names them and what is missing."""


def params_of(theta: np.ndarray | Mapping[str, float]) -> ModelParams:
    """A parameter vector (in PARAM_NAMES order) or mapping as keyword-built ModelParams."""
    if isinstance(theta, Mapping):
        return ModelParams(**{n: float(theta[n]) for n in PARAM_NAMES})
    return ModelParams(**{n: float(v) for n, v in zip(PARAM_NAMES, theta, strict=True)})


def theta_of(m: ModelParams) -> np.ndarray:
    """The parameter vector of ``m`` in PARAM_NAMES order."""
    return np.array([getattr(m, n) for n in PARAM_NAMES], dtype=float)


def unit_block(**shape: float) -> ModelParams:
    """Unit-gain, uncoupled parameters with the block shape ``shape`` (e.g. tau_T=0.04)."""
    base = dict.fromkeys(PARAM_NAMES, 1.0) | {"Kp_W": 0.0, "Kp_Z": 0.0, "tau_z": 0.0}
    return ModelParams(**(base | shape))
