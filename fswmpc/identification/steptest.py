"""Step-test programs: open-loop welds that excite both inputs for identification.

A program is a TOML file with one ``[program]`` table: the spindle speed
command ``rpm`` and the vertical tool position command ``z_mm`` as
``[t_s, value]`` points joined linearly (absolute values), the weld's
duration and travel speed. Every point lies inside the recipe's [limits] and
every segment is no steeper than its rate limits, so the commands sent (and
logged) are exactly the program's: nothing is reshaped by the limiter. It is
validated with :mod:`fswmpc.schema` like a recipe; ``fswmpc simulate
--program`` runs it on the simulated cell with both loops open.

:func:`plan_steps` designs one from a recipe's [model] (the prior): first a
train of spindle-speed steps (+A, 0, -A, 0, ...) with z* held, then a train of
z* steps with the speed held, sized so that the predicted temperature stays
well below the softening onset and the commands inside the limits, and held
long enough for the responses. Step starts alternate between even and odd
command ticks, because the 10 Hz robot applies a 20 Hz command after 25 or
75 ms depending on the tick: steps at both parities make the mean delay (the
model's Td) identifiable. Steps follow each other before the slow force
resonance has settled (more steps pin down the fast double zero tau_z): the
fit simulates the whole log, so only the last z* step is held until the
response settles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fswmpc.recipe import MAX_DURATION_S, Recipe, _check_schedule
from fswmpc.scenarios import Scenario
from fswmpc.schema import ConfigError, build, load_toml, spec
from fswmpc.signals import Profile

#: Steps ramp at this fraction of the rate limits (float round-off never trips the limiter).
RATE_USE = 0.95
#: Lead-in at the operating point before the first step [s].
LEAD_S = 2.0


@dataclass(frozen=True)
class StepProgram:
    """An open-loop step-test weld: command schedules for both inputs."""

    duration_s: float = spec(unit="s", doc="weld (traverse) duration", gt=0, le=MAX_DURATION_S)
    rpm: list[list[float]] = spec(unit="rpm", doc="spindle speed command, [t_s, rpm] points joined linearly")
    z_mm: list[list[float]] = spec(unit="mm", doc="z* command, [t_s, mm] points joined linearly")
    travel_mm_min: float = spec(300.0, unit="mm/min", doc="travel speed", gt=0)
    title: str = spec("step test", doc="what the program is for")

    def rpm_profile(self) -> Profile:
        return Profile.ramp(*[(p[0], p[1]) for p in self.rpm])

    def z_profile(self) -> Profile:
        return Profile.ramp(*[(p[0], p[1]) for p in self.z_mm])

    def as_table(self) -> dict[str, Any]:
        return {
            "program": {
                "title": self.title,
                "duration_s": self.duration_s,
                "travel_mm_min": self.travel_mm_min,
                "rpm": [list(p) for p in self.rpm],
                "z_mm": [list(p) for p in self.z_mm],
            }
        }


def program_from_dict(data: dict[str, Any], recipe: Recipe, source: str = "<program>") -> StepProgram:
    """Validate a parsed program against ``recipe``'s limits (bounds and rates)."""
    for key in data:
        if key != "program":
            raise ConfigError(source, f"[{key}]", "unknown section; a step-test program has one [program] table")
    if "program" not in data:
        raise ConfigError(source, "[program]", "missing required section")
    prog = build(StepProgram, data["program"], source, "program")
    lim = recipe.limits
    for key, lo, hi, rate, unit, names in (
        ("rpm", lim.rpm_min, lim.rpm_max, lim.rpm_rate, "rpm", ("rpm_min", "rpm_max", "rpm_rate")),
        ("z_mm", lim.z_min_mm, lim.z_max_mm, lim.z_rate, "mm", ("z_min_mm", "z_max_mm", "z_rate")),
    ):
        points = getattr(prog, key)
        where = f"[program] {key}"
        _check_schedule(points, source, where)
        for i, (t, v) in enumerate(points):
            if not lo <= v <= hi:
                raise ConfigError(
                    source,
                    f"{where}[{i}]",
                    f"{v:g} {unit} is outside [limits] {names[0]}..{names[1]} = {lo:g}..{hi:g} "
                    f"{unit} "
                    f"of {recipe.source}",
                )
            if i:
                t0, v0 = points[i - 1]
                dv = abs(v - v0)
                if dv > 0 and (t <= t0 or dv / (t - t0) > rate * (1 + 1e-9)):
                    slope = math.inf if t <= t0 else dv / (t - t0)
                    raise ConfigError(
                        source,
                        f"{where}[{i}]",
                        f"the change from {v0:g} to {v:g} {unit} takes {t - t0:g} s ({slope:g} "
                        f"{unit}/s), "
                        f"faster than [limits] {names[2]} = {rate:g} {unit}/s of {recipe.source}; "
                        f"ramp over at least {dv / rate:g} s",
                    )
    if prog.rpm[-1][0] > prog.duration_s or prog.z_mm[-1][0] > prog.duration_s:
        raise ConfigError(source, "[program] duration_s", "shorter than the schedules; it must cover every point")
    return prog


