"""Writing a recipe derived from another (``tune --out``, ``select --out``, a sweep's worst draws).

A recipe is a document a welding engineer reads: its comments carry the units, where each
value comes from and what was assumed. A derived recipe is therefore the source file's own
document (tomlkit keeps its comments, order and layout) edited to hold the new table: a value
that did not change keeps its line as it was; one that changed keeps its comment, with the
value it had appended (``(was 75)``); a new key gets its unit and meaning from the section's
field documentation; a key or section the table no longer has is removed. ``[uncertainty]``
entries are inline tables, one line per key, as the shipped recipes write them.

The first line is the derived recipe's description (``fswmpc recipe list`` reads it), the
second names the source file.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

import tomlkit
from tomlkit.items import Item, Table

from fswmpc.recipe.controllers import CONTROLLER_PARAMS
from fswmpc.recipe.feedforward import FeedforwardParams
from fswmpc.recipe.loading import Recipe, recipe_description, recipe_from_dict, recipe_text
from fswmpc.recipe.material import MaterialParams
from fswmpc.recipe.sections import CellParams, Limits, ModelParams, OperatingPoint, WeldParams
from fswmpc.recipe.supervisor import SupervisorParams
from fswmpc.schema import ConfigError

#: A changed value's comment ends with the value the source had; an older note is replaced.
_WAS = re.compile(r"\s*\(was [^()]*\)$")


def _field_docs(path: tuple[str, ...]) -> dict[str, str]:
    """key -> "unit, meaning" of the section at ``path`` (empty for a section without a class)."""
    classes = {
        ("model",): ModelParams,
        ("plant",): ModelParams,
        ("operating_point",): OperatingPoint,
        ("limits",): Limits,
        ("cell",): CellParams,
        ("material",): MaterialParams,
        ("weld",): WeldParams,
        ("supervisor",): SupervisorParams,
        ("feedforward",): FeedforwardParams,
        **{("controller", name): cls for name, cls in CONTROLLER_PARAMS.items()},
    }
    cls = classes.get(path)
    if cls is None:
        return {}
    out = {}
    for f in dataclasses.fields(cls):
        unit, doc = f.metadata.get("unit", ""), f.metadata.get("doc", "")
        out[f.name] = ", ".join(x for x in (unit, doc) if x)
    return out


def _plain(x: Any) -> Any:
    return x.unwrap() if hasattr(x, "unwrap") else x


def _value_item(value: Any, inline: bool) -> Item:
    if inline and isinstance(value, dict):
        it = tomlkit.inline_table()
        it.update(value)
        return it
    return tomlkit.item(value)


def _short(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _edit(container, table: dict[str, Any], path: tuple[str, ...]) -> None:
    """Make ``container`` (a tomlkit document or table) hold ``table``, keeping what did not change."""
    for key in [k for k in container if k not in table]:
        del container[key]
    docs = _field_docs(path)
    inline = path == ("uncertainty",)
    for key, value in table.items():
        if isinstance(value, dict) and not inline:
            sub = container.get(key)
            if not isinstance(sub, Table):
                sub = tomlkit.table(is_super_table=all(isinstance(v, dict) for v in value.values()) and bool(value))
                container[key] = sub
            _edit(sub, value, (*path, key))
            continue
        if key in container:
            old = container[key]
            if _plain(old) == value and type(_plain(old)) is type(value):
                continue
            comment = old.trivia.comment if isinstance(old, Item) else ""
            item = _value_item(value, inline)
            # a replaced inline table (an [uncertainty] entry) says where it comes from itself
            text = "" if isinstance(value, dict) else _WAS.sub("", comment.removeprefix("#").strip())
            note = f"(was {_short(_plain(old))})" if not isinstance(value, dict | list) else ""
            if text or note:
                item.comment(" ".join(x for x in (text, note) if x))
                if isinstance(old, Item):  # the comment where it was, as far as the new value allows
                    column = len(f"{key} = {old.as_string()}") + len(old.trivia.comment_ws)
                    item.trivia.comment_ws = " " * max(1, column - len(f"{key} = {item.as_string()}"))
            container[key] = item
        else:
            item = _value_item(value, inline)
            if docs.get(key):
                item.comment(docs[key])
            container[key] = item


def derived_recipe_text(table: dict[str, Any], base: Recipe, why: str, notes: tuple[str, ...] = ()) -> str:
    """The text of a recipe holding ``table``, derived from the recipe ``base`` (module docstring);
    ``notes``: more comment lines for its head."""
    try:
        doc = tomlkit.parse(recipe_text(base.source))
    except (ConfigError, OSError, tomlkit.exceptions.TOMLKitError):
        doc = tomlkit.document()  # a recipe built in memory: no document to keep
    _edit(doc, table, ())
    lines = tomlkit.dumps(doc).splitlines()
    head = [f"# fswmpc recipe: {recipe_description(base)}; {why}", f"# from {base.source}"]
    head += [f"# {n}" for n in notes]
    if lines and lines[0].startswith("# fswmpc recipe:"):
        lines = lines[2:] if len(lines) > 1 and lines[1].startswith("# from ") else lines[1:]
    elif lines and lines[0].strip():
        head.append("")
    return "\n".join([*head, *lines]) + "\n"


def write_derived_recipe(
    path: str | Path, table: dict[str, Any], base: Recipe, why: str, notes: tuple[str, ...] = ()
) -> None:
    """Write ``table`` (validated first, and read back to the same table) as a recipe derived from
    ``base`` (module docstring); ``notes``: more comment lines for its head."""
    recipe_from_dict(table, str(path))  # what is written is a valid recipe
    text = derived_recipe_text(table, base, why, notes)
    if tomlkit.parse(text).unwrap() != table:  # the document says what the table says, nothing else
        raise RuntimeError(f"{path}: the edited recipe document does not read back as the derived table")
    Path(path).write_text(text)
