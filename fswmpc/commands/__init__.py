"""Subcommands of the ``fswmpc`` command line, one module each.

A module has ``register(subparsers)``, which adds its parser and sets
``func`` to a function taking the parsed arguments and returning an exit code.
What the commands share (:class:`~fswmpc.commands.common.CLIError`, the argument checks, the JSON
output) is :mod:`fswmpc.commands.common`.
"""

from __future__ import annotations

from fswmpc.commands import (
    analyze,
    cell,
    compare,
    identify,
    learn,
    map_cmd,
    plan_steps,
    recipe_cmd,
    report,
    robustness,
    select_cmd,
    simulate,
    tune,
    weld,
)

__all__ = ["COMMAND_MODULES"]

COMMAND_MODULES = [
    recipe_cmd,
    analyze,
    map_cmd,
    simulate,
    compare,
    robustness,
    tune,
    select_cmd,
    plan_steps,
    identify,
    learn,
    cell,
    weld,
    report,
]
