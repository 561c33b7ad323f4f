"""The import graph of fswmpc: no circle, and no import from a lower layer up to a higher one.

Every module under ``fswmpc/`` is parsed with :mod:`ast`; every ``import`` and ``from ... import``
counts, at the top of a module and inside functions alike (an import moved into a function
still ties the two modules: it only hides the tie until the function runs). Imports under
``if TYPE_CHECKING:`` are left out: they are never executed and only name types. ``from P import
N`` is an edge to the module ``P.N`` when that is a module, else to ``P`` itself (its
``__init__``).

LAYERS, lowest first, is the order the package is built in: a module may import from its own
layer and from those below it. A module that is in no layer fails the test, so a new package is
placed on purpose. What still breaks the rules is listed in KNOWN_CIRCLES and KNOWN_UPWARD: the
lists may only shrink. A circle or an upward import that is not listed fails, and so does a
listed one that is gone (strike it from the list).
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "fswmpc"

#: lowest first; a module belongs to the longest prefix that names it
LAYERS: tuple[tuple[str, ...], ...] = (
    # what every part reads: the TOML schema, signals, a period's measurement, the process equations
    # (7)-(8) on Table 1's numbers, the cell I/O contract, the weld verdict's rules, process settings,
    # the columns of a run's record, the robot program's phases
    (
        "fswmpc.schema",
        "fswmpc.signals",
        "fswmpc.measurement",
        "fswmpc.realtime",
        "fswmpc.threads",
        "fswmpc.verdict",
        "fswmpc.process",
        "fswmpc.cellio",
        "fswmpc.record",
        "fswmpc.phases",
    ),
    ("fswmpc.recipe",),  # the one description of a weld cell and its controllers
    ("fswmpc.limits", "fswmpc.scenarios", "fswmpc.process_scale"),
    ("fswmpc.models", "fswmpc.metrics"),  # the discrete model, the simulated cell; a run's metrics
    ("fswmpc.controllers", "fswmpc.plots", "fswmpc.logformat"),
    ("fswmpc.trace", "fswmpc.drivers"),  # the record of a run; the devices and the virtual cell
    ("fswmpc.runtime",),  # the control loop and the live weld's run
    ("fswmpc.loop",),  # the simulator: the runtime's run in virtual time
    ("fswmpc.analysis", "fswmpc.identification", "fswmpc.robustness", "fswmpc.learning", "fswmpc.batch"),
    ("fswmpc.commands",),
    ("fswmpc.cli", "fswmpc.__main__", "fswmpc"),  # the command line; the package's public names
)

#: circles still in the code (each a set of modules that import each other), to be opened: none left
KNOWN_CIRCLES: set[frozenset[str]] = set()

#: imports from a lower layer up to a higher one still in the code: (importer, imported)
KNOWN_UPWARD: set[tuple[str, str]] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST):
    """Every import node of ``tree`` outside ``if TYPE_CHECKING:`` blocks, at any depth."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                yield from _imports(ast.Module(body=[child], type_ignores=[]))
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        yield from _imports(node)


def import_graph() -> dict[str, dict[str, int]]:
    """module -> {imported module: first line}, fswmpc modules only."""
    modules = _modules()

    def resolve(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, dict[str, int]] = defaultdict(dict)
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in _imports(ast.parse(path.read_text(), str(path))):
            targets: list[str | None] = []
            if isinstance(node, ast.Import):
                targets = [resolve(a.name) for a in node.names if a.name.startswith("fswmpc")]
            else:
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join([*parts, base] if base else parts)
                if base == "fswmpc" or base.startswith("fswmpc."):
                    named = [f"{base}.{a.name}" for a in node.names]
                    targets = [n if n in modules else resolve(base) for n in named]
            for target in targets:
                if target and target != name:
                    graph[name].setdefault(target, node.lineno)
        graph.setdefault(name, {})
    return dict(graph)


def circles(graph: dict[str, dict[str, int]]) -> set[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: set[frozenset[str]] = set()

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.add(frozenset(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def layer_of(module: str) -> int | None:
    best: tuple[int, int] | None = None  # (prefix length, layer)
    for i, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            # the package's own face, "fswmpc", is one module: it holds no other by its prefix
            if module == prefix or (prefix != "fswmpc" and module.startswith(prefix + ".")):
                if best is None or len(prefix) > best[0]:
                    best = (len(prefix), i)
    return None if best is None else best[1]


def test_every_module_has_a_layer():
    unplaced = sorted(m for m in _modules() if layer_of(m) is None)
    assert not unplaced, f"modules in no layer of LAYERS (place them): {unplaced}"


def test_no_new_import_circle_and_the_known_ones_only_shrink():
    found = circles(import_graph())
    new = [sorted(c) for c in found - KNOWN_CIRCLES]
    gone = [sorted(c) for c in KNOWN_CIRCLES - found]
    assert not new, f"import circles not in KNOWN_CIRCLES: {new}"
    assert not gone, f"circles opened (or changed): strike or update them in KNOWN_CIRCLES: {gone}"


def test_no_new_upward_import_and_the_known_ones_only_shrink():
    graph = import_graph()
    found = {}
    for a, targets in graph.items():
        la = layer_of(a)
        for b, line in targets.items():
            lb = layer_of(b)
            if la is not None and lb is not None and lb > la:
                found[(a, b)] = line
    new = [f"{a}:{line} imports {b} (layer {layer_of(a)} -> {layer_of(b)})" for (a, b), line in found.items()]
    new = sorted(n for n, key in zip(new, found, strict=True) if key not in KNOWN_UPWARD)
    gone = sorted(KNOWN_UPWARD - set(found))
    assert not new, "imports from a lower layer up to a higher one:\n" + "\n".join(new)
    assert not gone, f"upward imports removed: strike them from KNOWN_UPWARD: {gone}"


def test_the_graph_sees_function_level_and_skips_type_checking_imports():
    """The checks are not vacuous: a function-level import is an edge, a TYPE_CHECKING one is not."""
    graph = import_graph()
    assert "fswmpc.runtime.run" in graph["fswmpc.loop"]  # top level
    assert "fswmpc.recipe.writing" in graph["fswmpc.recipe"]  # inside write_derived_recipe
    assert "fswmpc.recipe" not in graph["fswmpc.process"]  # type hints only
    assert len(graph) > 100 and sum(len(t) for t in graph.values()) > 400
