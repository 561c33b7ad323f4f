"""Typed TOML sections: frozen dataclasses validated field by field.

Recipes (the shared model and limits) and cell configuration files are both
read with this one mechanism, so every bad value produces the same kind of
message: the file, the ``[section] key``, what was found and what is allowed.
A field declares its unit, meaning and bounds in ``metadata``; see :func:`spec`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file (recipe or cell file) is malformed.

    The message names the file, the section and key, and what would be accepted.
    """

    def __init__(self, source: str, where: str, problem: str):
        self.source = source
        self.where = where
        self.problem = problem
        super().__init__(f"{source}: {where}: {problem}")


def spec(
    default: Any = dataclasses.MISSING,
    *,
    unit: str = "",
    doc: str = "",
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """A dataclass field with unit, description and bounds for validation."""
    meta = {"unit": unit, "doc": doc, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices}
    if isinstance(default, list | dict):
        value = default
        return dataclasses.field(default_factory=lambda: type(value)(value), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _allowed(meta: Mapping[str, Any]) -> str:
    parts = []
    if meta.get("gt") is not None:
        parts.append(f"> {meta['gt']:g}")
    if meta.get("ge") is not None:
        parts.append(f">= {meta['ge']:g}")
    if meta.get("lt") is not None:
        parts.append(f"< {meta['lt']:g}")
    if meta.get("le") is not None:
        parts.append(f"<= {meta['le']:g}")
    if meta.get("choices"):
        parts.append("one of " + ", ".join(repr(c) for c in meta["choices"]))
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    return " and ".join(parts) + unit if parts else "any value" + unit


def _type_name(tp: Any) -> str:
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _coerce(value: Any, tp: Any, source: str, where: str) -> Any:
    origin = get_origin(tp)
    if origin is list:
        (inner,) = get_args(tp) or (Any,)
        if not isinstance(value, list):
            raise ConfigError(source, where, f"expected a list, got {value!r}")
        return [_coerce(v, inner, source, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list | tuple) or len(value) != len(args):
            raise ConfigError(source, where, f"expected a list of {len(args)} values, got {value!r}")
        return tuple(_coerce(v, a, source, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, where, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(source, where, f"expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, where, f"expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, where, f"expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, where, f"expected a string, got {value!r}")
        return value
    if tp is Any:
        return value
    raise TypeError(f"unsupported field type {tp!r} at {where}")


def build(cls: type[T], table: Mapping[str, Any], source: str, section: str) -> T:
    """Build dataclass ``cls`` from a TOML table, checking keys, types and bounds."""
    if not isinstance(table, Mapping):
        raise ConfigError(source, f"[{section}]", f"expected a table, got {table!r}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ConfigError(
            source,
            f"[{section}] {unknown[0]}",
            f"unknown key; allowed keys: {', '.join(fields)}",
        )
    values: dict[str, Any] = {}
    for name, f in fields.items():
        where = f"[{section}] {name}"
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(
                    source, where, f"missing required key ({_type_name(hints[name])}, {_allowed(f.metadata)})"
                )
            continue
        value = _coerce(table[name], hints[name], source, where)
        check_bounds(value, f.metadata, source, where)
        values[name] = value
    return cls(**values)


def check_bounds(value: Any, meta: Mapping[str, Any], source: str, where: str) -> None:
    """Raise ConfigError if ``value`` violates the bounds declared in ``meta``."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        bad = (
            (meta.get("gt") is not None and not value > meta["gt"])
            or (meta.get("ge") is not None and not value >= meta["ge"])
            or (meta.get("lt") is not None and not value < meta["lt"])
            or (meta.get("le") is not None and not value <= meta["le"])
        )
        if bad:
            raise ConfigError(source, where, f"{value!r} is out of range; allowed: {_allowed(meta)}")
    if meta.get("choices") and value not in meta["choices"]:
        raise ConfigError(source, where, f"{value!r} is not allowed; allowed: {_allowed(meta)}")


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; syntax errors become ConfigError naming the file."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(str(path), "file", "not found; give the path of an existing TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "TOML syntax", str(exc)) from None
