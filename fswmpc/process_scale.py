"""The paper's experiments carried onto another recipe's process, keeping what each one means.

The built-in scenarios (:mod:`fswmpc.scenarios`) are written in the paper's units: its operating
point (2000 rpm, 10.5 mm, 550 degC, 4000 N), its quality windows (+-10 degC, +-250 N) and its
process (Table 1: Kp_T 0.04 degC/rpm, K_F 500 N/mm). On a recipe of another material or machine,
absolute numbers lose their meaning: a 2300 rpm traverse that holds the paper's tool 12 degC above
its set-point takes a hotter process into its softening; a 3 mm surface ramp that drifts the
paper's force by 1500 N drives a stiff mill's far past its limits. So each quantity keeps its
effect, in the recipe's own quality windows:

* temperatures -- set-points ``T_op + k_T (T - 550)``, with ``k_T`` the ratio of the temperature
  windows (``[weld] T_window_degC`` / 10 degC): a step of one window stays one window;
* forces -- ``F_op + k_F (F - 4000)``, ``k_F`` = ``[weld] F_window_N`` / 250 N;
* spindle programs and heat disturbances (rpm-equivalent) -- offsets from the paper's 2000 rpm x
  ``k_rpm = k_T Kp_T(paper) / Kp_T``: the temperature they cause, in windows, is the paper's;
* a scenario's own spindle speed (``op_rpm``: where the weld rests at T_op, e.g. fig29's 1710 rpm
  at the bottom of the range, so the spindle can make up the copper's heat loss) keeps its place
  in the spindle's range (``[limits] rpm_min``..``rpm_max``);
* z* and surface disturbances [mm] -- offsets from the paper's 10.5 mm x
  ``k_z = k_F K_F(paper) / K_F``: the force they cause, in windows, is the paper's;
* in an experiment with the temperature loop open (fig20, fig22-23), what it imposes on the force
  (F* steps, a z* program) also heats the tool through the coupling (``Kp_T Kp_W`` degC per N),
  and nothing holds the temperature: such a force is scaled by ``k_open = min(1, k_T Kp_T Kp_W
  (paper) / (k_F Kp_T Kp_W))``, so that neither its force in force windows nor the heat it
  causes in temperature windows exceeds the paper's. (Without it a +500 N step of fig22 with the
  spindle held takes a process with Kp_T 0.07 17.5 degC up, into its degrade band: an experiment
  no lab would run, which no controller can pass.) Disturbances stay: they test the loops.

Times, durations and travel speeds stay. On the paper's recipe every factor is exactly 1 and every
offset 0, and the scenarios are the very same objects: its figures do not change. The paper's
numbers come from its recipe file (``fswmpc/data/paper.toml``), the one place they are written.
A recipe's own scenarios (``[weld]``, ``[scenario.NAME]``) are in its own units and never mapped.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fswmpc.recipe import Recipe, load_recipe


@dataclass(frozen=True)
class ProcessScale:
    """How the paper's numbers map onto one recipe's process (module docstring)."""

    k_T: float  # recipe degC per paper degC (temperature windows)
    k_F: float  # recipe N per paper N (force windows)
    k_rpm: float  # recipe rpm per paper rpm (the same temperature effect, in windows)
    k_z: float  # recipe mm per paper mm (the same force effect, in windows)
    k_open: float  # the force an open-temperature experiment imposes, x this (<= 1: its heat, in windows)
    paper: tuple[float, float, float, float]  # the paper's operating point: rpm, z_mm, T_degC, F_N
    recipe: tuple[float, float, float, float]  # the recipe's
    rpm_range: tuple[tuple[float, float], tuple[float, float]]  # ([limits] rpm_min, rpm_max): paper's, recipe's

    @property
    def identity(self) -> bool:
        same = self.paper == self.recipe and self.rpm_range[0] == self.rpm_range[1]
        return same and (self.k_T, self.k_F, self.k_rpm, self.k_z, self.k_open) == (1.0, 1.0, 1.0, 1.0, 1.0)

    def op_rpm(self, paper_rpm: float) -> float:
        """A scenario's resting spindle speed: the same place in the recipe's spindle range."""
        (lo0, hi0), (lo1, hi1) = self.rpm_range
        return lo1 + (paper_rpm - lo0) * (hi1 - lo1) / (hi0 - lo0)

    def z_mm(self, paper_z_mm: float) -> float:
        return self.recipe[1] + self.k_z * (paper_z_mm - self.paper[1])

    def F_N(self, paper_F_N: float) -> float:
        return self.recipe[3] + self.k_F * (paper_F_N - self.paper[3])


@functools.lru_cache(maxsize=1)
def _paper() -> Recipe:
    return load_recipe("paper")


def _op(recipe: Recipe) -> tuple[float, float, float, float]:
    op = recipe.operating_point
    return (op.rpm, op.z_mm, op.T_degC, op.F_N)


def process_scale(recipe: Recipe) -> ProcessScale:
    """The map from the paper's process onto ``recipe``'s (module docstring)."""
    paper = _paper()
    k_T = recipe.weld.T_window_degC / paper.weld.T_window_degC
    k_F = recipe.weld.F_window_N / paper.weld.F_window_N
    coupling = recipe.model.Kp_T * recipe.model.Kp_W  # degC per N of force, steady state
    heat = k_T * paper.model.Kp_T * paper.model.Kp_W / (k_F * coupling) if coupling > 0 else 1.0
    return ProcessScale(
        k_T=k_T,
        k_F=k_F,
        k_rpm=k_T * paper.model.Kp_T / recipe.model.Kp_T,
        k_z=k_F * paper.model.K_F / recipe.model.K_F,
        k_open=min(1.0, heat),
        paper=_op(paper),
        recipe=_op(recipe),
        rpm_range=((paper.limits.rpm_min, paper.limits.rpm_max), (recipe.limits.rpm_min, recipe.limits.rpm_max)),
    )


def on_recipe(scenario: Any, recipe: Recipe) -> Any:
    """A built-in (paper-unit) :class:`~fswmpc.scenarios.Scenario` on ``recipe``'s process.

    The paper's recipe gets the scenario itself back.
    """
    s = process_scale(recipe)
    if s.identity:
        return scenario
    (rpm0, z0, T0, F0), (rpm1, z1, T1, F1) = s.paper, s.recipe
    k_open = 1.0 if scenario.temperature_loop else s.k_open

    def opt(value: float | None, f) -> float | None:
        return None if value is None else f(value)

    return dataclasses.replace(
        scenario,
        title=f"{scenario.title} (mapped onto {Path(recipe.source).stem}'s process)",
        T_ref=scenario.T_ref.mapped(s.k_T, T0, T1),
        F_ref=scenario.F_ref.mapped(s.k_F * k_open, F0, F1),
        rpm_program=None if scenario.rpm_program is None else scenario.rpm_program.mapped(s.k_rpm, rpm0, rpm1),
        z_program=None if scenario.z_program is None else scenario.z_program.mapped(s.k_z * k_open, z0, z1),
        heat_rpm=scenario.heat_rpm.mapped(s.k_rpm),
        surface_mm=scenario.surface_mm.mapped(s.k_z),
        op_rpm=opt(scenario.op_rpm, s.op_rpm),
        op_z_mm=opt(scenario.op_z_mm, s.z_mm),
        op_F_N=opt(scenario.op_F_N, s.F_N),
    )
