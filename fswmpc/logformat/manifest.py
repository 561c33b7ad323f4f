"""The run manifest beside a weld log (:mod:`fswmpc.runtime.manifest`), read back and checked."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fswmpc.logformat.files import MAX_MANIFEST_BYTES, LogFormatError, read_text_file
from fswmpc.schema import ConfigError, brief


@dataclass(frozen=True, eq=False)
class RunManifest:
    """The run manifest beside a weld log (:mod:`fswmpc.runtime.manifest`), checked."""

    path: Path
    data: dict[str, Any]
    recipe: Any  # the recipe the weld ran with (fswmpc.recipe.Recipe, from the text kept in the manifest)
    scenario: Any  # its scenario at the weld's duration (fswmpc.scenarios.Scenario)

    @property
    def status(self) -> str | None:
        """completed, aborted, interrupted, not started; None for a weld that never ended (a crash)."""
        return self.data.get("status")


def manifest_path(log_path: str | Path) -> Path:
    """Where a weld log's run manifest is: ``weld.csv`` -> ``weld.manifest.json`` beside it."""
    p = Path(log_path)
    return p.with_name(p.stem + ".manifest.json")


def has_run_manifest(log_path: str | Path) -> bool:
    """Whether anything (a file, a FIFO, a broken link) is where the log's manifest would be."""
    return os.path.lexists(manifest_path(log_path))


def _json_kind(value: object) -> str:
    """What a JSON value is, for a message: "a JSON list", "a JSON number", ..."""
    kinds = {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}
    return "a JSON " + kinds.get(type(value), "a number").split(" ", 1)[1] if value is not None else "null"


def _toml_not_finite(value: object, keys: list[str]) -> str | None:
    """The key of the first nan or inf in a parsed TOML document, None if every number is finite."""
    if isinstance(value, float) and not math.isfinite(value):
        return ".".join(keys)
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for k, v in items:
        found = _toml_not_finite(v, [*keys, str(k)])
        if found:
            return found
    return None


#: What a manifest's reader is told to do when the manifest is not the one fswmpc weld wrote.
_FIX = "give the log beside the manifest fswmpc weld wrote for it, or weld again"


def _key(source: str, name: str, problem: str) -> LogFormatError:
    """A key of the manifest that is not what fswmpc weld writes, named with the fix."""
    return LogFormatError(source, f"key {name}", f"{problem}; {_FIX}")


def _manifest_object(path: Path) -> dict[str, Any]:
    """The manifest's JSON object; anything but strict JSON (no NaN) holding an object is refused."""
    source = str(path)
    text = read_text_file(path, "JSON", MAX_MANIFEST_BYTES)

    def constant(name: str) -> float:
        raise ValueError(f"{name} is no JSON number")

    try:
        data = json.loads(text, parse_constant=constant)
    except json.JSONDecodeError as exc:
        raise LogFormatError(
            source, f"line {exc.lineno}, column {exc.colno}", f"not valid JSON ({exc.msg}); {_FIX}"
        ) from None
    except (ValueError, RecursionError) as exc:
        problem = "nested too deeply" if isinstance(exc, RecursionError) else str(exc)
        raise LogFormatError(source, "file", f"not valid JSON ({problem}); {_FIX}") from None
    if not isinstance(data, dict):
        raise LogFormatError(
            source,
            "file",
            f"{_json_kind(data)}, not an object; a run manifest is the object fswmpc weld writes "
            "(recipe, scenario, duration_s, ...)",
        )
    return data


