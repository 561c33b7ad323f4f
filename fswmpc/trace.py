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

import math
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

import numpy as np

from fswmpc.logformat import is_period, log_number, read_log_rows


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
        """The numeric columns of rows -- the loop's own, or a log's text rows (``names``: these, NaN
        where a row has none)."""
        rows = list(rows)
        if names is None:
            names = [k for k in (rows[0] if rows else {}) if _numeric_column(rows, k)]
        return cls({k: np.array([log_number(r.get(k)) for r in rows]) for k in names}, scenario, recipe, controller)

    @classmethod
    def from_log(cls, path: str | Path, scenario, recipe, controller: str = "") -> Trace:
        """A live weld's log (control periods only; a last row cut by a crash is left out)."""
        rows, _ = read_log_rows(path)
        return cls.from_rows([r for r in rows if is_period(r)], scenario, recipe, controller)

    @property
    def units(self) -> dict[str, str]:
        """Each column's unit, read from its name (``T_degC`` degC, ``z_cmd_mm`` mm, ``rpm_cmd`` rpm;
        "" for flags and counts), as python-control labels its signals."""
        return {name: column_unit(name) for name in self._cols}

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


def _numeric_column(rows: list[Mapping], name: str) -> bool:
    """A column of numbers: numeric values, or text cells that parse (phase, state, event do not;
    the loop's flags, True / False, are left out)."""
    for r in rows[:50]:
        v = r.get(name)
        if isinstance(v, bool):
            return False
        if isinstance(v, str) and v and math.isnan(log_number(v)):
            return False
        if not isinstance(v, str | int | float | type(None)):
            return False
    return True


#: Units by the end of a column's name, longest first (``z_cmd_mm`` is mm, ``t_s`` s, ``step_ms`` ms).
_UNIT_SUFFIXES = (("_degC", "degC"), ("_Nm", "N m"), ("_ms", "ms"), ("_mm", "mm"), ("_N", "N"), ("_s", "s"))


def column_unit(name: str) -> str:
    """The unit of a run's column by the house's naming (a unit suffix; spindle speeds start with rpm)."""
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return "rpm" if name.startswith("rpm") or name == "drive_rpm" else ""
