"""The weld recipe: the one shared model and constraint description.

Every controller, the simulator, the virtual cell and the live runtime read the
process model (Table 1 of the paper), the operating point, the actuator limits
and their own tuning from one recipe file (TOML). ``load_recipe()`` validates
it completely before anything runs; a bad value is reported with the file, the
``[section] key`` and what is allowed (:class:`fswmpc.schema.ConfigError`).

Signals in the model are deviations from ``[operating_point]``; limits are
absolute values of the commands sent to the robot.

Beyond each field's bounds (see the ``doc`` of every field), the sections are
checked against each other: the operating point inside ``[limits]``; the
``[supervisor]`` limits against the operating point and the ``[weld]``
set-points (T below ``T_degrade_degC`` below ``T_max_degC`` below the
solidus, forces strictly between ``F_min_N`` and ``F_max_N``), ``z_clear_mm``
shallower than ``z_min_mm``, ``step_budget_s`` below the control period,
``watchdog_s`` at least two periods, ``unusable_window_s`` longer than
``hold_timeout_s``, ``unusable_max`` fewer than the window's periods, the exit's
retract and spindle stop each at most 30 s and its margin at least two robot
ticks (:func:`fswmpc.recipe.supervisor_checks.check_supervisor_ranges`); the model's
coupling loop below a static gain of 1 and its resonance below the control
rate's Nyquist frequency (:func:`fswmpc.recipe.sections.check_model`); the
integral laws' one-period correction below twice the error; the MPC horizon
beyond the delays and at most ``MAX_HORIZON_PERIODS`` periods; the delays
longer than the cell's latencies.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fswmpc.recipe.controllers import CONTROLLER_PARAMS, IntegralParams, MPCParams, SmithParams
from fswmpc.recipe.experiments import ScenarioSpec
from fswmpc.recipe.feedforward import FeedforwardParams
from fswmpc.recipe.loading import (
    Recipe,
    default_recipe_path,
    load_recipe,
    recipe_description,
    recipe_from_dict,
    recipe_path,
    recipe_summary,
    recipe_text,
    shipped_recipes,
)
from fswmpc.recipe.material import MaterialParams
from fswmpc.recipe.sections import (
    MAX_DURATION_S,
    MAX_HORIZON_PERIODS,
    MAX_RPM,
    MAX_Z_MM,
    CellParams,
    Limits,
    ModelParams,
    OperatingPoint,
    WeldParams,
)
from fswmpc.recipe.sections import _check_schedule as _check_schedule  # the step-test programs' schedules too
from fswmpc.recipe.supervisor import SupervisorParams
from fswmpc.recipe.uncertainty import Uncertainty

__all__ = [
    "CONTROLLER_PARAMS",
    "MAX_DURATION_S",
    "MAX_HORIZON_PERIODS",
    "MAX_RPM",
    "MAX_Z_MM",
    "CellParams",
    "FeedforwardParams",
    "IntegralParams",
    "Limits",
    "MPCParams",
    "MaterialParams",
    "ModelParams",
    "OperatingPoint",
    "Recipe",
    "SmithParams",
    "ScenarioSpec",
    "SupervisorParams",
    "Uncertainty",
    "WeldParams",
    "default_recipe_path",
    "recipe_description",
    "recipe_path",
    "recipe_summary",
    "write_derived_recipe",
    "shipped_recipes",
    "load_recipe",
    "recipe_from_dict",
    "recipe_text",
]


def write_derived_recipe(
    path: str | Path, table: dict[str, Any], base: Recipe, why: str, notes: tuple[str, ...] = ()
) -> None:
    """Write ``table`` (validated first) as a recipe derived from ``base``: ``base``'s document with its
    comments and layout, edited (:mod:`fswmpc.recipe.writing`); its description and ``why`` as the first
    line (``fswmpc recipe list`` reads it), ``base``'s file on the second, then ``notes``."""
    from fswmpc.recipe.writing import write_derived_recipe as write

    write(path, table, base, why, notes)
