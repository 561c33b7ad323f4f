"""Closed-loop runs shared by the controller tests (each scenario/controller simulated once)."""

from __future__ import annotations

import functools
from typing import Any

from fswmpc.loop import SimResult, simulate
from fswmpc.recipe import Recipe, default_recipe_path, load_recipe, recipe_from_dict
from fswmpc.scenarios import SCENARIOS
from fswmpc.schema import load_toml


@functools.lru_cache(maxsize=1)
def paper_recipe() -> Recipe:
    return load_recipe()


@functools.cache
def run(scenario: str, controller: str) -> SimResult:
    """``controller`` on ``scenario`` with the paper's recipe and its default seed."""
    return simulate(paper_recipe(), SCENARIOS[scenario], controller)


def recipe_with(**sections: dict[str, Any]) -> Recipe:
    """The paper's recipe with some sections overridden key by key (e.g. plant={...})."""
    data = load_toml(default_recipe_path())
    for name, table in sections.items():
        if name == "controller":
            ctrl = {k: dict(v) for k, v in data.get("controller", {}).items()}
            for cname, ctable in table.items():
                ctrl.setdefault(cname, {}).update(ctable)
            data["controller"] = ctrl
        else:
            data[name] = {**data.get(name, {}), **table}
    return recipe_from_dict(data, "<test recipe>")
