"""What the commands share: their user error, the checks of their arguments, their JSON output."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

from fswmpc.recipe import MAX_DURATION_S as RECIPE_MAX_DURATION_S
from fswmpc.schema import one_line


class CLIError(Exception):
    """A user error on the command line; printed as one line, exit status 2."""


#: Longest duration [s] a command accepts by default (simulated or welded): a recipe's [weld] bound.
MAX_DURATION_S = RECIPE_MAX_DURATION_S


def check_duration(value: float | str, option: str = "--duration", max_s: float = MAX_DURATION_S) -> float:
    """A duration argument in seconds, checked: a finite number, 0 < value <= ``max_s``.

    ``value`` may be the text given on the command line or a number already
    parsed; anything else (nan, inf, negative, zero, too long) raises
    :class:`CLIError` naming ``option``, e.g. ``--duration nan: not a finite
    number of seconds; allowed: 0 < s <= 3600``.
    """
    allowed = f"allowed: 0 < s <= {max_s:g}"
    text = value.strip() if isinstance(value, str) else repr(value)
    try:
        seconds = float(value)
    except (TypeError, ValueError, OverflowError):
        raise CLIError(f"{option} {text[:40]}: not a number of seconds; {allowed}") from None
    if not math.isfinite(seconds):
        raise CLIError(f"{option} {text[:40]}: not a finite number of seconds; {allowed}")
    if not 0 < seconds <= max_s:
        raise CLIError(f"{option} {seconds:g}: out of range; {allowed}")
    return seconds


def check_seed(value: int | None, option: str = "--seed") -> int | None:
    """A noise seed argument: None (the recipe's) or an integer >= 0."""
    if value is not None and value < 0:
        raise CLIError(f"{option} {value}: must be a non-negative integer (>= 0)")
    return value


#: File types matplotlib writes (``--plot``); no suffix means PNG.
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff", ".webp", ".pgf")


def check_output_path(path: str | None, option: str, suffixes: tuple[str, ...] | None = None) -> None:
    """Before any work: an output file can be written there (its directory exists, it is no directory).

    With ``suffixes``, the file name must end in one of them (or have no suffix).
    """
    if path is None:
        return
    p = Path(path)
    shown = one_line(path)
    if p.is_dir():
        raise CLIError(f"{option} {shown}: is a directory; give a file name")
    parent = p.parent
    if not parent.is_dir():
        raise CLIError(f"{option} {shown}: directory {one_line(str(parent))} does not exist; create it first")
    if suffixes and p.suffix and p.suffix.lower() not in suffixes:
        raise CLIError(f"{option} {shown}: unknown file type {p.suffix!r}; allowed: {', '.join(suffixes)}")


def check_plot_path(path: str | None, option: str = "--plot") -> None:
    """``--plot PNG``: a figure file matplotlib can write, in an existing directory."""
    check_output_path(path, option, PLOT_SUFFIXES)


def load_recipe_arg(path: str | None):
    from fswmpc.recipe import load_recipe

    return load_recipe(path)


def controller_for(name: str | None, recipe) -> str:
    """The controller to run: ``--controller``, else the recipe's ``[weld] controller``, else the paper's."""
    return name or recipe.weld.controller or "integral"


def resolve_scenario(name: str, recipe):
    from fswmpc.scenarios import get_scenario

    try:
        return get_scenario(name, recipe)
    except KeyError as exc:
        raise CLIError(exc.args[0]) from None


def json_text(obj: Any) -> str:
    """``obj`` as the JSON the commands print (indented, no NaN, numpy numbers as plain ones)."""
    return json.dumps(obj, indent=2, allow_nan=False, default=_json_default)


def print_json(obj: Any) -> None:
    sys.stdout.write(json_text(obj) + "\n")


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
