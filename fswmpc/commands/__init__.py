"""Subcommands of the ``fswmpc`` command line, one module each.

A module has ``register(subparsers)``, which adds its parser and sets
``func`` to a function taking the parsed arguments and returning an exit code.
"""

from __future__ import annotations

import json
import sys
from typing import Any


class CLIError(Exception):
    """A user error on the command line; printed as one line, exit status 2."""


def load_recipe_arg(path: str | None):
    from fswmpc.recipe import load_recipe

    return load_recipe(path)


def resolve_scenario(name: str, recipe):
    from fswmpc.scenarios import get_scenario

    try:
        return get_scenario(name, recipe)
    except KeyError as exc:
        raise CLIError(exc.args[0]) from None


def print_json(obj: Any) -> None:
    json.dump(obj, sys.stdout, indent=2, allow_nan=False, default=_json_default)
    sys.stdout.write("\n")


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


from fswmpc.commands import (  # noqa: E402
    analyze,
    cell,
    compare,
    identify,
    map_cmd,
    plan_steps,
    recipe_cmd,
    simulate,
    weld,
)

COMMAND_MODULES = [recipe_cmd, analyze, map_cmd, simulate, compare, plan_steps, identify, cell, weld]
