"""The one record of a run, simulated or welded: :class:`Trace`.

As python-control returns one ``TimeResponseData`` from every simulation,
every run in fswmpc becomes one :class:`Trace`: the control-period columns
(``t_s``, set-points, measurements, commands, applied commands, timing,
guard and fall-back flags, and, from a simulation, the true outputs) with
the scenario and the recipe they belong to. The loop's rows make one
(:meth:`Trace.from_rows`, for the simulator and the live weld alike), a live
weld's log reads back as one (:meth:`Trace.from_log`), and the metrics
(:mod:`fswmpc.metrics`), the figures (:mod:`fswmpc.plots`), the simulator's
log (written for a simulation and a weld alike by :mod:`fswmpc.runtime.log`) and ``fswmpc report`` read
it. It is a read-only mapping of column name to array.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

import numpy as np

from fswmpc.logformat import NON_PERIOD_ROWS


class Trace(Mapping[str, np.ndarray]):
    """Control-period columns of one run, with its scenario and recipe (see module docstring)."""

    def __init__(self, columns: Mapping[str, np.ndarray], scenario, recipe, controller: str = ""):
        n = {len(v) for v in columns.values()}
        if len(n) > 1:
            raise ValueError(f"trace columns differ in length: {sorted(n)}")
        self._cols = {k: np.asarray(v, float) for k, v in columns.items()}
        self.scenario = scenario
        self.recipe = recipe
        self.controller = controller

    def __getitem__(self, name: str) -> np.ndarray:
        return self._cols[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._cols)

    def __len__(self) -> int:
        return len(self._cols)

    @property
    def n(self) -> int:
        """Number of control periods."""
        return len(self._cols["t_s"]) if "t_s" in self._cols else 0

    @classmethod
    def from_rows(cls, rows: Iterable[Mapping], scenario, recipe, controller: str = "", names=None) -> Trace:
        """The numeric columns of the loop's rows (``names``: these, NaN where a row has none)."""
        rows = list(rows)
        if names is None:
            names = (
                [k for k, v in rows[0].items() if isinstance(v, int | float) and not isinstance(v, bool)]
                if rows
                else []
            )
        return cls({k: np.array([_num(r.get(k)) for r in rows]) for k in names}, scenario, recipe, controller)

    @classmethod
    def from_log(cls, path: str | Path, scenario, recipe, controller: str = "") -> Trace:
        """A live weld's log (control periods only; a last row cut by a crash is left out)."""
        text = Path(path).read_text(encoding="utf-8", errors="replace")
        if text and not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]
        rows = [r for r in csv.DictReader(text.splitlines()) if r.get("action", "") not in NON_PERIOD_ROWS]
        names = [k for k in (rows[0] if rows else {}) if _numeric_column(rows, k)]
        return cls({k: np.array([_num(r[k]) for r in rows]) for k in names}, scenario, recipe, controller)

    def metrics(self):
        """The metrics of :mod:`fswmpc.metrics` (None before the settling window is over)."""
        from fswmpc.metrics import compute_metrics

        if self.n < 2 or np.count_nonzero(self["t_s"] >= self.scenario.settle_s) < 2:
            return None
        return compute_metrics(self)


def _num(v) -> float:
    if v is None or v == "":
        return math.nan
    if isinstance(v, bool):
        return float(v)
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _numeric_column(rows: list[dict], name: str) -> bool:
    """A column whose non-empty cells are numbers (phase, state, event ... are not)."""
    for r in rows[:50]:
        v = r.get(name, "")
        if v:
            try:
                float(v)
            except ValueError:
                return False
    return True
