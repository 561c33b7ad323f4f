"""The paper's law with the set-point preview the MPC gets: a like-for-like comparison.

The MPC sees the set-points ahead; the paper's integral law does not, so a comparison of the
two mixes what the preview buys (tracking) with what the law itself buys. ``integral_ff`` is
the paper's decoupled integral law (``[controller.integral_ff]``, by default the paper's
gains) with a two-degree-of-freedom set-point path built from what the MPC's reference
moves are built from (:mod:`fswmpc.controllers.mpc`):

* **feedforward**: the static inverse of the recipe's model (the DC gain matrix of eq. 7-8)
  applied to the set-points previewed one output delay ahead (``Td_T``, ``Td_F``), each
  averaged over the MPC's ``ref_smoothing_s`` around that instant; a loop that is open
  gets none. It is added to the law's command, at most at the rate limits.
* **reference model**: the recipe's model (delays included) driven by that feedforward says
  what the outputs should do; the integrators act on the error against it instead of the
  raw set-point error, so they do not wind up during the delay while the feedforward is
  already on its way. On the model's own plant the feedback sees no set-point change at all,
  and on another plant it integrates only what the model missed.

The feedback loop is the paper's: its stability and margins are those of ``integral`` with
the same gains, which is why tuning gives it the integral's gains.
"""

from __future__ import annotations

import numpy as np

from fswmpc.controllers.base import StepResult
from fswmpc.controllers.integral import IntegralController
from fswmpc.limits import toward
from fswmpc.measurement import Measurement
from fswmpc.models.discrete import ModelRun, discretize
from fswmpc.process import steady_state_gain
from fswmpc.recipe import Recipe


class IntegralFeedforward(IntegralController):
    """The paper's law plus the MPC's set-point preview (module docstring), ``[controller.integral_ff]``."""

    name = "integral_ff"

    def __init__(self, recipe: Recipe, gains=None):
        super().__init__(recipe, gains or recipe.controller("integral_ff"))
        m = recipe.model
        self.reference = ModelRun(discretize(m, self.Ts))
        self.G0 = steady_state_gain(m)
        half = int(round(recipe.controller("mpc").ref_smoothing_s / (2 * self.Ts)))
        self._offsets = self.Ts * np.arange(-half, half + 1)
        self.r0 = np.zeros(2)  # set-points at start (degC, N): the reference model's origin
        self.u_ff = np.zeros(2)  # the preview's feedforward (rpm, mm) sent last
        self._pending = False

    def _start(self, t_s: float, meas: Measurement) -> None:
        super()._start(t_s, meas)
        self.reference.reset()
        self.r0[:] = (self.plan.T_ref.value(t_s), self.plan.F_ref.value(t_s))
        self.u_ff[:] = 0.0
        self._pending = False

    def preview(self, t_s: float) -> np.ndarray:
        """(w*, z*) deviations the static inverse asks for, from the set-points one delay ahead."""
        plan, m = self.plan, self.recipe.model
        dT = float(np.mean(plan.T_ref(t_s + m.Td_T + self._offsets))) - self.r0[0]
        dF = float(np.mean(plan.F_ref(t_s + m.Td_F + self._offsets))) - self.r0[1]
        G = self.G0
        if plan.temperature_loop and plan.force_loop:
            return np.linalg.solve(G, [dT, dF])
        if plan.temperature_loop:
            return np.array([dT / G[0, 0], 0.0])
        if plan.force_loop:
            return np.array([0.0, dF / G[1, 1]])
        return np.zeros(2)

    def step(self, t_s: float, meas: Measurement) -> StepResult:
        if self._pending:  # the reference model takes the feedforward sent last
            self.reference.advance(self.u_ff)
        y_ref = self.r0 + self.reference.output()
        L = self.recipe.limits
        want = self.preview(t_s)
        self.u_ff = np.array(
            [toward(self.u_ff[0], want[0], L.rpm_rate * self.Ts), toward(self.u_ff[1], want[1], L.z_rate * self.Ts)]
        )
        e_T = float(y_ref[0]) - self.plan.temperature(meas)
        e_F = float(y_ref[1]) - meas.F_N
        ff = self.feedforward(t_s, meas)
        res = self.step_with_errors(t_s, e_T, e_F, (ff[0] + self.u_ff[0], ff[1] + self.u_ff[1]))
        self._pending = True
        res.terms.update(T_reference_degC=float(y_ref[0]), F_reference_N=float(y_ref[1]))
        return res
