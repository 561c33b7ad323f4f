from __future__ import annotations

import copy
import tomllib

import pytest

from fswmpc.recipe import default_recipe_path, load_recipe, recipe_from_dict
from fswmpc.threads import one_blas_thread

one_blas_thread()  # as the command line does (fswmpc.threads)


@pytest.fixture(scope="session")
def recipe():
    return load_recipe()


@pytest.fixture(scope="session")
def recipe_data() -> dict:
    with default_recipe_path().open("rb") as fh:
        return tomllib.load(fh)


@pytest.fixture
def make_recipe(recipe_data):
    """Build a recipe from the default one with section overrides: make_recipe(cell={...})."""

    def build(**sections):
        data = copy.deepcopy(recipe_data)
        for name, table in sections.items():
            if name == "controller":
                for ctrl, values in table.items():
                    data.setdefault("controller", {}).setdefault(ctrl, {}).update(values)
            else:
                data.setdefault(name, {}).update(table)
        return recipe_from_dict(data, "<test>")

    return build
