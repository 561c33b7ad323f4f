"""Typed TOML sections: frozen dataclasses validated field by field.

Recipes (the shared model and limits) and cell configuration files are both
read with this one mechanism, so every bad value produces the same kind of
message: the file, the ``[section] key``, what was found and what is allowed.
A field declares its unit, meaning and bounds in ``metadata``; see :func:`spec`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import stat
import tomllib
from collections.abc import Mapping
from pathlib import Path
from types import UnionType
from typing import Any, TypeVar, Union, get_args, get_origin, get_type_hints

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file (recipe or cell file) is malformed.

    The message names the file, the section and key, and what would be accepted.
    """

    def __init__(self, source: str, where: str, problem: str):
        self.source = one_line(source)
        self.where = one_line(where)
        self.problem = one_line(problem)
        super().__init__(f"{self.source}: {self.where}: {self.problem}")


def one_line(text: str) -> str:
    """``text`` with line breaks and other control characters escaped: an error stays one line."""
    text = str(text)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def brief(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to about ``limit`` characters (a value quoted in an error message)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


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
    step: float | None = None,
) -> Any:
    """A dataclass field with unit, description and bounds for validation.

    ``step``: the value must be a whole multiple of it (a resolution the value is sent with,
    e.g. a frame field with 2 decimals has ``step=0.01``), within :data:`STEP_TOL` of a step.
    """
    meta = {"unit": unit, "doc": doc, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices, "step": step}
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
    text = " and ".join(parts) + unit if parts else "any value" + unit
    if meta.get("step") is not None:
        text += f", in steps of {meta['step']:g}"
    return text


#: How far from a whole number of steps a value may lie, in steps (float noise: 0.1 * 3).
STEP_TOL = 1e-6


def on_step(value: float, step: float) -> bool:
    """Whether ``value`` is a whole multiple of ``step`` (within :data:`STEP_TOL` steps)."""
    q = value / step
    return abs(q - round(q)) <= STEP_TOL


def bounds_text(meta: Mapping[str, Any]) -> str:
    """What a field declared with :func:`spec` allows, e.g. ``> 0 and <= 5 s``."""
    return _allowed(meta)


