"""The paper's experiments as simulation scenarios, defined once for every controller.

Each scenario starts on the traverse with the plant at rest at its operating
point (plunge and dwell are not simulated) and runs ``duration_s``; metrics are
taken after ``settle_s``. Set-points and open-loop command programs are
absolute; disturbances enter at the process inputs in input units:

* ``heat_rpm`` -- a change in heat input expressed as the spindle speed change
  that would cause it (negative = heat loss, e.g. a copper backing plate),
* ``surface_mm`` -- a change of the workpiece surface height expressed as
  plunge depth (negative = the surface falls away, the tool gets shallower).

Times differ from the paper's plots, whose time axes include plunge and dwell;
the docstring of each scenario maps them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from fswmpc.process_scale import on_recipe
from fswmpc.recipe import OperatingPoint, Recipe, ScenarioSpec
from fswmpc.recipe.experiments import BUILT_IN, load_scenarios_file
from fswmpc.signals import Profile, Sine

LOOPS = ("none", "temperature", "force", "both")


@dataclass(frozen=True)
class Scenario:
    """One experiment. ``op`` overrides the recipe's operating point where given."""

    name: str
    title: str
    duration_s: float
    settle_s: float
    loops: str
    T_ref: Profile
    F_ref: Profile
    rpm_program: Profile | None = None
    z_program: Profile | None = None
    heat_rpm: Profile = Profile()
    surface_mm: Profile = Profile()
    travel_mm_min: float = 300.0
    sine_hz: float | None = None
    op_rpm: float | None = None
    op_z_mm: float | None = None
    op_F_N: float | None = None
    events: tuple[tuple[float, str], ...] = ()
    paper: str = ""

    def __post_init__(self) -> None:
        if self.loops not in LOOPS:
            raise ValueError(f"loops must be one of {LOOPS}, got {self.loops!r}")
        if not 0 <= self.settle_s < self.duration_s:
            raise ValueError(f"settle_s must lie in [0, duration_s), got {self.settle_s}")

    def operating_point(self, recipe: Recipe) -> OperatingPoint:
        op = recipe.operating_point
        return dataclasses.replace(
            op,
            rpm=op.rpm if self.op_rpm is None else self.op_rpm,
            z_mm=op.z_mm if self.op_z_mm is None else self.op_z_mm,
            F_N=op.F_N if self.op_F_N is None else self.op_F_N,
        )

    def rpm_open_loop(self, recipe: Recipe) -> Profile:
        """Spindle speed program used while the temperature loop is off [rpm]."""
        return self.rpm_program or Profile.constant(self.operating_point(recipe).rpm)

    def z_open_loop(self, recipe: Recipe) -> Profile:
        """z* program used while the force loop is off [mm]."""
        return self.z_program or Profile.constant(self.operating_point(recipe).z_mm)

    @property
    def temperature_loop(self) -> bool:
        return self.loops in ("temperature", "both")

    @property
    def force_loop(self) -> bool:
        return self.loops in ("force", "both")

    def with_loops(self, loops: str) -> Scenario:
        return dataclasses.replace(self, loops=loops)

    def with_duration(self, duration_s: float) -> Scenario:
        return dataclasses.replace(self, duration_s=duration_s)

    def misfit(self, recipe: Recipe) -> str:
        """Why this experiment cannot be run on ``recipe``'s machine ("" if it can).

        The scenarios are the paper's robot experiments, in absolute units: an operating point
        or a z* program outside the recipe's ``[limits]``, or a surface change larger than the
        whole z* range (which no controller could answer), make a scenario meaningless there
        (e.g. the stiff CNC mill's 4-6 mm z* window against fig29's 3 mm ramp).
        """
        L = recipe.limits
        op = self.operating_point(recipe)
        if not L.rpm_min <= op.rpm <= L.rpm_max:
            return f"its spindle speed {op.rpm:g} rpm is outside [limits] {L.rpm_min:g}-{L.rpm_max:g} rpm"
        if not L.z_min_mm <= op.z_mm <= L.z_max_mm:
            return f"its z* {op.z_mm:g} mm is outside [limits] {L.z_min_mm:g}-{L.z_max_mm:g} mm"
        if self.z_program is not None:
            zs = [v for _, v in self.z_program.points]
            if min(zs) < L.z_min_mm or max(zs) > L.z_max_mm:
                return f"its z* program ({min(zs):g}-{max(zs):g} mm) leaves [limits] {L.z_min_mm:g}-{L.z_max_mm:g} mm"
        surface = max((abs(v) for _, v in self.surface_mm.points), default=0.0)
        if surface > L.z_max_mm - L.z_min_mm:
            return f"its {surface:g} mm surface change exceeds the whole z* range ({L.z_max_mm - L.z_min_mm:g} mm)"
        return ""

    def position_mm(self, t_s: float) -> float:
        """Position along the weld traverse [mm]."""
        return self.travel_mm_min / 60.0 * t_s


