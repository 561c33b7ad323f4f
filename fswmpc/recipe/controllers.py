"""The controllers' sections of a recipe: the integral laws' (``[controller.integral]``,
``[controller.smith]``, ``[controller.integral_ff]``) and ``CONTROLLER_PARAMS``, every section's class.
The MPCs' sections are :mod:`fswmpc.recipe.mpc_params` and :mod:`fswmpc.recipe.mpc_variants`, named
here too."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from fswmpc.recipe.mpc_params import MAX_ROBUST_KEYS, QP_SOLVERS, ROBUST_CHOICES, WEIGHT_MAX, MPCParams
from fswmpc.recipe.mpc_variants import NMPCParams, RobustMPCParams
from fswmpc.recipe.sections import _require
from fswmpc.schema import spec

__all__ = [
    "CONTROLLER_PARAMS",
    "KC_F_MAX",
    "KC_T_MAX",
    "LOOP_STEP_MAX",
    "MAX_ROBUST_KEYS",
    "QP_SOLVERS",
    "ROBUST_CHOICES",
    "WEIGHT_MAX",
    "IntegralFFParams",
    "IntegralParams",
    "MPCParams",
    "NMPCParams",
    "RobustMPCParams",
    "SmithParams",
]

if TYPE_CHECKING:
    from fswmpc.recipe import Recipe

#: Bounds of the integral laws' gains. The fastest slews any recipe may set ([limits] rpm_rate
#: <= 20000 rpm/s, z_rate <= 50 mm/s) are reached by these gains on an error the size of a quality
#: window (10 degC, 250 N); a larger gain only saturates the slew limit on a smaller error.
KC_T_MAX = 2000.0
KC_F_MAX = 0.2
_KC_T_WHY = "at most 2000 (a 10 degC error then asks for 20000 rpm/s, the fastest [limits] rpm_rate)"
_KC_F_WHY = "at most 0.2 (a 250 N error then asks for 50 mm/s, the fastest [limits] z_rate)"
#: Khat_W ~ Kp_W K_F and Khat_Z ~ Kp_Z Kp_T: the decouplings within what the [model] ranges allow.
_KHAT_W = {"ge": -1.0e7, "le": 1.0e7}
_KHAT_Z = {"ge": -0.1, "le": 0.1}
_KHAT_W_WHY = "within +-1e7, the largest |Kp_W| K_F the [model] allows"
_KHAT_Z_WHY = "within +-0.1, the largest |Kp_Z| Kp_T the [model] allows"
#: The largest one-period correction Kc K Ts of an integral loop (see IntegralParams._check_loop_rates).
LOOP_STEP_MAX = 2.0


@dataclass(frozen=True)
class IntegralParams:
    """The paper's decoupled integral controller (section 3.4)."""

    section: ClassVar[str] = "integral"

    Kc_T: float = spec(20.0, unit="rpm/(degC s)", doc=f"temperature integral gain; {_KC_T_WHY}", ge=0, le=KC_T_MAX)
    Kc_F: float = spec(0.001, unit="mm/(N s)", doc=f"force integral gain; {_KC_F_WHY}", ge=0, le=KC_F_MAX)
    Khat_W: float = spec(250.0, unit="rpm/mm", doc=f"static decoupling z* -> w* (Kp_W K_F); {_KHAT_W_WHY}", **_KHAT_W)
    Khat_Z: float = spec(0.0, unit="mm/rpm", doc=f"static decoupling w* -> z*; {_KHAT_Z_WHY}", **_KHAT_Z)

    def check(self, recipe: Recipe, source: str) -> None:
        _require(
            abs(self.Khat_W * self.Khat_Z) < 1.0,
            source,
            f"[controller.{self.section}] Khat_Z",
            "|Khat_W * Khat_Z| must be < 1 for the decoupling to be invertible",
        )
        self._check_loop_rates(recipe, source)

    def _check_loop_rates(self, recipe: Recipe, source: str) -> None:
        """Each loop's one-period correction Kc K Ts (K: the model's static gain) below 2.

        At 2 the law's correction of one period overshoots the error by the error itself: on a
        plant of that static gain and one period of delay the loop oscillates without decay, and
        more delay or a lag lowers that limit. A loose bound (the paper's loops go unstable at a
        tenth of it and less), but one relative to the model: a gain that is plausible for
        a stiff plant is refused for a soft one. ``fswmpc analyze`` gives the loops' margins."""
        m, Ts = recipe.model, recipe.control_period_s
        for key, gain, plant_gain, what in (
            ("Kc_T", self.Kc_T, m.Kp_T, f"[model] Kp_T = {m.Kp_T:g} degC/rpm"),
            ("Kc_F", self.Kc_F, m.K_F, f"[model] K_F = {m.K_F:g} N/mm"),
        ):
            limit = LOOP_STEP_MAX / (plant_gain * Ts)
            _require(
                gain < limit,
                source,
                f"[controller.{self.section}] {key}",
                f"{gain:g} with {what} corrects {gain * plant_gain * Ts:g} times the error in one control period"
                f" ({Ts:g} s), an oscillating loop; allowed: {key} < {limit:.4g} (a correction below 2)",
            )


@dataclass(frozen=True)
class SmithParams(IntegralParams):
    """Smith predictor around the paper's decoupled integral law.

    The law acts on the error corrected by the recipe's model,
    e = r - (y_meas - y_model_delayed + y_model_delay_free), so the loop sees
    (nominally) no transport delay and the gains can rise above the paper's,
    up to what the resonance and the model mismatch tolerate: the defaults
    keep >= 6 dB gain margin on the delay-free loops and stay stable for the
    plant at +-30 % gains, +-25 % delays and +-30 % natural frequency.
    """

    section: ClassVar[str] = "smith"

    Kc_T: float = spec(
        75.0, unit="rpm/(degC s)", doc=f"temperature integral gain (delay-free loop); {_KC_T_WHY}", ge=0, le=KC_T_MAX
    )
    Kc_F: float = spec(
        0.0016, unit="mm/(N s)", doc=f"force integral gain (delay-free loop); {_KC_F_WHY}", ge=0, le=KC_F_MAX
    )


@dataclass(frozen=True)
class IntegralFFParams(IntegralParams):
    """The paper's law with the MPC's set-point preview (:mod:`fswmpc.controllers.integral_ff`): the
    paper's gains and decoupling; the preview's smoothing is ``[controller.mpc] ref_smoothing_s``."""

    section: ClassVar[str] = "integral_ff"


CONTROLLER_PARAMS: dict[str, type] = {
    "integral": IntegralParams,
    "smith": SmithParams,
    "mpc": MPCParams,
    "mpc_robust": RobustMPCParams,
    "integral_ff": IntegralFFParams,
    "nmpc": NMPCParams,
}
