"""``[scenario.NAME]``: a recipe's own experiments, usable everywhere a scenario name is.

A lab that welds its own parts wants its controllers judged on its own seams: a set-point
schedule, a heat sink it knows is there, a surface it knows falls away. Each table describes one
experiment in the recipe's absolute units (never mapped: :mod:`fswmpc.process_scale` maps only
the paper's built-in experiments):

```toml
[scenario.lap_joint]
title = "Lap joint over the clamp"   # optional (default: the name)
duration_s = 30.0
settle_s = 3.0                       # metrics after this (default 3 s)
loops = "both"                       # none | temperature | force | both (default both)
T_ref_degC = [[0.0, 550.0], [12.0, 560.0]]   # set-point steps (default: the operating point)
F_ref_N = [[0.0, 4000.0]]
heat_rpm = [[0.0, 0.0], [10.0, 0.0], [14.0, -600.0]]  # heat input, rpm-equivalent, joined linearly
surface_mm = [[0.0, 0.0], [30.0, -1.0]]      # surface height as plunge depth, joined linearly
rpm_program = [[0.0, 2000.0]]       # spindle steps while the temperature loop is open
z_program_mm = [[0.0, 10.5]]        # z* steps while the force loop is open
op_rpm = 2100.0                     # where this weld rests at T_op (default [operating_point])
```

The recipe-side part here only validates (names, keys, schedules); :mod:`fswmpc.scenarios`
turns a spec into the :class:`~fswmpc.scenarios.Scenario` every part runs. A file that holds only
``[scenario.NAME]`` tables is a scenarios file: ``FILE.toml:NAME`` names one of its experiments.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from fswmpc.recipe.sections import MAX_DURATION_S, _check_schedule
from fswmpc.schema import ConfigError, build, load_toml, spec

#: the paper's experiments built into fswmpc.scenarios (which checks it defines exactly these)
BUILT_IN = ("fig20", "fig21", "fig22", "fig23a", "fig23b", "fig25", "fig26", "fig27", "fig29", "corner")
#: names a recipe's scenario may not take besides those: the recipe's own [weld], and every scenario
RESERVED = ("recipe", "all")
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,39}$")
_SCHEDULES = ("T_ref_degC", "F_ref_N", "heat_rpm", "surface_mm", "rpm_program", "z_program_mm")


@dataclass(frozen=True)
class ScenarioSpec:
    """One ``[scenario.NAME]`` table, validated (module docstring); schedules are ``[t_s, value]`` lists."""

    duration_s: float = spec(unit="s", doc="traverse duration", gt=0, le=MAX_DURATION_S)
    title: str = spec("", doc="one-line description (default: the scenario's name)")
    settle_s: float = spec(3.0, unit="s", doc="metrics start after this (shorter than duration_s)", ge=0)
    loops: str = spec("both", doc="closed loops", choices=("none", "temperature", "force", "both"))
    travel_mm_min: float = spec(300.0, unit="mm/min", doc="travel speed", gt=0, le=10000.0)
    T_ref_degC: list[list[float]] | None = spec(None, unit="degC", doc="probe temperature set-point steps")
    F_ref_N: list[list[float]] | None = spec(None, unit="N", doc="axial force set-point steps")
    heat_rpm: list[list[float]] | None = spec(
        None, unit="rpm", doc="heat-input disturbance as a spindle-speed equivalent, points joined linearly"
    )
    surface_mm: list[list[float]] | None = spec(
        None, unit="mm", doc="surface-height disturbance as plunge depth, points joined linearly"
    )
    rpm_program: list[list[float]] | None = spec(None, unit="rpm", doc="spindle steps with the T loop open")
    z_program_mm: list[list[float]] | None = spec(None, unit="mm", doc="z* steps with the force loop open")
    op_rpm: float | None = spec(None, unit="rpm", doc="spindle speed where this weld rests at T_op", gt=0)
    op_z_mm: float | None = spec(None, unit="mm", doc="z* where this weld rests at F_op", gt=0)
    op_F_N: float | None = spec(None, unit="N", doc="the force this weld rests at", gt=0)


def scenario_specs_from(table: Any, source: str) -> dict[str, ScenarioSpec]:
    """The validated ``[scenario.NAME]`` tables of a recipe or scenarios file (empty if none)."""
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise ConfigError(source, "[scenario]", "expected tables such as [scenario.my_seam]")
    out = {}
    for name, body in table.items():
        where = f"[scenario.{name}]"
        if not _NAME.match(name):
            raise ConfigError(source, where, "a name of letters, digits, _ or - (up to 40), starting with a letter")
        if name in RESERVED or name in BUILT_IN:
            taken = ", ".join((*BUILT_IN, *RESERVED))
            raise ConfigError(source, where, f"{name!r} is a built-in scenario's name; choose another (taken: {taken})")
        sc = build(ScenarioSpec, body, source, f"scenario.{name}")
        if sc.settle_s >= sc.duration_s:
            raise ConfigError(source, f"{where} settle_s", f"{sc.settle_s:g} s must be shorter than duration_s")
        for key in _SCHEDULES:
            points = getattr(sc, key)
            if points is not None:
                _check_schedule(points, source, f"{where} {key}")
        out[name] = sc
    return out


def load_scenarios_file(path: str) -> dict[str, ScenarioSpec]:
    """The ``[scenario.NAME]`` tables of a scenarios file (a TOML file holding only those)."""
    data = load_toml(path)
    other = sorted(set(data) - {"scenario"})
    if other:
        raise ConfigError(path, f"[{other[0]}]", "a scenarios file holds only [scenario.NAME] tables")
    specs = scenario_specs_from(data.get("scenario"), path)
    if not specs:
        raise ConfigError(path, "[scenario]", "no [scenario.NAME] table in this file")
    return specs