T0, F0 = 550.0, 4000.0

# fig29: titanium then copper backing plate. Heat loss (rpm-equivalent, so the
# spindle range can compensate it: 1710 + 1150 rpm < 2900 rpm) as a function of
# time, see backing_plate. FIG29_ONSET_S, FIG29_HEAT_LOSS_RPM and the 1710 rpm
# operating point are calibrated (chosen towards the paper's 27 degC dip and
# >80 degC fall): without control the probe falls ~58 degC over copper against
# titanium (46 degC plate + 11 degC from the -3 mm ramp, through Kp_W); see
# docs/reproduction.md for the calibration and its sweeps.
FIG29_INTERFACE_S = 24.0
FIG29_ONSET_S = 1.8
FIG29_HEAT_LOSS_RPM = 1150.0


def backing_plate(interface_s: float, onset_s: float, loss_rpm: float, end_s: float) -> Profile:
    """Heat loss [rpm-equivalent, negative] of a weld crossing onto a conducting backing plate.

    ``interface_s`` is when the tool is over the plates' interface; the loss starts 2 s (10 mm at
    300 mm/min, the paper's Fig. 29) before it, reaches 85 % of ``loss_rpm`` within ``onset_s``
    (the calibrated knob of fig29: it sets the dip with control), creeps to the full loss 10 s after
    the interface and eases to 96 % by ``end_s``. Studies vary onset and loss through this helper so
    that their variants keep the shape of the shipped fig29.
    """
    t0 = interface_s - 2.0
    return Profile.ramp(
        (0.0, 0.0),
        (t0, 0.0),
        (t0 + 0.35 * onset_s, -0.25 * loss_rpm),
        (t0 + onset_s, -0.85 * loss_rpm),
        (interface_s + 4.0, -0.97 * loss_rpm),
        (interface_s + 10.0, -loss_rpm),
        (end_s, -0.96 * loss_rpm),
    )


