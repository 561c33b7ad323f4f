"""Smith predictor around the paper's decoupled integral law (the paper's p. 22 outlook).

The recipe's model runs inside the controller twice, driven by the commands
actually sent (after bounds and rate limits):

* ``y_delayed`` -- the whole model, Table 1 delays included: what the
  measurement should show if the model were exact;
* ``y_fast`` -- the same coupled model with each delay cut to one control
  period (the least any sampled loop has): what the process will do.

The integral law (:class:`fswmpc.controllers.integral.DecoupledIntegral`)
then acts on the corrected error

    e = r - (y_meas - y_delayed + y_fast),

so a nominal loop sees the delay-free process and its gains can rise above
the paper's; whatever the model misses (disturbances, mismatch) still enters
through ``y_meas - y_delayed`` and is integrated out.

Anti-windup: both models see the applied, limited command, and the
integrators are re-aligned to it after limiting (``DecoupledIntegral.track``),
so saturation neither winds up the law nor makes the prediction drift away
from what the process receives. Bumpless start: models at rest, integrators
at the actuators' current values, deviations taken from the values at start.
"""

from __future__ import annotations

import numpy as np

from fswmpc.controllers.base import StepResult
from fswmpc.controllers.integral import IntegralController
from fswmpc.measurement import Measurement
from fswmpc.models.discrete import DiscreteModel, ModelRun, discretize
from fswmpc.recipe import ModelParams, Recipe, SmithParams


def delay_free_params(model: ModelParams, Ts: float) -> ModelParams:
    """The model the predictor feeds back: both delays cut to one sample (the causal minimum)."""
    return model.replace(Td_T=Ts, Td_F=Ts)


def delay_free_model(model: ModelParams, Ts: float) -> DiscreteModel:
    """:func:`delay_free_params` at sample time ``Ts``."""
    return discretize(delay_free_params(model, Ts), Ts)


class SmithPredictor(IntegralController):
    """Decoupled integral control on Smith-corrected errors, ``[controller.smith]``."""

    name = "smith"

    def __init__(self, recipe: Recipe, gains: SmithParams | None = None):
        super().__init__(recipe, gains or recipe.controller("smith"))
        self.delayed = ModelRun(discretize(recipe.model, self.Ts))
        self.fast = ModelRun(delay_free_model(recipe.model, self.Ts))
        self.u0 = np.zeros(2)  # (rpm, mm) at start: the model's origin
        self.y0 = np.zeros(2)  # (degC, N) at start
        self._u = np.zeros(2)

    def _start(self, t_s: float, meas: Measurement) -> None:
        super()._start(t_s, meas)
        self.delayed.reset()
        self.fast.reset()
        self.u0[:] = self.own_last  # the models see the commands less the feedforward
        self.y0[:] = (self.plan.temperature(meas), meas.F_N)
        self._advance_pending = False

    def step(self, t_s: float, meas: Measurement) -> StepResult:
        plan = self.plan
        if self._advance_pending:  # the models take the last command applied (own, or followed)
            own = self.own_last  # less the feedforward: it compensates what the models do not know
            self._u[0] = own[0] - self.u0[0]
            self._u[1] = own[1] - self.u0[1]
            self.delayed.advance(self._u)
            self.fast.advance(self._u)
        y_d = self.delayed.output()
        y_f = self.fast.output()
        T_model_err = plan.temperature(meas) - self.y0[0] - y_d[0]  # what the model misses
        F_model_err = meas.F_N - self.y0[1] - y_d[1]
        e_T = plan.T_ref.value(t_s) - self.y0[0] - (T_model_err + y_f[0])
        e_F = plan.F_ref.value(t_s) - self.y0[1] - (F_model_err + y_f[1])
        res = self.step_with_errors(t_s, e_T, e_F, self.feedforward(t_s, meas))
        self._advance_pending = True  # advanced at the next step, with what was applied
        res.terms.update(T_model_err_degC=float(T_model_err), F_model_err_N=float(F_model_err))
        return res