def load_program(path: str | Path, recipe: Recipe) -> StepProgram:
    """Read and validate a program file for the cell of ``recipe``."""
    return program_from_dict(load_toml(path), recipe, str(path))


def program_scenario(program: StepProgram, recipe: Recipe) -> Scenario:
    """The program as an open-loop scenario, the cell at rest at the program's first commands."""
    op = recipe.operating_point
    return Scenario(
        name="program",
        title=f"Step test: {program.title}",
        duration_s=program.duration_s,
        settle_s=0.0,
        loops="none",
        T_ref=Profile.constant(op.T_degC),
        F_ref=Profile.constant(op.F_N),
        rpm_program=program.rpm_profile(),
        z_program=program.z_profile(),
        travel_mm_min=program.travel_mm_min,
        op_rpm=program.rpm[0][1],
        op_z_mm=program.z_mm[0][1],
    )


@dataclass(frozen=True)
class StepPlan:
    """A planned program and the design numbers behind it (for the user and the header)."""

    program: StepProgram
    rpm_step: float  # rpm
    z_step_mm: float  # mm
    rpm_steps: int
    z_steps: int
    rpm_hold_s: float
    z_hold_s: float
    z_last_hold_s: float
    T_excursion_degC: float  # predicted largest |T - T_op|
    F_excursion_N: float  # predicted largest |F - F_op|

    def summary(self) -> list[str]:
        p = self.program
        return [
            f"{self.rpm_steps} spindle speed steps of +-{self.rpm_step:g} rpm held {self.rpm_hold_s:g} s, z* held",
            f"{self.z_steps} z* steps of +-{self.z_step_mm:g} mm held {self.z_hold_s:g} s "
            f"(the last {self.z_last_hold_s:g} s), speed held",
            f"predicted excursions: T +-{self.T_excursion_degC:.1f} degC, F +-{self.F_excursion_N:.0f} N",
            f"duration {p.duration_s:g} s = {p.duration_s * p.travel_mm_min / 60.0:.0f} mm of weld "
            f"at {p.travel_mm_min:g} mm/min",
        ]

    def toml(self, recipe: Recipe) -> str:
        import tomli_w

        head = [
            "# fswmpc step-test program (fswmpc simulate --program FILE --log LOG.csv)",
            f"# planned with the [model] of {recipe.source}; both loops open",
            *[f"# {line}" for line in self.summary()],
            "# rpm and z_mm: [t_s, value] points joined linearly, inside [limits] and their rates",
            "",
        ]
        return "\n".join(head) + tomli_w.dumps(self.program.as_table())


