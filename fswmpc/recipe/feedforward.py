"""The ``[feedforward]`` section: command offsets indexed by position along the seam.

Much of what disturbs a weld comes back at the same place on the seam each time the part is
welded (a change of backing plate, clamps that sink heat, the heat build-up before a corner).
A cell that has welded the part before knows where, so it can act before the measurement shows
it: this table of spindle-speed and z* offsets, by position in mm along the seam, is added to
every controller's command (the MPC also sees it over its horizon) and then goes through the
same bounds, rate limits and supervisor as any command. Between the grid points the offsets are
joined linearly; before the first and after the last point they hold the end values.

``fswmpc learn`` writes it (:mod:`fswmpc.learning`), with its learning state: the error of the
welds made with each table so far, the best table and its error, and, once the errors stopped
falling, why learning stopped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fswmpc.recipe.sections import Limits, _require
from fswmpc.schema import ConfigError, spec

#: Most grid points a table may have (a 10 m seam at 0.1 mm).
MAX_POINTS = 100_000


@dataclass(frozen=True)
class FeedforwardParams:
    """Offsets of w* [rpm] and z* [mm] by position along the seam [mm], and the learning state."""

    position_mm: list[float] = spec(unit="mm", doc="grid along the seam, strictly increasing (2 points or more)")
    rpm: list[float] = spec(unit="rpm", doc="spindle speed offset at each grid point")
    z_mm: list[float] = spec(unit="mm", doc="z* offset at each grid point (larger = deeper)")
    errors: list[float] = spec([], doc="learning: normalised RMS error of the welds made with each table, oldest first")
    best_error: float = spec(-1.0, doc="learning: lowest error so far (-1: none yet)", ge=-1)
    best_rpm: list[float] = spec([], unit="rpm", doc="learning: the rpm offsets of the best table ([] = none)")
    best_z_mm: list[float] = spec([], unit="mm", doc="learning: the z* offsets of the best table ([] = none)")
    stopped: str = spec("", doc="learning: why learning stopped ('' while it goes on)")
    _grid: np.ndarray = field(init=False, repr=False, compare=False, default=None)
    _rpm: np.ndarray = field(init=False, repr=False, compare=False, default=None)
    _z: np.ndarray = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_grid", np.asarray(self.position_mm, float))
        object.__setattr__(self, "_rpm", np.asarray(self.rpm, float))
        object.__setattr__(self, "_z", np.asarray(self.z_mm, float))

    def at(self, position_mm: float) -> tuple[float, float]:
        """(rpm, mm) offsets at one position."""
        g = self._grid
        return float(np.interp(position_mm, g, self._rpm)), float(np.interp(position_mm, g, self._z))

    def along(self, position_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rpm, mm) offsets at many positions."""
        g = self._grid
        return np.interp(position_mm, g, self._rpm), np.interp(position_mm, g, self._z)

    def table(self) -> dict:
        """The section as a TOML table (what ``fswmpc learn`` writes)."""
        out = {"position_mm": list(map(float, self.position_mm)), "rpm": list(map(float, self.rpm))}
        out["z_mm"] = list(map(float, self.z_mm))
        out["errors"] = list(map(float, self.errors))
        out["best_error"] = float(self.best_error)
        out["best_rpm"] = list(map(float, self.best_rpm))
        out["best_z_mm"] = list(map(float, self.best_z_mm))
        out["stopped"] = self.stopped
        return out


def check_feedforward(ff: FeedforwardParams, limits: Limits, source: str) -> None:
    """Cross-checks: one grid for every column, strictly increasing, offsets inside the actuator range."""
    n = len(ff.position_mm)
    where = "[feedforward] position_mm"
    _require(2 <= n <= MAX_POINTS, source, where, f"{n} points; allowed: 2 to {MAX_POINTS} grid points")
    steps = np.diff(ff._grid)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0)) + 1
        raise ConfigError(source, f"{where}[{i}]", "positions must increase strictly along the seam")
    spans = {
        "rpm": (limits.rpm_max - limits.rpm_min, "rpm", "rpm_min..rpm_max"),
        "z_mm": (limits.z_max_mm - limits.z_min_mm, "mm", "z_min_mm..z_max_mm"),
    }
    for key, best in (("rpm", "best_rpm"), ("z_mm", "best_z_mm")):
        span, unit, rng = spans[key]
        for name, values, allow_empty in ((key, getattr(ff, key), False), (best, getattr(ff, best), True)):
            if allow_empty and not values:
                continue
            _require(
                len(values) == n,
                source,
                f"[feedforward] {name}",
                f"{len(values)} values for {n} positions; give one value per position_mm"
                + (" (or [] for none)" if allow_empty else ""),
            )
            for i, v in enumerate(values):
                if not abs(v) <= span:
                    raise ConfigError(
                        source,
                        f"[feedforward] {name}[{i}]",
                        f"{v:g} {unit} is more than the whole actuator range ([limits] {rng}: {span:g} {unit}); "
                        f"allowed: |offset| <= {span:g} {unit}",
                    )
    _require(
        bool(ff.best_rpm) == bool(ff.best_z_mm) == (ff.best_error >= 0),
        source,
        "[feedforward] best_error",
        "best_error, best_rpm and best_z_mm go together: all set (written by fswmpc learn) or all left out",
    )
    for i, e in enumerate(ff.errors):
        if not (math.isfinite(e) and e >= 0):
            raise ConfigError(source, f"[feedforward] errors[{i}]", f"{e:g}; allowed: a finite number >= 0")
