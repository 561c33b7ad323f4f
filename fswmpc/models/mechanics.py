"""Lumped 1-DOF mechanics behind the force model (paper section 3.2).

A mass m between two springs k and two dampers c (robot and workpiece):
F/z* = (c s + k)^2 / (m s^2 + 2 c s + 2 k). Hence K_F = k/2, wn = sqrt(2k/m),
zeta = c / (m wn), tau_z = c / k. The paper's "~1 mm/kN" robot compliance is one
spring's, 1/k = 1/(2 K_F): K_F = 500 N/mm is 2 mm/kN at the tool (the two springs in
series), and the CNC mill's 0.05 mm/kN spring gives K_F = 10000 N/mm, 0.1 mm/kN.

Table 1 gives four numbers for three physical parameters: taking m and c from
(K_F, fn_hz, zeta) implies tau_z = c/k = zeta m wn / k = 2 zeta / wn = 0.091 s
(0.2 and 0.7 Hz) rather than the fitted 0.07 s. Stiffness studies therefore scale k with m and c fixed and scale the
recipe's own tau_z by the same 1/k factor, so that factor 1 returns the recipe
exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fswmpc.recipe import ModelParams


@dataclass(frozen=True)
class LumpedMechanics:
    """Mass [kg], stiffness of each spring [N/m], damping of each damper [N s/m]."""

    m_kg: float
    k_N_per_m: float
    c_Ns_per_m: float

    @classmethod
    def from_model(cls, model: ModelParams) -> LumpedMechanics:
        k = 2.0 * model.K_F * 1e3  # N/mm -> N/m, two springs
        m = 2.0 * k / model.wn**2
        c = model.zeta * m * model.wn
        return cls(m, k, c)

    @property
    def compliance_mm_per_kN(self) -> float:
        """Static compliance of the series path seen at the tool (1/K_F)."""
        K_F_N_per_mm = self.k_N_per_m / 2.0 / 1e3
        return 1e3 / K_F_N_per_mm

    @property
    def wn(self) -> float:
        return math.sqrt(2.0 * self.k_N_per_m / self.m_kg)

    @property
    def zeta(self) -> float:
        return self.c_Ns_per_m / (self.m_kg * self.wn)


def with_stiffness(model: ModelParams, factor: float) -> ModelParams:
    """The model of the same cell with every spring ``factor`` times stiffer.

    K_F scales by factor, wn by sqrt(factor), zeta by 1/sqrt(factor) (m, c fixed)
    and tau_z = c/k by 1/factor.
    """
    if factor <= 0:
        raise ValueError(f"stiffness factor must be > 0, got {factor}")
    root = math.sqrt(factor)
    return model.replace(
        K_F=model.K_F * factor,
        fn_hz=model.fn_hz * root,
        zeta=model.zeta / root,
        tau_z=model.tau_z / factor,
    )


def with_compliance(model: ModelParams, compliance_mm_per_kN: float) -> ModelParams:
    """The model with the static compliance 1/K_F set to ``compliance_mm_per_kN``."""
    current = 1e3 / model.K_F
    return with_stiffness(model, current / compliance_mm_per_kN)