def _nice(x: float) -> float:
    """Round down to two significant digits (step sizes people can read)."""
    if x <= 0:
        return 0.0
    e = math.floor(math.log10(x)) - 1
    return math.floor(x / 10**e) * 10**e


def _ramp_samples(delta: float, rate: float, Ts: float) -> int:
    return max(1, int(math.ceil(abs(delta) / (RATE_USE * rate * Ts) - 1e-9)))


def _ticks(s: float, Ts: float) -> int:
    """Whole control ticks covering ``s`` seconds: every point of a program sits on a tick."""
    return int(math.ceil(s / Ts - 1e-9))


def _step_sizes(
    recipe: Recipe, rpm_step: float | None, z_step_mm: float | None, T_budget: float
) -> tuple[float, float, float, float]:
    """Step sizes (given or designed) checked against the limits, with the T per mm and overshoot they assume."""
    m, op, lim = recipe.model, recipe.operating_point, recipe.limits
    headroom = recipe.material.soften_onset_degC - op.T_degC
    if headroom <= 0:
        raise ConfigError(
            recipe.source,
            "[operating_point] T_degC",
            f"{op.T_degC:g} degC is not below [material] soften_onset_degC = "
            f"{recipe.material.soften_onset_degC:g}: "
            "no room for temperature steps",
        )
    budget = T_budget * headroom
    room_w = 0.9 * min(lim.rpm_max - op.rpm, op.rpm - lim.rpm_min)
    room_z = 0.9 * min(lim.z_max_mm - op.z_mm, op.z_mm - lim.z_min_mm)
    if room_w <= 0 or room_z <= 0:
        raise ConfigError(
            recipe.source,
            "[operating_point]",
            "the operating point sits on a limit: no room for steps both ways",
        )
    overshoot = math.exp(-math.pi * m.zeta / math.sqrt(1 - m.zeta**2)) if m.zeta < 1 else 0.0
    T_per_mm = abs(m.Kp_T * m.Kp_W * m.K_F) * (1 + overshoot)
    if rpm_step is None:
        rpm_step = _nice(min(budget / m.Kp_T, room_w))
    if z_step_mm is None:
        z_cap = budget / T_per_mm if T_per_mm > 0 else math.inf
        z_step_mm = _nice(min(0.1 * op.F_N / m.K_F, z_cap, room_z))
    if not 0 < rpm_step <= room_w / 0.9:
        raise ValueError(f"rpm_step {rpm_step:g} rpm: must be > 0 and leave op +- step inside the limits")
    if not 0 < z_step_mm <= room_z / 0.9:
        raise ValueError(f"z_step_mm {z_step_mm:g} mm: must be > 0 and leave op +- step inside the limits")
    return rpm_step, z_step_mm, T_per_mm, overshoot


def _schedules(
    recipe: Recipe,
    rpm_step: float,
    z_step_mm: float,
    rpm_steps: int,
    z_steps: int,
    holds: tuple[int, int, int],
) -> tuple[list[list[float]], list[list[float]], float]:
    """The speed steps then the z* steps, starts alternating tick parity so the mean delay is identifiable."""
    op, lim = recipe.operating_point, recipe.limits
    Ts = recipe.control_period_s
    hold_w, hold_z, last_z = holds
    levels = (1.0, 0.0, -1.0, 0.0)
    k = _ticks(LEAD_S, Ts)
    rpm_pts: list[list[float]] = [[0.0, op.rpm]]
    z_pts: list[list[float]] = [[0.0, op.z_mm]]
    parity = 0

    def add(points: list[list[float]], value: float, rate: float, hold: int) -> None:
        nonlocal k, parity
        # the first changed command is at tick k + 1: alternate its parity step by step
        if (k + 1) % 2 != parity:
            k += 1
        parity ^= 1
        n = _ramp_samples(value - points[-1][1], rate, Ts)
        points.append([round(k * Ts, 9), points[-1][1]])
        points.append([round((k + n) * Ts, 9), value])
        k += n + hold

    for i in range(rpm_steps):
        level = levels[i % 4] if i < rpm_steps - 1 else 0.0
        add(rpm_pts, op.rpm + level * rpm_step, lim.rpm_rate, hold_w)
    for i in range(z_steps):
        last = i == z_steps - 1
        level = 0.0 if last else levels[i % 4]
        add(z_pts, op.z_mm + level * z_step_mm, lim.z_rate, last_z if last else hold_z)
    duration = round(k * Ts, 9)
    if duration > MAX_DURATION_S:
        raise ValueError(
            f"the planned program would last {duration:g} s, more than the {MAX_DURATION_S:g} s a program "
            "may take: plan fewer steps (--rpm-steps, --z-steps), or check the [model] time constants "
            "and damping the holds follow"
        )
    rpm_pts.append([duration, op.rpm])
    z_pts.append([duration, op.z_mm])
    return rpm_pts, z_pts, duration


