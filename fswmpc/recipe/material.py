"""``[material]``: the workpiece, and the one description of where it softens and melts.

The simulated cell's softening (the force falls past ``soften_onset_degC``, by
``soften_depth`` at the solidus), the nonlinear MPC's prediction, the supervisor's
temperature limits (below the solidus), the verdict's process-side checks and the plots'
solidus line all read it from here, and the plots and reports name the material by
``name``. The paper welded 6.35 mm 6061-T6 aluminium: the defaults.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fswmpc.schema import ConfigError, build, spec

#: Highest solidus (and so highest temperature limit) a recipe may give [degC]: titanium
#: alloys' solidus is about 1600-1660 degC, steels' 1400-1500 degC; no FSW workpiece is hotter.
MAX_TEMPERATURE_DEGC = 2000.0

#: keys that [cell] held before [material] existed
MOVED_FROM_CELL = ("solidus_degC", "soften_onset_degC", "soften_depth")


@dataclass(frozen=True)
class MaterialParams:
    """The workpiece material: its name and its softening (the simulated cell's nonlinearity)."""

    name: str = spec("6061-T6", doc="workpiece material, named on plots and reports (the paper's: 6061-T6)")
    solidus_degC: float = spec(
        582.0,
        unit="degC",
        doc="solidus of the workpiece (6061: 582); 100-2000 degC (polymers to titanium alloys, ~1660);"
        " every temperature limit lies below it",
        ge=100.0,
        le=MAX_TEMPERATURE_DEGC,
    )
    soften_onset_degC: float = spec(
        570.0,
        unit="degC",
        doc="above this the flow stress (force) falls; below solidus_degC",
        gt=0,
        le=MAX_TEMPERATURE_DEGC,
    )
    soften_depth: float = spec(0.6, doc="fraction of force lost at the solidus", ge=0, lt=1)


def material_from(data: dict[str, Any], source: str) -> MaterialParams:
    """The recipe's ``[material]`` (defaults: the paper's 6061-T6), with its cross-check.

    A recipe written before ``[material]`` existed gives the softening in ``[cell]``: that is an
    error naming the key and where it goes now.
    """
    cell = data.get("cell", {})
    if isinstance(cell, dict):
        for key in MOVED_FROM_CELL:
            if key in cell:
                raise ConfigError(source, f"[cell] {key}", f"moved to [material]: put `{key} = ...` under [material]")
    material = build(MaterialParams, data.get("material", {}), source, "material")
    if not material.name.strip():
        raise ConfigError(source, "[material] name", 'must not be empty (e.g. "6061-T6")')
    if not material.soften_onset_degC < material.solidus_degC:
        raise ConfigError(
            source,
            "[material] soften_onset_degC",
            f"{material.soften_onset_degC:g} degC must be below solidus_degC ({material.solidus_degC:g} degC)",
        )
    return material
