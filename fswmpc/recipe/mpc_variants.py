"""The MPC's variants, each its own section with the MPC's settings: ``[controller.mpc_robust]``, the
multi-stage MPC robust by default, and ``[controller.nmpc]``, the nonlinear MPC."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from fswmpc.recipe.mpc_params import (
    ROBUST_CHOICES,
    WEIGHT_MAX,
    MPCParams,
    _band_stride,
    _band_T,
    _nominal_weight,
    _obs_heat_level,
    _obs_heat_slope,
    _robust_horizon,
    _weight_F,
    _weight_move_z,
    _weight_slack_F,
)
from fswmpc.schema import ConfigError, spec

if TYPE_CHECKING:
    from fswmpc.recipe import Recipe


@dataclass(frozen=True)
class RobustMPCParams(MPCParams):
    """The multi-stage MPC (``fswmpc.controllers.mpc``): the MPC's settings, robust by default.

    Besides ``robust``, the defaults that differ from ``[controller.mpc]``:
    ``robust_nominal_weight`` = 30: the nominal plant carries 30 of the expected cost's
    38 (8 corners) parts. The corners' tracking terms pull the shared first move towards a
    compromise between gains +-50 % apart, and on the nominal plant that cost 2.7-4.5x the
    nominal MPC's temperature IAE on fig21 and fig26 at equal weights; at 30 it stays
    within 1.4x on every scenario, while every corner keeps its ceiling and band rows at the
    full ``weight_slack``. ``weight_slack`` = 100 (at 1000 OSQP needs thousands of
    iterations on the soft corner plants). The tolerances are 1e-3 (a
    thousandth of a rate limit per move; the first move is clipped to the rate limit
    anyway), the iteration limit 4000, and the soft rows every 3rd sample
    (``robust_band_stride``): the per-step p99 at 8 scenarios goes with the row count.
    ``robust_horizon_s`` = 0.3 (the moves of the first 0.3 s shared: with only the first
    shared, the stiff, hot corners ran away on 2 of 170 corner (plant, scenario) pairs,
    with 0.3 s on none) and ``robust_band_T_degC`` = 6 (at 2, the shared moves lag a
    temperature sinusoid: 1.6x the nominal MPC's IAE on fig21; at 6, 1.24x).
    A heat-input observer that follows a level more and a slope less
    (``obs_heat_level_rpm`` 2 -> 20, ``obs_heat_slope_rpm`` 50 -> 30): the drift it
    follows for free is feedback too, and with the nominal MPC's observer the
    unconstrained law is unstable on the plants with Kp_T and Td_T both at their upper
    ends (least damping -0.026 over the 32 corners of Kp_T +-50 %, K_F +-40 %, fn +-30 %,
    delays +-25 %; with these, 0.06: ``fswmpc.robustness.linear``). The bands alone only
    bounded that oscillation to their width. The force error weighted 40x (``weight_F`` 40,
    ``weight_move_z`` 300, ``weight_slack_F`` 1000; the nominal MPC's 1, 30, 1000): against
    its z* moves the force error weighs 4x the nominal MPC's, and against the temperature
    error 40x, so the expected cost no longer buys temperature with z* when the spindle
    saturates (fig26 on the soft plants with Kp_T -50 %: force errors 100-220 N above the
    paper's decoupled controller's at weight_F 1 or 4).
    See ``docs/robust_mpc.md``.
    """

    section: ClassVar[str] = "mpc_robust"

    robust: str = spec(
        "multistage",
        doc="'multistage': predict for the [uncertainty] corners over robust_keys too (scenario tree)",
        choices=ROBUST_CHOICES,
    )
    weight_slack: float = spec(
        100.0, doc="penalty of a ceiling or band violation of one scale (quadratic), per scenario", gt=0, le=WEIGHT_MAX
    )
    eps_abs: float = spec(1e-3, doc="OSQP absolute tolerance (scaled moves, rate limit = 1)", gt=0, le=1e-2)
    eps_rel: float = spec(1e-3, doc="OSQP relative tolerance", gt=0, le=1e-2)
    max_iter: int = spec(4000, doc="OSQP iteration limit per step (the tree's QP is larger)", ge=10, le=100000)
    robust_nominal_weight: float = _nominal_weight(30.0)
    robust_horizon_s: float = _robust_horizon(0.3)
    robust_band_T_degC: float = _band_T(6.0)
    robust_band_stride: int = _band_stride(3)
    weight_F: float = _weight_F(40.0)
    weight_move_z: float = _weight_move_z(300.0)
    weight_slack_F: float = _weight_slack_F(1000.0)
    obs_heat_level_rpm: float = _obs_heat_level(20.0)
    obs_heat_slope_rpm: float = _obs_heat_slope(30.0)


@dataclass(frozen=True)
class NMPCParams(MPCParams):
    """The nonlinear MPC (:mod:`fswmpc.controllers.nmpc`): the MPC's settings, its prediction model
    the [model]'s plus the [cell]'s softening of the force, solved by one SQP step per period.

    The MPC's fields keep their meaning (cost, scales, ceilings, observer, OSQP); ``robust`` must stay
    ``"off"``. ``T_ceiling_degC`` is the process (probe) temperature the force may not heat past: with
    ``ceiling_T_by_z`` also through z* when the temperature loop is open, since the heat of a deeper
    plunge is what softens the material.

    Defaults that differ from ``[controller.mpc]``, measured on fig22 against the plant Kp_T 0.06,
    K_F 700, fn_hz 0.5 (hotter, stiffer and slower than Table 1; docs/nmpc.md): ``F_ramp_N_s`` = 500
    (the tracked force ramps over 2 s per 500 N step: with steps the force overshoots into the
    softening there; at 400 N/s the nominal fig22 force IAE is 1.34x the MPC's, at 500 1.11x); a heat
    observer of level 20 / slope 5 while the temperature loop is open (with the MPC's 2 / 50 the heat
    slope, extrapolated over the horizon, swings the temperature ceiling and z* with it into a lasting
    oscillation through the softening); OSQP tolerances 1e-4 and 4000 iterations (at 1e-5 / 400 the
    QPs linearised in the softening end at the iteration limit).
    """

    section: ClassVar[str] = "nmpc"

    sqp_iterations: int = spec(
        1,
        doc="SQP (Gauss-Newton) steps per control period from the shifted last solution; 1: real-time iteration",
        ge=1,
        le=20,
    )
    ceiling_T_by_z: bool = spec(
        True, doc="the temperature ceiling also acts through z* when the temperature loop is open (force only)"
    )
    F_ramp_N_s: float = spec(
        500.0,
        unit="N/s",
        doc="the force set-points the cost tracks change at most at this rate, forward and backward in time,"
        " averaged (a step becomes a centred ramp at half the rate); 0: as scheduled",
        ge=0,
        le=100000.0,
    )
    eps_abs: float = spec(1e-4, doc="OSQP absolute tolerance (scaled moves, rate limit = 1)", gt=0, le=1e-2)
    eps_rel: float = spec(1e-4, doc="OSQP relative tolerance", gt=0, le=1e-2)
    max_iter: int = spec(
        4000, doc="OSQP iteration limit per SQP step (the softening's slope conditions it worse)", ge=10, le=100000
    )
    obs_heat_level_open_rpm: float = spec(
        20.0,
        unit="rpm/sqrt(s)",
        doc="observer with the temperature loop open: random walk of the heat-input disturbance level",
        gt=0,
        le=10000.0,
    )
    obs_heat_slope_open_rpm: float = spec(
        5.0,
        unit="rpm/s/sqrt(s)",
        doc="observer with the temperature loop open: random walk of the heat-input disturbance slope",
        gt=0,
        le=10000.0,
    )
    hold_margin_N: float = spec(
        25.0,
        unit="N",
        doc="a force set-point missed by more at the horizon's end, at the ceiling, is reported held",
        gt=0,
        le=10000.0,
    )

    def check(self, recipe: Recipe, source: str) -> None:
        super().check(recipe, source)
        if self.robust != "off":
            raise ConfigError(
                source,
                f"[controller.{self.section}] robust",
                f"{self.robust!r}: the nonlinear MPC is nominal; give 'off'",
            )
