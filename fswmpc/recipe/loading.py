"""Reading a recipe: the file or a shipped recipe's name, the TOML table validated into a :class:`Recipe`.

What is checked, within each section and across them, is listed in :mod:`fswmpc.recipe`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from fswmpc.recipe.controllers import CONTROLLER_PARAMS
from fswmpc.recipe.delays import delay_budget
from fswmpc.recipe.experiments import ScenarioSpec, scenario_specs_from
from fswmpc.recipe.feedforward import FeedforwardParams, check_feedforward
from fswmpc.recipe.material import MaterialParams, material_from
from fswmpc.recipe.sections import (
    DEFAULT_RECIPE_NAME,
    CellParams,
    Limits,
    ModelParams,
    OperatingPoint,
    WeldParams,
    _check_schedule,
    _require,
    check_model,
)
from fswmpc.recipe.supervisor import SupervisorParams
from fswmpc.recipe.supervisor_checks import check_supervisor
from fswmpc.recipe.uncertainty import Uncertainty, uncertainty_from_table
from fswmpc.schema import MAX_TOML_BYTES, ConfigError, build, load_toml, read_user_file


@dataclass(frozen=True)
class Recipe:
    """A validated recipe. ``plant`` is the simulated plant's model (mismatch studies)."""

    model: ModelParams
    operating_point: OperatingPoint
    limits: Limits
    controllers: dict[str, Any]
    plant: ModelParams
    cell: CellParams
    weld: WeldParams
    supervisor: SupervisorParams
    source: str
    raw: dict[str, Any] = dataclasses.field(repr=False, compare=False)
    feedforward: FeedforwardParams | None = None  # [feedforward]: offsets by position along the seam
    #: how far the real plant may lie from ``model`` (robustness, tuning, selection)
    uncertainty: Uncertainty | None = dataclasses.field(default=None, repr=False, compare=False)
    material: MaterialParams = MaterialParams()  # [material]: the workpiece and its softening
    #: [scenario.NAME]: the recipe's own experiments (fswmpc.recipe.experiments)
    scenarios: dict[str, ScenarioSpec] = dataclasses.field(default_factory=dict, repr=False, compare=False)

    def controller(self, name: str) -> Any:
        """Tuning of controller ``name`` (defaults where the recipe is silent)."""
        try:
            return self.controllers[name]
        except KeyError:
            raise KeyError(f"no controller section {name!r}; known: {', '.join(self.controllers)}") from None

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.cell.control_rate_hz


def recipe_from_dict(data: dict[str, Any], source: str = "<recipe>") -> Recipe:
    """Validate a parsed recipe table (the checks: :mod:`fswmpc.recipe`)."""
    _check_sections(data, source)
    model = build(ModelParams, data["model"], source, "model")
    op, limits = _operating_point_and_limits(data, source)
    controllers = _controllers(data.get("controller", {}), model, source)
    plant_table = data.get("plant", {})
    plant = _plant(data["model"], plant_table, source)
    material = material_from(data, source)
    cell = build(CellParams, data.get("cell", {}), source, "cell")
    check_model(model, source, "model", cell.control_rate_hz)
    check_model(plant, source, "plant" if "Kp_Z" in plant_table else "model")
    _require(
        cell.robot_rate_hz <= cell.control_rate_hz,
        source,
        "[cell] robot_rate_hz",
        "the robot cannot apply commands faster than they are sent (control_rate_hz)",
    )
    weld = _weld(data.get("weld", {}), source)
    supervisor = build(SupervisorParams, data.get("supervisor", {}), source, "supervisor")
    _require(
        supervisor.T_max_degC < material.solidus_degC,
        source,
        "[supervisor] T_max_degC",
        f"must be below the solidus ([material] solidus_degC = {material.solidus_degC:g})",
    )
    check_supervisor(supervisor, op, limits, cell, material, weld, source)
    if weld.controller and weld.controller not in CONTROLLER_PARAMS:
        raise ConfigError(
            source,
            "[weld] controller",
            f"{weld.controller!r} is not a controller; allowed: {', '.join(CONTROLLER_PARAMS)}",
        )
    feedforward = None
    if "feedforward" in data:
        feedforward = build(FeedforwardParams, data["feedforward"], source, "feedforward")
        check_feedforward(feedforward, limits, source)
    uncertainty = _uncertainty(data.get("uncertainty"), model, cell, source)
    recipe = Recipe(
        model, op, limits, controllers, plant, cell, weld, supervisor, source, data, feedforward, uncertainty, material
    )
    recipe = dataclasses.replace(recipe, scenarios=scenario_specs_from(data.get("scenario"), source))
    for params in controllers.values():  # cross-field checks of controller sections
        if hasattr(params, "check"):
            params.check(recipe, source)
    _check_delays(recipe, plant_table, source)
    return recipe