def _manifest_recipe(data: dict[str, Any], source: str):
    """The recipe whose text the manifest keeps: the one the weld was made with."""
    import tomllib

    from fswmpc.recipe import recipe_from_dict

    r = data.get("recipe")
    if r is None:
        raise _key(
            source, "recipe", "missing or null: no recipe the weld was made with (fswmpc weld keeps its path and text)"
        )
    if not isinstance(r, dict):
        raise _key(source, "recipe", f"{_json_kind(r)}, not an object with the recipe's path and text")
    if not isinstance(r.get("text"), str):
        raise _key(
            source, "recipe.text", f"{_json_kind(r.get('text'))}: no recipe text, so no recipe the weld was made with"
        )
    if not isinstance(r.get("path"), str):
        raise _key(source, "recipe.path", f"{_json_kind(r.get('path'))}, not the path of the recipe file")
    try:
        recipe_data = tomllib.loads(r["text"])
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise _key(source, "recipe.text", f"the recipe text is not valid TOML ({exc or 'nested too deeply'})") from None
    bad = _toml_not_finite(recipe_data, [])
    if bad:
        raise _key(source, "recipe.text", f"the recipe text has a number that is not finite at {bad}")
    try:
        return recipe_from_dict(recipe_data, f"{source}: recipe.text ({r['path']}, as welded)")
    except ConfigError as exc:
        raise LogFormatError(exc.source, exc.where, f"{exc.problem}; {_FIX}") from None


def _manifest_scenario(data: dict[str, Any], recipe, source: str) -> tuple[Any, float]:
    """The scenario the manifest names and the weld's duration [s], both checked."""
    from fswmpc.recipe import MAX_DURATION_S
    from fswmpc.scenarios import get_scenario, scenario_names

    name = data.get("scenario")
    if not isinstance(name, str):
        raise _key(
            source, "scenario", f"{_json_kind(name)}, not a scenario name (one of {', '.join(scenario_names(recipe))})"
        )
    try:
        scenario = get_scenario(name, recipe)
    except KeyError:
        known = ", ".join(scenario_names(recipe))
        raise _key(source, "scenario", f"unknown scenario {brief(name)}; fswmpc knows {known}") from None
    d = data.get("duration_s")
    if isinstance(d, bool) or not isinstance(d, int | float):
        raise _key(source, "duration_s", f"{brief(d)} is not a number of seconds")
    if not 0 < d <= MAX_DURATION_S:
        raise _key(source, "duration_s", f"{d:g} s is out of range; allowed: 0 < s <= {MAX_DURATION_S:g}")
    return scenario, d


def _check_run_keys(data: dict[str, Any], source: str) -> None:
    """The controller, feedback and status must be ones fswmpc weld writes."""
    from fswmpc.controllers import controller_names

    controller = data.get("controller")
    if controller not in controller_names():
        raise _key(
            source, "controller", f"{brief(controller)} is not a controller (one of {', '.join(controller_names())})"
        )
    feedback = data.get("feedback", "probe")
    if feedback not in ("probe", "shoulder"):
        raise _key(source, "feedback", f"{brief(feedback)} is not a thermocouple (probe or shoulder)")
    status = data.get("status")
    if status is not None and not isinstance(status, str):
        raise _key(source, "status", f"{_json_kind(status)}, not how the weld ended (completed, aborted, ...)")


def read_run_manifest(log_path: str | Path) -> RunManifest:
    """The run manifest beside the weld log ``log_path``, with the recipe and scenario it names.

    Read by :func:`read_file_bytes` (a regular file of at most ``MAX_MANIFEST_BYTES``) and checked:
    valid JSON, an object, the recipe's text (valid TOML, a valid recipe), a known scenario, a
    duration in seconds that a command accepts, a known controller, and the feedback and status
    fswmpc writes. Anything else is a :class:`LogFormatError` naming the manifest and the key.
    """
    path = manifest_path(log_path)
    source = str(path)
    if not os.path.lexists(path):
        raise LogFormatError(source, "file", "not found: no run manifest beside the log; fswmpc weld writes one")
    data = _manifest_object(path)
    recipe = _manifest_recipe(data, source)
    scenario, d = _manifest_scenario(data, recipe, source)
    _check_run_keys(data, source)
    scenario = scenario.with_duration(float(d)) if d > scenario.settle_s else scenario
    return RunManifest(path, data, recipe, scenario)