def _weld_ramp(total_mm: float, length_mm: float, travel_mm_min: float, start_s: float = 0.0) -> Profile:
    """Surface offset growing linearly to ``total_mm`` over a weld of ``length_mm``."""
    return Profile.ramp((start_s, 0.0), (start_s + length_mm / (travel_mm_min / 60.0), total_mm))


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            name="fig20",
            title="Fig. 20: position control, z* step 10.5 -> 11.0 mm",
            duration_s=40.0,
            settle_s=5.0,
            loops="none",
            T_ref=Profile.constant(T0),
            F_ref=Profile.constant(F0),
            z_program=Profile.steps((0.0, 10.5), (20.0, 11.0)),
            rpm_program=Profile.constant(2000.0),
            travel_mm_min=300.0,
            paper="ripple: shoulder +-3 degC, probe +-6 degC, force +-750 N (step at the paper's 48 s is at 20 s here)",
        ),
        Scenario(
            name="fig21",
            title="Fig. 21: temperature control, probe T* sinusoid 10 degC at 0.2 Hz",
            duration_s=40.0,
            settle_s=10.0,
            loops="temperature",
            T_ref=Profile.constant(T0).with_sine(Sine(10.0, 0.2, start_s=5.0)),
            F_ref=Profile.constant(F0),
            travel_mm_min=360.0,
            sine_hz=0.2,
            paper="phase lag ~90 deg (paper's simulation 83), magnitude ratio ~0.8 (simulation 0.74)",
        ),
        Scenario(
            name="fig22",
            title="Fig. 22: force control, 500 N steps in F*",
            duration_s=60.0,
            settle_s=3.0,
            loops="force",
            T_ref=Profile.constant(T0),
            F_ref=Profile.steps((0.0, 4000.0), (5.0, 4500.0), (20.0, 4000.0), (35.0, 3500.0), (50.0, 4000.0)),
            op_rpm=2300.0,
            travel_mm_min=360.0,
            paper="no overshoot, no steady-state error, closed-loop time constant ~0.9 s",
        ),
        Scenario(
            name="fig23a",
            title="Fig. 23a: force control, weld end point 3 mm into the workpiece (ramp)",
            duration_s=30.0,
            settle_s=3.0,
            loops="force",
            T_ref=Profile.constant(T0),
            F_ref=Profile.constant(F0),
            surface_mm=_weld_ramp(+3.0, 170.0, 360.0),
            op_rpm=2300.0,
            travel_mm_min=360.0,
            paper="without control force drifts far off; with control it stays at F*",
        ),
        Scenario(
            name="fig23b",
            title="Fig. 23b: force control, weld end point 5 mm above the workpiece (ramp)",
            duration_s=30.0,
            settle_s=3.0,
            loops="force",
            T_ref=Profile.constant(T0),
            F_ref=Profile.constant(F0),
            surface_mm=_weld_ramp(-5.0, 170.0, 360.0),
            op_rpm=2300.0,
            travel_mm_min=360.0,
            paper="without control force drifts far off; with control it stays at F*",
        ),
        Scenario(
            name="fig25",
            title="Fig. 25: combined control, F* steps down and up, then T* step up",
            duration_s=40.0,
            settle_s=3.0,
            loops="both",
            T_ref=Profile.steps((0.0, T0), (25.0, T0 + 10.0)),
            F_ref=Profile.steps((0.0, 4500.0), (8.0, 4000.0), (15.0, 4500.0)),
            op_z_mm=11.5,
            op_F_N=4500.0,
            travel_mm_min=300.0,
            paper="z* and w* both move; decoupling holds T during force steps",
        ),
        Scenario(
            name="fig26",
            title="Fig. 26: combined control, T* 15 degC and F* 500 N sinusoids at 0.1 Hz, 90 deg apart",
            duration_s=65.0,
            settle_s=15.0,
            loops="both",
            T_ref=Profile.constant(T0).with_sine(Sine(15.0, 0.1, start_s=5.0)),
            F_ref=Profile.constant(F0).with_sine(Sine(500.0, 0.1, phase_deg=90.0, start_s=5.0)),
            op_rpm=2300.0,
            travel_mm_min=300.0,
            sine_hz=0.1,
            paper="phase lag T ~60 deg (simulation 44), F ~50 deg (simulation 53)",
        ),
        Scenario(
            name="fig27",
            title="Fig. 27: combined control, T* steps of 10 degC, -5 mm ramp disturbance",
            duration_s=40.0,
            settle_s=3.0,
            loops="both",
            T_ref=Profile.steps((0.0, T0), (8.0, T0 + 10.0), (18.0, T0), (28.0, T0 - 10.0)),
            F_ref=Profile.constant(F0),
            surface_mm=_weld_ramp(-5.0, 170.0, 300.0),
            travel_mm_min=300.0,
            paper="force held, T tracks steps",
        ),
        Scenario(
            name="fig29",
            title="Fig. 29: combined control, titanium -> copper backing plate and -3 mm ramp",
            duration_s=40.0,
            settle_s=3.0,
            loops="both",
            T_ref=Profile.constant(T0),
            F_ref=Profile.constant(F0),
            heat_rpm=backing_plate(FIG29_INTERFACE_S, FIG29_ONSET_S, FIG29_HEAT_LOSS_RPM, 40.0),
            surface_mm=_weld_ramp(-3.0, 170.0, 300.0),
            op_rpm=1710.0,
            travel_mm_min=300.0,
            events=((FIG29_INTERFACE_S, "Ti | Cu"),),
            paper="no control: T falls >80 degC over copper from ~2 s before the interface; "
            "with control: probe T dips 27 degC, outside +-10 degC for 1.7 s",
        ),
        Scenario(
            name="corner",
            title="Corner: heat builds up as the tool nears a workpiece corner",
            duration_s=40.0,
            settle_s=3.0,
            loops="both",
            T_ref=Profile.constant(T0),
            F_ref=Profile.constant(F0),
            heat_rpm=Profile.ramp((0.0, 0.0), (8.0, 0.0), (28.0, 750.0)),
            op_rpm=2500.0,
            travel_mm_min=300.0,
            paper="force control alone lets the shoulder plunge too deep as the material softens",
        ),
    )
}


