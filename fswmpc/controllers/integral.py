"""The paper's controller: two integral laws with static decoupling (section 3.4).

    u_T += Kc_T e_T Ts            (spindle speed demand, rpm)
    u_F += Kc_F e_F Ts            (z* demand, mm)
    w*  = u_T - Khat_W (z* - z*_0)
    z*  = u_F - Khat_Z (w* - w*_0)

solved jointly for (w*, z*), then bounded and rate limited. Anti-windup: after
limiting, each integrator is set to the value that reproduces the *applied*
command through the decoupling, so a saturated loop never accumulates demand
it cannot apply and leaves saturation as soon as its error changes sign.
Bumpless start: the integrators start at the actuators' current values.
An open loop follows its open-loop program; the decoupling still acts on z*
changes whatever their source (so a programmed z* step is decoupled too).
"""

from __future__ import annotations

from fswmpc.controllers.base import Controller, StepResult
from fswmpc.measurement import Measurement
from fswmpc.recipe import IntegralParams, Recipe


class DecoupledIntegral:
    """The integral law itself, reusable by controllers that change only the feedback signal."""

    def __init__(self, gains: IntegralParams, Ts: float):
        self.g = gains
        self.Ts = Ts
        self.u_T = 0.0  # rpm, deviation from w*_0
        self.u_F = 0.0  # mm, deviation from z*_0
        self.w0 = 0.0
        self.z0 = 0.0

    def start(self, rpm: float, z_mm: float) -> None:
        self.w0, self.z0 = rpm, z_mm
        self.u_T = 0.0
        self.u_F = 0.0

    def integrate(self, e_T: float | None, e_F: float | None) -> None:
        """Advance the integrators by one period; ``None`` leaves a loop's integrator alone."""
        if e_T is not None:
            self.u_T += self.g.Kc_T * e_T * self.Ts
        if e_F is not None:
            self.u_F += self.g.Kc_F * e_F * self.Ts

    def command(self, rpm_open: float | None, z_open: float | None) -> tuple[float, float]:
        """(w*, z*) through the decoupling; a given open-loop value replaces that loop's law."""
        Kw, Kz = self.g.Khat_W, self.g.Khat_Z
        if rpm_open is None and z_open is None:
            dw = (self.u_T - Kw * self.u_F) / (1.0 - Kw * Kz)
            dz = self.u_F - Kz * dw
        elif rpm_open is None:
            dz = z_open - self.z0
            dw = self.u_T - Kw * dz
        elif z_open is None:
            dw = rpm_open - self.w0
            dz = self.u_F - Kz * dw
        else:
            dw, dz = rpm_open - self.w0, z_open - self.z0
        return self.w0 + dw, self.z0 + dz

    def track(self, rpm_applied: float, z_applied: float, temperature: bool, force: bool) -> None:
        """Anti-windup: make the integrators reproduce the applied command."""
        dw, dz = rpm_applied - self.w0, z_applied - self.z0
        if temperature:
            self.u_T = dw + self.g.Khat_W * dz
        if force:
            self.u_F = dz + self.g.Khat_Z * dw

    def terms(self) -> dict[str, float]:
        return {"u_T_rpm": self.u_T, "u_F_mm": self.u_F}


class IntegralController(Controller):
    """The paper's decoupled integral controller, ``[controller.integral]``."""

    name = "integral"

    def __init__(self, recipe: Recipe, gains: IntegralParams | None = None):
        super().__init__(recipe)
        self.gains = gains or recipe.controller("integral")
        self.law = DecoupledIntegral(self.gains, self.Ts)

    def _start(self, t_s: float, meas: Measurement) -> None:
        self.law.start(*self.own_last)

    def errors(self, t_s: float, meas: Measurement) -> tuple[float, float]:
        """Set-point minus measurement for (T degC, F N)."""
        plan = self.plan
        return plan.T_ref.value(t_s) - plan.temperature(meas), plan.F_ref.value(t_s) - meas.F_N

    def step(self, t_s: float, meas: Measurement) -> StepResult:
        e_T, e_F = self.errors(t_s, meas)
        return self.step_with_errors(t_s, e_T, e_F, self.feedforward(t_s, meas))

    def _follow(self, rpm: float, z_mm: float) -> None:
        self.law.track(*self.own_last, self.plan.temperature_loop, self.plan.force_loop)

    def step_with_errors(self, t_s: float, e_T: float, e_F: float, ff: tuple[float, float] = (0.0, 0.0)) -> StepResult:
        """One step of the law on given errors (a Smith predictor feeds corrected ones).

        ``ff``: the feedforward (rpm, mm) added to the law's command before the limits, at most at
        the rate limits; the integrators track the applied command less it (anti-windup never
        absorbs it).
        """
        plan = self.plan
        law = self.law
        law.integrate(e_T if plan.temperature_loop else None, e_F if plan.force_loop else None)
        rpm, z = law.command(
            None if plan.temperature_loop else plan.rpm_program.value(t_s),
            None if plan.force_loop else plan.z_program.value(t_s),
        )
        ff = self.ramped(ff)
        rpm, z, flags = self._limit(rpm, z, ff)
        law.track(*self.own_last, plan.temperature_loop, plan.force_loop)
        terms = {"e_T_degC": e_T, "e_F_N": e_F, **law.terms()}
        return self.with_feedforward(StepResult(rpm, z, "limited" if flags.any else "ok", flags, terms), ff)
