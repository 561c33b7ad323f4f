"""The run manifest beside every weld log: what was welded, with what, and how it ended.

``weld.csv`` gets ``weld.manifest.json``: the recipe (its path and its whole
text, so the weld can be re-run even if the file changed since), the cell
(virtual, with its faults, or the cell file and its text), the controller,
shadow and hand-over, scenario, duration, feedback, the versions of fswmpc
and its numerical libraries, the start time; and, once the weld has ended,
its status, reason, exit code and end time (and, if the log could not be
written to its end, why). It is written whole each time (a temporary file
renamed over it), so a crash leaves the start manifest, never half a file;
a write that fails (a full disk) removes its temporary file and raises.
``fswmpc report`` and ``fswmpc simulate --like`` read it.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from importlib import metadata
from pathlib import Path

from fswmpc.logformat import manifest_path
from fswmpc.recipe import Recipe, recipe_from_dict
from fswmpc.scenarios import Scenario, get_scenario

VERSIONED = ("fswmpc", "numpy", "scipy", "casadi", "daqp", "osqp", "control", "pymodbus", "pyserial")


class ManifestError(ValueError):
    """A manifest that is missing or cannot be read; the message names the file and the fix."""


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _plain(v):
    """JSON has no infinity: a fault that lasts forever is written as "inf"."""
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


def _write(path: Path, data: dict) -> None:
    text = json.dumps(_plain(data), indent=2, allow_nan=False) + "\n"
    tmp = path.with_name(path.name + ".tmp")
    try:
        with tmp.open("w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())  # a full disk shows here at the latest, before the rename
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def start_manifest(log_path: str | Path, recipe: Recipe, **run: object) -> dict:
    """Write the manifest of a weld that is starting; returns it (``finish_manifest`` completes it)."""
    source = Path(recipe.source)
    data = {
        "log": Path(log_path).name,
        "recipe": {"path": str(source), "text": source.read_text() if source.is_file() else None},
        **run,
        "versions": _versions(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "status": None,
    }
    _write(manifest_path(log_path), data)
    return data


def finish_manifest(
    log_path: str | Path, data: dict, status: str, reason: str, exit_code: int, log_error: str = ""
) -> None:
    """Complete the manifest of a weld that ended; ``log_error``: why its log is incomplete, if it is."""
    data = {
        **data,
        "status": status,
        "reason": reason,
        "exit_code": exit_code,
        "ended_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if log_error:
        data["log_error"] = log_error
    _write(manifest_path(log_path), data)


def read_manifest(log_path: str | Path) -> dict:
    path = manifest_path(log_path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ManifestError(f"{path}: no run manifest beside the log; it is written by fswmpc weld") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ManifestError(f"{path}: not a readable run manifest ({type(exc).__name__}: {exc})") from None


def recipe_of(manifest: dict) -> Recipe:
    """The recipe the weld ran with (from the text kept in the manifest)."""
    import tomllib

    r = manifest.get("recipe") or {}
    if r.get("text") is None:
        from fswmpc.recipe import load_recipe

        return load_recipe(None)
    return recipe_from_dict(tomllib.loads(r["text"]), f"{r.get('path')} (as welded)")


def scenario_of(manifest: dict, recipe: Recipe) -> Scenario:
    sc = get_scenario(manifest["scenario"], recipe)
    d = float(manifest["duration_s"])
    return sc.with_duration(d) if d > sc.settle_s else sc
