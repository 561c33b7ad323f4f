"""The one record of a run, simulated or welded: :class:`Trace`.

As python-control returns one ``TimeResponseData`` from every simulation,
every run in fswmpc becomes one :class:`Trace`: the numeric columns of the
run's record (:data:`fswmpc.record.NUMBER_COLUMNS`: ``t_s``, set-points,
measurements, commands, applied commands, timing, guard and fall-back flags,
and, from a simulation, the process's own outputs; NaN where the run has
none) with the scenario and the recipe they belong to. A run in memory and
the same run read back from its log hold the same columns. The loop's rows make one
(:meth:`Trace.from_rows`, for the simulator and the live weld alike), a live
weld's log reads back as one (:meth:`Trace.from_log`), and the metrics
(:mod:`fswmpc.metrics`), the figures (:mod:`fswmpc.plots`), the simulator's
log (written for a simulation and a weld alike by :mod:`fswmpc.runtime.log`) and ``fswmpc report`` read
it. It is a read-only mapping of column name to array.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

import numpy as np

from fswmpc.logformat import is_period, log_number, read_log_rows
from fswmpc.record import NUMBER_COLUMNS, by_name
from fswmpc.record import unit as column_unit

__all__ = ["Trace", "column_unit"]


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

    def column(self, name: str) -> np.ndarray:
        """The column ``name``, all NaN where the run has none (a real cell's log has no process
        outputs, an older log no position)."""
        return self._cols[name] if name in self._cols else np.full(self.n, math.nan)

    @classmethod
    def from_rows(cls, rows: Iterable[Mapping], scenario, recipe, controller: str = "", names=None) -> Trace:
        """The numeric columns of rows -- the loop's own, or a log's text rows: every column of
        :data:`fswmpc.record.NUMBER_COLUMNS` (or of ``names``), NaN where a row has none."""
        rows = list(rows)
        names = NUMBER_COLUMNS if names is None else names
        return cls({k: np.array([log_number(r.get(k)) for r in rows]) for k in names}, scenario, recipe, controller)

    @classmethod
    def from_log(cls, path: str | Path, scenario, recipe, controller: str = "") -> Trace:
        """A live weld's log (control periods only; a last row cut by a crash is left out)."""
        rows, _ = read_log_rows(path)
        return cls.from_rows([r for r in rows if is_period(r)], scenario, recipe, controller)

    @property
    def units(self) -> dict[str, str]:
        """Each column's unit (:mod:`fswmpc.record`: ``T_degC`` degC, ``z_cmd_mm`` mm, ``rpm_cmd`` rpm;
        "" for flags and counts), as python-control labels its signals."""
        return {name: column_unit(name) for name in self._cols}

    @property
    def meanings(self) -> dict[str, str]:
        """What each column is (:attr:`fswmpc.record.Column.meaning`; "" for a column of no record)."""
        return {name: _meaning(name) for name in self._cols}

    def to_pandas(self):
        """The run as a pandas ``DataFrame``: one row per control period indexed by ``t_s``, one
        column per signal; ``attrs`` hold the units, the scenario, the controller and the recipe's
        file (pandas is optional: ``pip install pandas``)."""
        try:
            import pandas as pd
        except ImportError as exc:  # not a dependency of the package: only this export needs it
            raise ImportError("Trace.to_pandas needs pandas: pip install pandas") from exc
        index = pd.Index(self.column("t_s"), name="t_s")
        frame = pd.DataFrame({k: v for k, v in self._cols.items() if k != "t_s"}, index=index)
        frame.attrs.update(
            units=self.units,
            meanings=self.meanings,
            scenario=getattr(self.scenario, "name", str(self.scenario)),
            controller=self.controller,
            recipe=getattr(self.recipe, "source", ""),
        )
        return frame

    def metrics(self):
        """The metrics of :mod:`fswmpc.metrics` (None before the settling window is over)."""
        from fswmpc.metrics import compute_metrics

        if self.n < 2 or np.count_nonzero(self["t_s"] >= self.scenario.settle_s) < 2:
            return None
        return compute_metrics(self)


def _meaning(name: str) -> str:
    try:
        return by_name(name).meaning
    except KeyError:
        return ""
