"""The MPC's section of a recipe, ``[controller.mpc]``: its cost, ceilings, observer, QP solver and
multi-stage settings. Its variants' sections (:mod:`fswmpc.recipe.mpc_variants`) derive from it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from fswmpc.recipe.material import MAX_TEMPERATURE_DEGC
from fswmpc.recipe.sections import MAX_HORIZON_PERIODS
from fswmpc.schema import ConfigError, spec

if TYPE_CHECKING:
    from fswmpc.recipe import Recipe

#: ``[controller.mpc] robust``: the nominal MPC, or the multi-stage (scenario tree) one.
ROBUST_CHOICES = ("off", "multistage")
#: ``[controller.mpc] solver``: the QP solver, the default first (``fswmpc.controllers.qp_solver``).
QP_SOLVERS = ("daqp", "osqp")
#: At most 2^5 = 32 scenarios: beyond, the QP no longer fits a 20 Hz step.
MAX_ROBUST_KEYS = 5
#: Largest MPC weight or penalty: the costs are normalised by physical scales (a weight of 1 makes
#: an error of one scale cost a move at the full rate), so 1e6 is six decades of preference; the
#: QP's conditioning is lost well before.
WEIGHT_MAX = 1.0e6


# The multi-stage settings both MPC sections declare (with their own defaults).
def _nominal_weight(default: float):
    return spec(
        default,
        doc="weight of the nominal [model] in the expected cost, relative to one corner (0: no nominal scenario)",
        ge=0,
        le=WEIGHT_MAX,
    )


def _robust_horizon(default: float):
    return spec(
        default,
        unit="s",
        doc="moves starting within this time are shared by every scenario (always at least the first)",
        ge=0,
    )


def _band_T(default: float):
    return spec(
        default, unit="degC", doc="soft band: no scenario's temperature beyond [now, set-point] by more", ge=0, le=100.0
    )


def _weight_F(default: float):
    return spec(default, doc="weight of the force error", ge=0, le=WEIGHT_MAX)


def _weight_move_z(default: float):
    return spec(default, doc="weight of z* moves (per full-rate move)", ge=0, le=WEIGHT_MAX)


def _weight_slack_F(default: float):
    return spec(
        default,
        doc="penalty of a force ceiling (or band) violation of one scale; 0: weight_slack",
        ge=0,
        le=WEIGHT_MAX,
    )


def _obs_heat_level(default: float):
    return spec(
        default,
        unit="rpm/sqrt(s)",
        doc="observer: random walk of the heat-input disturbance level",
        gt=0,
        le=10000.0,
    )


def _obs_heat_slope(default: float):
    return spec(
        default,
        unit="rpm/s/sqrt(s)",
        doc="observer: random walk of the heat-input disturbance slope",
        gt=0,
        le=10000.0,
    )


def _band_stride(default: int):
    return spec(
        default, doc="multi-stage: ceiling and band rows every this many samples of the horizon (and at its end)", ge=1
    )


@dataclass(frozen=True)
class MPCParams:
    """Delay-aware model-predictive controller (see :mod:`fswmpc.controllers.mpc`).

    Every cost term is normalised by a physical scale, so weights are
    dimensionless and comparable: per step of the horizon
    weight_T ((T - T*)/T_scale)^2 + weight_F ((F - F*)/F_scale)^2
    + weight_move_rpm (dw*/(rpm_rate Ts))^2 + weight_move_z (dz*/(z_rate Ts))^2,
    i.e. an error of one scale costs as much as a move at the full rate limit
    when the weights are equal. Moves are counted relative to reference moves:
    those a static inverse of the model makes to follow the previewed
    set-points (spread over ``ref_smoothing_s``) plus the drift the estimated
    disturbance slope asks for. Following the preview and ramps thus costs
    little, and the move weights damp only feedback corrections, which is what
    keeps the loop stable under model mismatch (gains +-30 %, delays +-25 %,
    natural frequency +-30 %).
    Output ceilings are soft (one slack per output in units of its scale,
    quadratic penalty: a linear one would dominate the QP's scaling and slow
    OSQP down tenfold); bounds and rate limits of the commands are hard.

    ``robust = "multistage"`` predicts for several plants of the recipe's
    ``[uncertainty]`` at once (the corners over ``robust_keys``, plus the nominal with
    weight ``robust_nominal_weight``), shares the moves over ``robust_horizon_s`` and
    minimises the expected cost (see :mod:`fswmpc.controllers.mpc`).
    """

    section: ClassVar[str] = "mpc"

    horizon_s: float = spec(
        2.0,
        unit="s",
        doc=f"prediction horizon (must exceed the longer delay; at most {MAX_HORIZON_PERIODS} control periods)",
        gt=0,
        le=10,
    )
    move_blocks: int = spec(
        10,
        doc="distinct moves (blocks of growing length) over the horizon minus the longer delay; 0 = one per period",
        ge=0,
    )
    T_scale_degC: float = spec(
        10.0, unit="degC", doc="temperature error scale (the paper's +-10 degC band); 0.1-100 degC", ge=0.1, le=100.0
    )
    F_scale_N: float = spec(
        250.0, unit="N", doc="force error scale (the force band of the metrics); 1-10000 N", ge=1.0, le=10000.0
    )
    weight_T: float = spec(1.0, doc="weight of the temperature error", ge=0, le=WEIGHT_MAX)
    weight_F: float = _weight_F(1.0)
    weight_move_rpm: float = spec(10.0, doc="weight of spindle speed moves (per full-rate move)", ge=0, le=WEIGHT_MAX)
    weight_move_z: float = _weight_move_z(30.0)
    ref_smoothing_s: float = spec(
        0.5,
        unit="s",
        doc="window over which a set-point step's reference moves are spread",
        ge=0,
        le=5,
    )
    T_ceiling_degC: float = spec(
        570.0,
        unit="degC",
        doc="soft probe temperature ceiling: where 6061 starts to soften, 12 degC below the solidus",
        gt=0,
        le=MAX_TEMPERATURE_DEGC,
    )
    F_ceiling_N: float = spec(6500.0, unit="N", doc="soft ceiling of the axial force", gt=0, le=100000.0)
    weight_slack: float = spec(
        1.0e3, doc="penalty of a ceiling violation of one scale (quadratic)", gt=0, le=WEIGHT_MAX
    )
    weight_slack_F: float = _weight_slack_F(0.0)
    obs_T_std_degC: float = spec(
        0.3,
        unit="degC",
        doc="observer: noise of the revolution-averaged temperature; 0.001-100 degC",
        ge=0.001,
        le=100.0,
    )
    obs_F_std_N: float = spec(
        20.0, unit="N", doc="observer: noise of the revolution-averaged force; 0.01-10000 N", ge=0.01, le=10000.0
    )
    obs_heat_level_rpm: float = _obs_heat_level(2.0)
    obs_heat_slope_rpm: float = _obs_heat_slope(50.0)
    obs_surface_level_mm: float = spec(
        0.001,
        unit="mm/sqrt(s)",
        doc="observer: random walk of the surface (plunge) disturbance level",
        gt=0,
        le=100.0,
    )
    obs_surface_slope_mm: float = spec(
        0.01,
        unit="mm/s/sqrt(s)",
        doc="observer: random walk of the surface disturbance slope",
        gt=0,
        le=100.0,
    )
    solver: str = spec(
        QP_SOLVERS[0],
        doc="QP solver: 'daqp' (dual active set, exact, warm-started from the last active set; the faster "
        "one here, benchmarks/mpc_step_time.py) or 'osqp' (ADMM, to eps_abs/eps_rel; the faster with "
        "robust_weights = 'adaptive' at 16 scenarios, where DAQP refactors its dense matrices each time "
        "the weights move)",
        choices=QP_SOLVERS,
    )
    formulation: str = spec("condensed", doc="QP form given to the solver", choices=("condensed", "sparse"))
    eps_abs: float = spec(1e-5, doc="OSQP absolute tolerance (scaled moves, rate limit = 1)", gt=0, le=1e-2)
    eps_rel: float = spec(1e-5, doc="OSQP relative tolerance", gt=0, le=1e-2)
    max_iter: int = spec(400, doc="solver iteration limit per step (OSQP's or DAQP's)", ge=10, le=100000)
    time_budget_ms: float = spec(
        20.0,
        unit="ms",
        doc="solve-time budget per step; beyond it the step falls back to the integral law",
        gt=0,
        le=1000,
    )
    robust: str = spec(
        "off",
        doc="'multistage': predict for the [uncertainty] corners over robust_keys too (scenario tree)",
        choices=ROBUST_CHOICES,
    )
    robust_keys: tuple[str, ...] = spec(
        ("Kp_T", "K_F", "fn_hz"),
        doc="[model] keys whose [uncertainty] interval ends make the scenarios (2^n corners)",
    )
    robust_nominal_weight: float = _nominal_weight(1.0)
    robust_horizon_s: float = _robust_horizon(0.0)
    robust_band_T_degC: float = _band_T(2.0)
    robust_slack: str = spec(
        "horizon",
        doc="multi-stage: a slack per soft row ('row'), or one per scenario, output and edge over the horizon",
        choices=("row", "horizon"),
    )
    robust_band_stride: int = _band_stride(1)
    robust_band_F_N: float = spec(
        50.0, unit="N", doc="soft band: no scenario's force beyond [now, set-point] by more", ge=0, le=10000.0
    )
    robust_weights: str = spec(
        "fixed",
        doc="multi-stage: 'fixed' expected-cost weights, or 'adaptive' (each scenario's by how well its "
        "filter predicts the measurements)",
        choices=("fixed", "adaptive"),
    )
    robust_adapt_memory_s: float = spec(
        10.0,
        unit="s",
        doc="adaptive weights: how long the scenarios' innovations count (their evidence fades with it)",
        gt=0,
        le=60,
    )
    robust_adapt_temper: float = spec(
        0.1,
        doc="adaptive weights: the innovations' log-likelihood is scaled by this (1: Bayes on the filters' "
        "noise model; less: slower to believe one scenario, since the innovations also carry what no "
        "scenario models)",
        gt=0,
        le=1,
    )
    robust_adapt_prior: float = spec(
        0.1,
        doc="adaptive weights: the share of the fixed weights every scenario keeps whatever the evidence",
        ge=0,
        le=1,
    )

    @property
    def slack_weights(self) -> tuple[float, float]:
        """Penalties of a temperature and of a force ceiling or band violation (``weight_slack_F`` 0:
        ``weight_slack`` for both)."""
        return self.weight_slack, self.weight_slack_F or self.weight_slack

    def check(self, recipe: Recipe, source: str) -> None:
        self._check_robust(recipe, source)
        if self.formulation == "sparse" and self.solver != "osqp":
            raise ConfigError(
                source,
                f"[controller.{self.section}] solver",
                f"{self.solver!r} with formulation = 'sparse': the sparse form (about 900 variables, a "
                "singular Hessian) is for OSQP; give solver = 'osqp' or formulation = 'condensed'",
            )
        Ts = recipe.control_period_s
        longest = max(recipe.model.Td_T, recipe.model.Td_F)
        if self.horizon_s < longest + 10 * Ts:
            raise ConfigError(
                source,
                f"[controller.{self.section}] horizon_s",
                f"{self.horizon_s} s leaves too little beyond the longer delay ({longest} s); "
                f"give at least {longest + 10 * Ts:.2f} s",
            )
        steps = int(round(self.horizon_s / Ts))
        if steps > MAX_HORIZON_PERIODS:
            raise ConfigError(
                source,
                f"[controller.{self.section}] horizon_s",
                f"{self.horizon_s:g} s is {steps} control periods at [cell] control_rate_hz = "
                f"{recipe.cell.control_rate_hz:g}; allowed: at most {MAX_HORIZON_PERIODS} periods "
                f"({MAX_HORIZON_PERIODS * Ts:g} s)",
            )
        if self.move_blocks > steps:
            raise ConfigError(
                source, f"[controller.{self.section}] move_blocks", f"at most the horizon's {steps} periods"
            )
        op = recipe.operating_point
        if self.T_ceiling_degC <= op.T_degC:
            raise ConfigError(
                source,
                f"[controller.{self.section}] T_ceiling_degC",
                f"must lie above the operating point ({op.T_degC} degC)",
            )
        if self.F_ceiling_N <= op.F_N:
            raise ConfigError(
                source,
                f"[controller.{self.section}] F_ceiling_N",
                f"must lie above the operating point ({op.F_N} N)",
            )

    def _check_robust(self, recipe: Recipe, source: str) -> None:
        from fswmpc.recipe.uncertainty import MODEL_KEYS

        where = f"[controller.{self.section}]"
        for i, key in enumerate(self.robust_keys):
            if key not in MODEL_KEYS:
                raise ConfigError(
                    source,
                    f"{where} robust_keys[{i}]",
                    f"{key!r} is not a [model] key; allowed: {', '.join(MODEL_KEYS)}",
                )
        if len(set(self.robust_keys)) != len(self.robust_keys):
            raise ConfigError(source, f"{where} robust_keys", "a key is listed twice")
        if len(self.robust_keys) > MAX_ROBUST_KEYS:
            raise ConfigError(
                source,
                f"{where} robust_keys",
                f"{len(self.robust_keys)} keys make {2 ** len(self.robust_keys)} scenarios; "
                f"allowed: at most {MAX_ROBUST_KEYS} keys ({2**MAX_ROBUST_KEYS} scenarios)",
            )
        if self.robust != "off" and self.formulation != "condensed":
            raise ConfigError(
                source,
                f"{where} formulation",
                f"{self.formulation!r} with robust = {self.robust!r}: the multi-stage MPC is condensed only; "
                "give formulation = 'condensed'",
            )
        if self.robust_weights == "adaptive" and self.robust == "off":
            raise ConfigError(
                source,
                f"{where} robust_weights",
                "'adaptive' weighs the scenarios of the multi-stage MPC; give robust = 'multistage' "
                "or robust_weights = 'fixed'",
            )
        if self.robust_horizon_s > self.horizon_s:
            raise ConfigError(
                source,
                f"{where} robust_horizon_s",
                f"{self.robust_horizon_s:g} s exceeds horizon_s ({self.horizon_s:g} s); allowed: 0 .. horizon_s",
            )
