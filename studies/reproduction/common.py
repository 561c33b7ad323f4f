"""Table helpers and the three tags every number of the reproduction carries."""

from __future__ import annotations

import math
from pathlib import Path

from fswmpc.recipe import Recipe, default_recipe_path, load_recipe

#: Derived from Table 1 (and the paper's inputs) and compared with the paper's value.
REPRODUCED = "reproduced"
#: A free input chosen so that a paper's figure comes out; the input and its target are named.
CALIBRATED = "calibrated"
#: An input the paper does not give, chosen and stated.
ASSUMED = "assumed"


def row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def fmt(x, nd: int = 1) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def cnc_recipe() -> Recipe:
    """The shipped stiff-machine recipe (section 5.2's 85 ms, 0.05 mm/kN per spring, so K_F 0.1 mm/kN).

    The one place its numbers live."""
    return load_recipe(default_recipe_path().with_name("cnc_mill.toml"))


class Figures:
    """Where the study writes its figures and how the document links them."""

    def __init__(self, out: Path, rel: str = "figures"):
        self.dir = out / rel
        self.rel = rel
        self.dir.mkdir(parents=True, exist_ok=True)
        self.written: set[str] = set()

    def path(self, name: str) -> str:
        self.written.add(f"{name}.png")
        return str(self.dir / f"{name}.png")

    def link(self, name: str, caption: str) -> str:
        return f"![{caption}]({self.rel}/{name}.png)"
