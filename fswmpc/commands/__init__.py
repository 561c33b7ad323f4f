"""Subcommands of the ``fswmpc`` command line, one module each.

A module has ``register(subparsers)``, which adds its parser and sets
``func`` to a function taking the parsed arguments and returning an exit code.
What the commands share (:class:`CLIError`, the argument checks, the JSON output) is
:mod:`fswmpc.commands.common`, named here too.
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
from fswmpc.commands.common import (
    MAX_DURATION_S,
    PLOT_SUFFIXES,
    CLIError,
    check_duration,
    check_output_path,
    check_plot_path,
    check_seed,
    controller_for,
    json_text,
    load_recipe_arg,
    print_json,
    resolve_scenario,
)

__all__ = [
    "COMMAND_MODULES",
    "MAX_DURATION_S",
    "PLOT_SUFFIXES",
    "CLIError",
    "check_duration",
    "check_output_path",
    "check_plot_path",
    "check_seed",
    "controller_for",
    "json_text",
    "load_recipe_arg",
    "print_json",
    "resolve_scenario",
]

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
