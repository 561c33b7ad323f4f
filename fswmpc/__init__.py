"""fswmpc: closed-loop temperature and force control for robotic friction stir welding.

One recipe (the paper's Table 1, the operating point, the limits, every controller's tuning)
feeds every part of the loop::

    recipe ──> controller ──w*, z*──> cell (simulated, virtual or real) ──T, F──┐
                   ^                                                           │
                   └───────────── measurement (revolution averages) <──────────┘

The names below are the package's public API, in python-control's manner (``docs/api.md``)::

    import fswmpc
    recipe = fswmpc.load_recipe("paper")                   # a file or a shipped recipe's name
    runs = fswmpc.compare(recipe, "fig22", ["integral", "mpc"])
    runs[0].trace.to_pandas()                              # labelled signals with units
    recipe.model.to_statespace()                           # python-control, delays left out
    recipe.model.frequency_response()                      # exact delays, exp(-j w Td)

They are imported on first use, so ``import fswmpc`` stays light (the controllers bring in
CasADi, about a second); the subpackages hold the rest.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from typing import TYPE_CHECKING, Any

try:
    __version__: str = metadata.version("fswmpc")
except metadata.PackageNotFoundError:  # a source tree that was never installed: no metadata to read
    __version__ = "0+unknown"

#: public name -> the module that defines it
_PUBLIC = {
    "Recipe": "fswmpc.recipe",
    "load_recipe": "fswmpc.recipe",
    "shipped_recipes": "fswmpc.recipe",
    "Scenario": "fswmpc.scenarios",
    "get_scenario": "fswmpc.scenarios",
    "scenario_names": "fswmpc.scenarios",
    "SimResult": "fswmpc.loop",
    "simulate": "fswmpc.loop",
    "compare": "fswmpc.loop",
    "Trace": "fswmpc.trace",
    "plot_runs": "fswmpc.plots.runs",
    "Controller": "fswmpc.controllers",
    "IntegralController": "fswmpc.controllers",
    "IntegralFeedforward": "fswmpc.controllers",
    "SmithPredictor": "fswmpc.controllers",
    "MPCController": "fswmpc.controllers",
    "RobustMPCController": "fswmpc.controllers",
    "NMPCController": "fswmpc.controllers",
    "controller_names": "fswmpc.controllers",
    "make_controller": "fswmpc.controllers",
}

__all__ = [
    "Controller",
    "IntegralController",
    "IntegralFeedforward",
    "MPCController",
    "NMPCController",
    "RobustMPCController",
    "Recipe",
    "Scenario",
    "SimResult",
    "SmithPredictor",
    "Trace",
    "__version__",
    "compare",
    "controller_names",
    "get_scenario",
    "load_recipe",
    "make_controller",
    "plot_runs",
    "scenario_names",
    "shipped_recipes",
    "simulate",
]


def __getattr__(name: str) -> Any:
    """Import a public name's module on first use (PEP 562) and keep the name here."""
    try:
        module = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'fswmpc' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_PUBLIC})


if TYPE_CHECKING:  # what a type checker and an editor see: the same names, imported eagerly
    from fswmpc.controllers import (
        Controller,
        IntegralController,
        IntegralFeedforward,
        MPCController,
        NMPCController,
        RobustMPCController,
        SmithPredictor,
        controller_names,
        make_controller,
    )
    from fswmpc.loop import SimResult, compare, simulate
    from fswmpc.plots.runs import plot_runs
    from fswmpc.recipe import Recipe, load_recipe, shipped_recipes
    from fswmpc.scenarios import Scenario, get_scenario, scenario_names
    from fswmpc.trace import Trace
