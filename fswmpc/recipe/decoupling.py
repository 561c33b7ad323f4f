"""The paper's static decoupling, derived from the recipe's ``[model]`` (section 3.4 of the paper).

The decoupled integral law (``[controller.integral]``, and the Smith predictor around it) adds
``-Khat_W z*`` to the spindle speed and ``-Khat_Z w*`` to z*. Statically, eq. (7)-(8) give

* ``T = Kp_T (w* + Kp_W F)`` with ``F = K_F z*``: a z* move heats like a spindle speed of
  ``Kp_W K_F z*``, so ``Khat_W = Kp_W * K_F`` cancels it (the paper's 0.5 rpm/N x 500 N/mm
  = 250 rpm/mm);
* ``F = K_F (z* + Kp_Z T)`` with ``T = Kp_T w*``: a spindle speed change plunges like
  ``Kp_Z Kp_T w*``, so ``Khat_Z = Kp_Z * Kp_T`` (the paper's 0: Table 1 sets Kp_Z = 0).

A recipe that leaves them out gets these (:func:`with_model_decoupling`), so a new ``[model]``
carries its own decoupling; a value set in the recipe is kept, and ``fswmpc recipe check``
warns when it lies more than :data:`STALE_FRACTION` from the model's
(:func:`stale_decoupling`): a recipe copied from the paper's and given a stiffer or hotter
model keeps the paper's 250 rpm/mm otherwise, and the temperature loop then fights every
force step.
"""

from __future__ import annotations

import dataclasses
from typing import Any

#: A set decoupling this far (relative) from the model's draws a warning.
STALE_FRACTION = 0.10
#: The controllers whose sections carry the static decoupling.
DECOUPLED_CONTROLLERS = ("integral", "smith", "integral_ff")


def model_decoupling(model) -> dict[str, float]:
    """``Khat_W`` [rpm/mm] and ``Khat_Z`` [mm/rpm] of ``model`` (a ``ModelParams``; module docstring)."""
    return {"Khat_W": model.Kp_W * model.K_F, "Khat_Z": model.Kp_Z * model.Kp_T}


def with_model_decoupling(params_class: type, table: dict[str, Any], model) -> dict[str, Any]:
    """A controller section's table with the model's decoupling wherever it is not set (only for a
    section class that has the decoupling fields)."""
    names = {f.name for f in dataclasses.fields(params_class)}
    derived = {k: v for k, v in model_decoupling(model).items() if k in names}
    return {**derived, **table} if derived and isinstance(table, dict) else table


def stale_decoupling(recipe) -> list[str]:
    """A warning for every decoupling the recipe sets that differs from its model's by more than
    :data:`STALE_FRACTION` ("" if the model's is 0: then any other value differs)."""
    derived = model_decoupling(recipe.model)
    tables = recipe.raw.get("controller", {}) if isinstance(recipe.raw.get("controller"), dict) else {}
    how = {"Khat_W": "Kp_W * K_F", "Khat_Z": "Kp_Z * Kp_T"}
    units = {"Khat_W": "rpm/mm", "Khat_Z": "mm/rpm"}
    out = []
    for name in DECOUPLED_CONTROLLERS:
        table = tables.get(name, {})
        for key, model_value in derived.items():
            if key not in table:
                continue
            value = getattr(recipe.controller(name), key)
            off = abs(value - model_value)
            if off <= STALE_FRACTION * abs(model_value) or (model_value == 0 and off == 0):
                continue
            rel = f" ({100 * off / abs(model_value):.0f} % off)" if model_value else ""
            out.append(
                f"[controller.{name}] {key} = {value:g} {units[key]} differs from the model's "
                f"{how[key]} = {model_value:.4g} {units[key]}{rel}; remove it to use the model's, "
                "or set it to the model's"
            )
    return out
