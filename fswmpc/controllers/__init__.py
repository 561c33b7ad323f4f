"""Controllers sharing one interface (:class:`fswmpc.controllers.base.Controller`)."""

from __future__ import annotations

from fswmpc.controllers.base import Controller, Plan, StepResult
from fswmpc.controllers.integral import IntegralController
from fswmpc.controllers.integral_ff import IntegralFeedforward
from fswmpc.controllers.mpc import MPCController, RobustMPCController
from fswmpc.controllers.nmpc import NMPCController
from fswmpc.controllers.smith import SmithPredictor
from fswmpc.recipe import Recipe

CONTROLLERS: dict[str, type[Controller]] = {
    IntegralController.name: IntegralController,
    SmithPredictor.name: SmithPredictor,
    MPCController.name: MPCController,
    RobustMPCController.name: RobustMPCController,
    NMPCController.name: NMPCController,
    IntegralFeedforward.name: IntegralFeedforward,
}


def controller_names() -> list[str]:
    return list(CONTROLLERS)


def make_controller(name: str, recipe: Recipe) -> Controller:
    """A controller by name, tuned from the recipe's [controller.NAME] section."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise KeyError(f"unknown controller {name!r}; choose one of: {', '.join(CONTROLLERS)}") from None
    return cls(recipe)


__all__ = ["CONTROLLERS", "Controller", "Plan", "StepResult", "controller_names", "make_controller"]
