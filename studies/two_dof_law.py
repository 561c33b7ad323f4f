"""The study's two-degree-of-freedom paper's law: a bound on what a linear law gains on fig22.

Not a product: `studies/robust_mpc_corners.py` judges it (``--candidate integral_2dof``)
against the paper's controller on the corner plants, with ``--two-dof`` settings. With
``oracle`` it is told each simulated plant's K_F, Td_F and fn_hz.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fswmpc.controllers.integral import IntegralController


@dataclasses.dataclass(frozen=True)
class TwoDof:
    """Settings of the study's two-degree-of-freedom paper's law (``--two-dof``)."""

    gain: float = 1.4  # the feedforward's force gain, in units of the model's K_F (1.4: the stiffest corner)
    ramp_s: float = 1.5  # the feedforward's trailing ramp over the set-point's changes [s]
    Kc_F_scale: float = 1.0  # the integrator's gain, in units of [controller.integral] Kc_F
    lag_s: float = 0.3  # the reference model's lag after its delay and half the ramp [s]
    Td_F_scale: float = 1.0  # the reference model's delay, in units of the model's Td_F
    #: told the simulated plant: gain and Td_F_scale are its own, ramp_s one period of its mode (1/fn_hz)
    oracle: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "oracle":
                if not isinstance(v, bool):
                    raise ValueError(f"oracle = {v!r}: give 0 or 1")
                continue
            number = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            low = "> 0" if f.name == "gain" else ">= 0"
            if not number or v < 0 or (f.name == "gain" and v == 0):
                raise ValueError(f"{f.name} = {v!r}: give a number {low}")

    def for_plant(self, model, plant) -> TwoDof:
        """These settings on the simulated ``plant`` (a model): the oracle's are that plant's own.

        A ramp over one period of an undamped mode leaves it no residual vibration, so the
        oracle's feedforward alone takes the force to its set-point without overshoot."""
        if not self.oracle:
            return self
        return dataclasses.replace(
            self, gain=plant.K_F / model.K_F, Td_F_scale=plant.Td_F / model.Td_F, ramp_s=1.0 / plant.fn_hz
        )


class TwoDofIntegral(IntegralController):
    """The paper's law with a set-point feedforward in z*: a bound on what a linear law gains on fig22.

    A study's law, not a product. z* gets the force set-point's change, averaged over the
    trailing ``ramp_s``, divided by ``gain`` K_F (at 1.4 sized for the stiffest corner: on no
    corner does the feedforward alone move the steady force past the step); the integrator
    integrates the error against a reference model (the set-point delayed by ``Td_F_scale`` Td_F
    + ramp_s / 2 through a ``lag_s`` lag), so it closes only what the feedforward leaves instead
    of winding up during the delay.
    """

    name = "integral_2dof"

    def __init__(self, recipe, settings: TwoDof):
        g = recipe.controller("integral")
        super().__init__(recipe, dataclasses.replace(g, Kc_F=g.Kc_F * settings.Kc_F_scale))
        self.settings = settings
        self.F_model = 0.0  # the reference model's force [N]

    def _start(self, t_s: float, meas) -> None:
        super()._start(t_s, meas)
        self.F_model = self.plan.F_ref.value(t_s)

    def feedforward(self, t_s: float, meas) -> tuple[float, float]:
        rpm, z = super().feedforward(t_s, meas)
        if not self.plan.force_loop:
            return rpm, z
        st = self.settings
        window = np.clip(t_s - st.ramp_s * np.linspace(0.0, 1.0, 21), 0.0, None)
        dF = float(np.mean(self.plan.F_ref(window))) - self.plan.F_ref.value(0.0)
        return rpm, z + dF / (st.gain * self.recipe.model.K_F)

    def errors(self, t_s: float, meas) -> tuple[float, float]:
        e_T, e_F = super().errors(t_s, meas)
        if not self.plan.force_loop:
            return e_T, e_F
        st = self.settings
        delay_s = st.Td_F_scale * self.recipe.model.Td_F + st.ramp_s / 2
        target = self.plan.F_ref.value(max(t_s - delay_s, 0.0))
        self.F_model += self.Ts / (st.lag_s + self.Ts) * (target - self.F_model)
        return e_T, self.F_model - meas.F_N
