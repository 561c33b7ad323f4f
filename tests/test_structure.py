"""The house's size rules: no module of the package, its studies or its benchmarks over 400 lines,
no function or method over 80 (its docstring counted). A longer one is split where it has parts;
the test names every offender with its length, so the fix starts from the report."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TREES = ("fswmpc", "studies", "benchmarks")
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80


def _files() -> list[Path]:
    return sorted(p for tree in TREES for p in (ROOT / tree).rglob("*.py"))


def long_modules(limit: int = MAX_MODULE_LINES) -> list[tuple[str, int]]:
    out = []
    for p in _files():
        n = len(p.read_text(encoding="utf-8").splitlines())
        if n > limit:
            out.append((str(p.relative_to(ROOT)), n))
    return out


def long_functions(limit: int = MAX_FUNCTION_LINES) -> list[tuple[str, str, int]]:
    out = []
    for p in _files():
        tree = ast.parse(p.read_text(encoding="utf-8"), str(p))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    out.append((str(p.relative_to(ROOT)), node.name, n))
    return out


def test_no_module_is_over_400_lines():
    assert not long_modules(), long_modules()


def test_no_function_is_over_80_lines():
    assert not long_functions(), long_functions()


def test_the_rules_see_what_they_measure():
    """Not vacuous: at a lower limit the same scan finds modules and functions."""
    assert len(_files()) > 100
    assert long_modules(200) and long_functions(40)