def _type_name(tp: Any) -> str:
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _coerce(value: Any, tp: Any, source: str, where: str) -> Any:
    origin = get_origin(tp)
    if origin in (Union, UnionType) and type(None) in get_args(tp):  # optional: TOML has no null, so a value
        (inner,) = [a for a in get_args(tp) if a is not type(None)]
        return _coerce(value, inner, source, where)
    if origin is list:
        (inner,) = get_args(tp) or (Any,)
        if not isinstance(value, list):
            raise ConfigError(source, where, f"expected a list, got {brief(value)}")
        return [_coerce(v, inner, source, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:  # tuple[X, ...]: a list of any length, kept hashable
            if not isinstance(value, list | tuple):
                raise ConfigError(source, where, f"expected a list, got {brief(value)}")
            return tuple(_coerce(v, args[0], source, f"{where}[{i}]") for i, v in enumerate(value))
        if not isinstance(value, list | tuple) or len(value) != len(args):
            raise ConfigError(source, where, f"expected a list of {len(args)} values, got {brief(value)}")
        return tuple(_coerce(v, a, source, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, where, f"expected a number, got {brief(value)}")
        try:
            number = float(value)
        except OverflowError:  # an integer beyond any float
            raise ConfigError(source, where, f"{brief(value)} is far out of range; expected a finite number") from None
        if not math.isfinite(number):
            raise ConfigError(source, where, f"expected a finite number, got {brief(value)}")
        return number
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, where, f"expected an integer, got {brief(value)}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, where, f"expected true or false, got {brief(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, where, f"expected a string, got {brief(value)}")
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
            f"[{section}] {key_name(unknown[0])}",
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
        if meta.get("step") is not None and not on_step(value, meta["step"]):
            raise ConfigError(
                source,
                where,
                f"{value!r} is not a whole number of steps of {meta['step']:g} (the resolution it is sent with); "
                f"allowed: {_allowed(meta)}",
            )
    if meta.get("choices") and value not in meta["choices"]:
        raise ConfigError(source, where, f"{brief(value)} is not allowed; allowed: {_allowed(meta)}")


def key_name(key: str) -> str:
    """A TOML key as written in a message: bare if it is a plain name, else quoted and cut short."""
    if key and len(key) <= 40 and all(c.isalnum() or c in "_-" for c in key) and key.isascii():
        return key
    return brief(key, 40)


#: Largest TOML file read [bytes]: recipes and cell files are a few kB; 64 MiB is no such file.
MAX_TOML_BYTES = 64 * 2**20


_NOT_REGULAR = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _not_regular(mode: int, expected: str) -> str | None:
    """Why a file of this ``st_mode`` is not read (None for a regular file)."""
    if stat.S_ISREG(mode):
        return None
    what = next((name for test, name in _NOT_REGULAR if test(mode)), "not a regular file")
    if what == "a directory":
        return f"is a directory; {expected}"
    return f"is {what}, not a regular file; fswmpc reads regular files only: {expected}"


def read_regular_file(path: str | Path, kind: str, max_bytes: int, error: type[Exception] = ConfigError) -> bytes:
    """The bytes of the regular file at ``path`` (at most ``max_bytes``), or ``error`` naming it.

    The one way fswmpc opens a user's file (recipes, cell files, logs, manifests). A FIFO, a
    device (``/dev/zero``), a socket or a directory is refused from its status before it is opened,
    and again from the open file's (opened non-blocking, so a file swapped for a FIFO meanwhile
    cannot make it wait); a file over
    ``max_bytes`` is refused from its size, and reading stops one byte past the limit whatever the
    file does meanwhile. ``error`` is called as ``error(source, "file", problem)``; ``kind`` says
    what was expected ("CSV", "JSON").
    """
    path = Path(path)
    source = str(path)
    expected = f"give the path of an existing {kind} file"

    def fail(exc: OSError) -> Exception:
        if isinstance(exc, FileNotFoundError):
            return error(source, "file", f"not found; {expected}")
        if isinstance(exc, PermissionError):
            return error(source, "file", "cannot be read: permission denied; allow reading it or copy it")
        return error(source, "file", f"cannot be read: {exc.strerror or exc}; {expected}")

    def check(st: os.stat_result) -> None:
        problem = _not_regular(st.st_mode, expected)
        if problem:
            raise error(source, "file", problem)
        if st.st_size > max_bytes:
            raise too_large()

    def too_large() -> Exception:
        return error(
            source, "file", f"larger than {max_bytes / 2**20:g} MiB; not a {kind} file fswmpc reads (wrong file?)"
        )

    try:
        check(os.stat(path))
        flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
        fd = os.open(path, flags)
    except OSError as exc:
        raise fail(exc) from None
    try:
        check(os.fstat(fd))
        chunks, size = [], 0
        while size <= max_bytes:
            chunk = os.read(fd, min(2**20, max_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise fail(exc) from None
    finally:
        os.close(fd)
    if size > max_bytes:
        raise too_large()
    return b"".join(chunks)


def read_user_file(path: str | Path, kind: str, max_bytes: int, error: type[Exception] = ConfigError) -> str:
    """The text of a user's file (UTF-8, a leading BOM dropped), or ``error`` naming the file.

    ``kind`` says what was expected ("TOML", "CSV"); missing files, directories,
    unreadable files, files over ``max_bytes`` and binary files (not UTF-8, or
    with NUL bytes) each get a one-line message instead of an OSError or a
    UnicodeDecodeError. ``error`` is called as ``error(source, "file", problem)``
    (ConfigError, or e.g. LogFormatError for logs).
    """
    data = read_regular_file(path, kind, max_bytes, error)  # a FIFO or a device is refused, never waited on
    return decode_text(data, str(path), kind, error)


def decode_text(
    data: bytes, source: str, kind: str, error: type[Exception] = ConfigError, lenient: bool = False
) -> str:
    """``data`` as text: UTF-8, a leading byte-order mark dropped. Strictly, NUL bytes and bytes that
    are not UTF-8 are ``error(source, "file", problem)`` naming the offset; ``lenient`` (the log of
    a weld that crashed) replaces what is not UTF-8 instead."""
    if lenient:
        text = data.decode("utf-8", errors="replace")
    else:
        if b"\0" in data:
            raise error(source, "file", f"not a text file (UTF-8 {kind} expected): NUL byte at offset {data.index(0)}")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise error(
                source,
                "file",
                f"not a text file (UTF-8 {kind} expected): byte 0x{data[exc.start]:02x} at offset {exc.start} "
                "is not UTF-8",
            ) from None
    return text.removeprefix("\ufeff")


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; unreadable, binary or oversized files and syntax errors become ConfigError.

    Numbers must be finite anywhere in the file: TOML's ``nan`` and ``inf``
    are refused here, with the key that holds them.
    """
    path = Path(path)
    text = read_user_file(path, "TOML", MAX_TOML_BYTES)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "TOML syntax", str(exc)) from None
    except RecursionError:
        raise ConfigError(str(path), "TOML syntax", "arrays or tables nested too deeply") from None
    _check_finite(data, str(path), [])
    return data


def _check_finite(value: Any, source: str, keys: list[str]) -> None:
    """Raise ConfigError at the first nan or inf in a parsed TOML document."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(source, _toml_where(keys), f"{value!r} is not a finite number; give a finite value")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite(v, source, [*keys, key_name(k)])
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_finite(v, source, [*keys[:-1], f"{keys[-1]}[{i}]"] if keys else [f"[{i}]"])


def _toml_where(keys: list[str]) -> str:
    """``[a.b] c[1]`` for the key path a, b, c[1]."""
    if len(keys) == 1:
        return keys[0]
    return f"[{'.'.join(keys[:-1])}] {keys[-1]}"