def _check_sections(data: dict[str, Any], source: str) -> None:
    """Only known sections, and the three a recipe cannot do without."""
    known = {
        *("model", "operating_point", "limits", "controller", "plant", "cell", "material", "weld", "supervisor"),
        *("feedforward", "uncertainty", "scenario"),
    }
    for key in data:
        if key not in known:
            raise ConfigError(source, f"[{key}]", f"unknown section; allowed: {', '.join(sorted(known))}")
    for required in ("model", "operating_point", "limits"):
        if required not in data:
            raise ConfigError(source, f"[{required}]", "missing required section")


def _operating_point_and_limits(data: dict[str, Any], source: str) -> tuple[OperatingPoint, Limits]:
    """[operating_point] and [limits]: each limit's range not empty, the operating point inside it."""
    op = build(OperatingPoint, data["operating_point"], source, "operating_point")
    limits = build(Limits, data["limits"], source, "limits")
    L = limits
    _require(L.rpm_min < L.rpm_max, source, "[limits] rpm_min", f"must be below rpm_max ({L.rpm_min} >= {L.rpm_max})")
    z_problem = f"must be below z_max_mm ({L.z_min_mm} >= {L.z_max_mm})"
    _require(L.z_min_mm < L.z_max_mm, source, "[limits] z_min_mm", z_problem)
    _require(
        L.rpm_min <= op.rpm <= L.rpm_max,
        source,
        "[operating_point] rpm",
        f"{op.rpm} outside [limits] rpm_min..rpm_max ({L.rpm_min}..{L.rpm_max})",
    )
    _require(
        L.z_min_mm <= op.z_mm <= L.z_max_mm,
        source,
        "[operating_point] z_mm",
        f"{op.z_mm} outside [limits] z_min_mm..z_max_mm ({L.z_min_mm}..{L.z_max_mm})",
    )
    return op, limits


def _controllers(ctrl_tables: Any, model: ModelParams, source: str) -> dict[str, Any]:
    """Every controller's tuning: its [controller.NAME] table, defaults where it is silent."""
    if not isinstance(ctrl_tables, dict):
        raise ConfigError(source, "[controller]", "expected tables such as [controller.integral]")
    for name in ctrl_tables:
        if name not in CONTROLLER_PARAMS:
            allowed = ", ".join(CONTROLLER_PARAMS)
            raise ConfigError(source, f"[controller.{name}]", f"unknown controller; allowed: {allowed}")
    from fswmpc.recipe.decoupling import with_model_decoupling

    return {  # Khat_W / Khat_Z the model's where the section does not set them
        name: build(cls, with_model_decoupling(cls, ctrl_tables.get(name, {}), model), source, f"controller.{name}")
        for name, cls in CONTROLLER_PARAMS.items()
    }


def _plant(model_table: dict[str, Any], plant_table: Any, source: str) -> ModelParams:
    """The simulated plant: [model] with the keys [plant] sets instead."""
    if not isinstance(plant_table, dict):
        raise ConfigError(source, "[plant]", "expected a table of [model] keys")
    fields = {f.name: f for f in dataclasses.fields(ModelParams)}
    for key in plant_table:
        if key not in fields:
            raise ConfigError(source, f"[plant] {key}", f"unknown key; [plant] takes [model] keys: {', '.join(fields)}")
    return build(ModelParams, {**model_table, **plant_table}, source, "plant")


def _weld(table: Any, source: str) -> WeldParams:
    """[weld]: its set-point schedules checked, the settling shorter than the weld."""
    weld = build(WeldParams, table, source, "weld")
    _check_schedule(weld.T_ref_degC, source, "[weld] T_ref_degC")
    _check_schedule(weld.F_ref_N, source, "[weld] F_ref_N")
    if weld.settle_s >= weld.duration_s:
        raise ConfigError(source, "[weld] settle_s", "must be shorter than duration_s")
    return weld