def scenario_from_recipe(recipe: Recipe) -> Scenario:
    """The recipe's own ``[weld]`` as a scenario named ``recipe``."""
    w = recipe.weld
    return Scenario(
        name="recipe",
        title=f"Recipe weld ({recipe.source})",
        duration_s=w.duration_s,
        settle_s=w.settle_s,
        loops=w.loops,
        T_ref=Profile.steps(*[tuple(p) for p in w.T_ref_degC]),
        F_ref=Profile.steps(*[tuple(p) for p in w.F_ref_N]),
        travel_mm_min=w.travel_mm_min,
    )


if tuple(SCENARIOS) != BUILT_IN:  # the recipe's check of its own scenarios' names reads BUILT_IN
    raise RuntimeError(f"fswmpc.recipe.experiments.BUILT_IN must list {tuple(SCENARIOS)}")


def scenario_from_spec(name: str, spec: ScenarioSpec, recipe: Recipe) -> Scenario:
    """A recipe's own ``[scenario.NAME]`` (absolute units, defaults from its operating point)."""
    op = recipe.operating_point

    def steps(points, default: float) -> Profile:
        return Profile.steps(*[tuple(p) for p in points]) if points else Profile.constant(default)

    def ramp(points) -> Profile:
        return Profile.ramp(*[tuple(p) for p in points]) if points else Profile()

    return Scenario(
        name=name,
        title=spec.title or name,
        duration_s=spec.duration_s,
        settle_s=spec.settle_s,
        loops=spec.loops,
        T_ref=steps(spec.T_ref_degC, op.T_degC),
        F_ref=steps(spec.F_ref_N, op.F_N if spec.op_F_N is None else spec.op_F_N),
        rpm_program=steps(spec.rpm_program, 0.0) if spec.rpm_program else None,
        z_program=steps(spec.z_program_mm, 0.0) if spec.z_program_mm else None,
        heat_rpm=ramp(spec.heat_rpm),
        surface_mm=ramp(spec.surface_mm),
        travel_mm_min=spec.travel_mm_min,
        op_rpm=spec.op_rpm,
        op_z_mm=spec.op_z_mm,
        op_F_N=spec.op_F_N,
        paper=f"the recipe's own experiment ({recipe.source})",
    )


def scenario_names(recipe: Recipe | None = None) -> list[str]:
    """Every scenario name: the built-ins, ``recipe`` and, given a recipe, its ``[scenario.NAME]``."""
    return [*SCENARIOS, "recipe", *(recipe.scenarios if recipe is not None else ())]


def get_scenario(name: str, recipe: Recipe) -> Scenario:
    """A scenario by name, on ``recipe``'s process.

    ``recipe`` is the recipe's own [weld]; a built-in (the paper's experiments, in the paper's
    units) is mapped onto the recipe's operating point, windows and gains
    (:mod:`fswmpc.process_scale`; the paper's recipe gets it unchanged); a recipe's
    ``[scenario.NAME]`` is taken as written, and so is ``FILE.toml:NAME`` from a scenarios file.
    """
    if name == "recipe":
        return scenario_from_recipe(recipe)
    if name in SCENARIOS:
        return on_recipe(SCENARIOS[name], recipe)
    if name in recipe.scenarios:
        return scenario_from_spec(name, recipe.scenarios[name], recipe)
    file, sep, inner = name.rpartition(":")
    if sep and file.endswith(".toml"):
        specs = load_scenarios_file(file)
        if inner not in specs:
            raise KeyError(f"no scenario {inner!r} in {file}; it has: {', '.join(specs)}")
        return scenario_from_spec(inner, specs[inner], recipe)
    raise KeyError(
        f"unknown scenario {name!r}; choose one of: {', '.join(scenario_names(recipe))}, or FILE.toml:NAME"
        " from a scenarios file"
    )