def plan_steps(
    recipe: Recipe,
    *,
    rpm_step: float | None = None,
    z_step_mm: float | None = None,
    rpm_steps: int = 16,
    z_steps: int = 20,
    T_budget: float = 0.5,
    z_hold_s: float | None = None,
    title: str | None = None,
) -> StepPlan:
    """Design a step-test program from ``recipe``'s [model], [limits] and [cell].

    Step sizes (unless given): the spindle step moves T by ``T_budget`` of the
    headroom to the softening onset, the z* step moves F by 10 % of the
    operating force or, with the resonance's overshoot, T by the same budget,
    whichever is smaller; both stay inside the limits. Holds: Td_T + 5 tau_T
    (at least 1 s) for speed steps, Td_F + 1/(zeta wn) for z* steps and
    Td_F + 3/(zeta wn) + 0.5 s for the last one, each after its ramp.
    """
    m = recipe.model
    Ts = recipe.control_period_s
    if rpm_steps < 2 or z_steps < 2:
        raise ValueError("plan at least 2 steps per input (up and back)")
    rpm_step, z_step_mm, T_per_mm, overshoot = _step_sizes(recipe, rpm_step, z_step_mm, T_budget)
    zeta_wn = m.zeta * m.wn
    hold_w = max(_ticks(1.0, Ts), _ticks(m.Td_T + 5 * m.tau_T, Ts))
    hold_z = _ticks(m.Td_F + 1.0 / zeta_wn if z_hold_s is None else z_hold_s, Ts)
    last_z = _ticks(m.Td_F + 3.0 / zeta_wn + 0.5, Ts)
    rpm_pts, z_pts, duration = _schedules(recipe, rpm_step, z_step_mm, rpm_steps, z_steps, (hold_w, hold_z, last_z))
    program = StepProgram(
        duration_s=duration,
        rpm=_dedupe(rpm_pts),
        z_mm=_dedupe(z_pts),
        travel_mm_min=recipe.weld.travel_mm_min,
        title=title or f"identification of the [model] of {Path(recipe.source).name}",
    )
    program_from_dict(program.as_table(), recipe, "<planned program>")  # never hand out an invalid plan
    return StepPlan(
        program=program,
        rpm_step=rpm_step,
        z_step_mm=z_step_mm,
        rpm_steps=rpm_steps,
        z_steps=z_steps,
        rpm_hold_s=hold_w * Ts,
        z_hold_s=hold_z * Ts,
        z_last_hold_s=last_z * Ts,
        T_excursion_degC=max(m.Kp_T * rpm_step, T_per_mm * z_step_mm),
        F_excursion_N=m.K_F * (1 + overshoot) * z_step_mm,
    )


def _dedupe(points: list[list[float]]) -> list[list[float]]:
    """Drop points that repeat the previous one exactly."""
    out = [points[0]]
    for p in points[1:]:
        if p != out[-1]:
            out.append(p)
    return out