def _uncertainty(table: Any, model: ModelParams, cell: CellParams, source: str) -> Uncertainty:
    """[uncertainty] around ``model``: no natural frequency it allows at or above the Nyquist frequency."""
    uncertainty = uncertainty_from_table(table, model, source)
    fn_top = uncertainty["fn_hz"].support[1]
    _require(
        fn_top < cell.control_rate_hz / 2.0,
        source,
        "[uncertainty] fn_hz",
        f"its spread reaches {fn_top:.4g} Hz, not below the control rate's Nyquist frequency "
        f"({cell.control_rate_hz / 2.0:g} Hz at [cell] control_rate_hz = {cell.control_rate_hz:g}); "
        "give a narrower spread",
    )
    return uncertainty


def _check_delays(recipe: Recipe, plant_table: dict[str, Any], source: str) -> None:
    """Every delay [uncertainty] allows, and the plant's, longer than the cell's fixed latencies."""
    uncertainty, plant = recipe.uncertainty, recipe.plant
    for loop in ("T", "F"):
        fixed_s = delay_budget(recipe, loop, which="model").fixed_s
        shortest = uncertainty[f"Td_{loop}"].support[0]
        _require(
            shortest > fixed_s,
            source,
            f"[uncertainty] Td_{loop}",
            f"its spread reaches {shortest:.3f} s, not longer than the cell's fixed latencies ({fixed_s:.3f} s: "
            "link, robot update, filter); give a narrower spread",
        )
        budget = delay_budget(recipe, loop, which="plant")
        if budget.transport_s <= 0:
            raise ConfigError(
                source,
                f"[plant] Td_{loop}" if f"Td_{loop}" in plant_table else f"[model] Td_{loop}",
                f"{getattr(plant, 'Td_' + loop)} s is shorter than the cell's fixed latencies "
                f"({budget.fixed_s:.3f} s: link, robot update, filter); increase it or reduce [cell] latencies",
            )


def recipe_description(recipe: Recipe) -> str:
    """The recipe file's one-line description: its first comment line ("" if it has none)."""
    try:
        line = recipe_text(recipe.source).splitlines()[0]
    except (ConfigError, IndexError):
        return ""
    return line.lstrip("# ").removeprefix("fswmpc recipe:").strip() if line.startswith("#") else ""


def recipe_summary(recipe: Recipe) -> str:
    """One line: the recipe's description and the numbers that set a cell apart."""
    first = recipe_description(recipe)
    m = recipe.model
    numbers = f"Td_T {m.Td_T:g} s, Td_F {m.Td_F:g} s, K_F {m.K_F:g} N/mm, fn {m.fn_hz:g} Hz"
    return f"{first} ({numbers})" if first else numbers


def _data_dir() -> Path:
    return Path(str(resources.files("fswmpc") / "data"))


def default_recipe_path() -> Path:
    return _data_dir() / DEFAULT_RECIPE_NAME


def shipped_recipes() -> dict[str, Path]:
    """The recipe library shipped in ``fswmpc/data/``: name (file stem) -> path.

    A TOML file there is a recipe if it has a ``[model]`` table (``cell.toml`` is a cell file).
    """
    out = {}
    for path in sorted(_data_dir().glob("*.toml")):
        try:
            if "model" in load_toml(path):
                out[path.stem] = path
        except ConfigError:
            continue
    return out


def recipe_path(name_or_path: str | Path | None) -> Path:
    """A recipe file: ``None`` is the paper's; an existing file is itself; else a shipped recipe's name."""
    if name_or_path is None:
        return default_recipe_path()
    path = Path(name_or_path)
    if path.exists() or path.suffix or len(path.parts) > 1:
        return path
    library = shipped_recipes()
    if str(name_or_path) in library:
        return library[str(name_or_path)]
    raise ConfigError(
        str(name_or_path),
        "file",
        f"no such file, and no shipped recipe of that name; give a recipe file or one of: {', '.join(library)}",
    )


def load_recipe(path: str | Path | None = None) -> Recipe:
    """Load and validate a recipe: a file, a shipped recipe's name, or ``None`` for the paper's."""
    path = recipe_path(path)
    return recipe_from_dict(load_toml(path), str(path))


def recipe_text(path: str | Path | None = None) -> str:
    return read_user_file(recipe_path(path), "TOML", MAX_TOML_BYTES)
