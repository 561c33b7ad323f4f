"""The identification result, its JSON, and the recipe it writes ([model] and [uncertainty])."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fswmpc.identification.conditioning import ConditionedLog
from fswmpc.identification.params import PARAM_NAMES
from fswmpc.identification.segments import Segment
from fswmpc.identification.timing import CellTiming
from fswmpc.logformat import WeldLog
from fswmpc.recipe import ModelParams, Recipe

CI_METHOD = (
    "per parameter the wider of: segment-clustered sandwich A^-1 (sum_s g_s g_s^T) A^-1 (Student-t on the "
    "segments stepping its input) and linearised s^2 (J^T J)^-1 inflated by (1+rho)/(1-rho); 95% "
    "(model.<key>.ci_method names the one used)"
)


@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted [model] parameter with its 95 % interval and the method that gave it."""

    name: str
    value: float
    ci95: tuple[float, float]
    stderr: float
    unit: str
    prior: float
    ci_method: str = ""

    def as_dict(self) -> dict:
        return {
            "value": self.value,
            "ci95": list(self.ci95),
            "stderr": self.stderr,
            "unit": self.unit,
            "ci_method": self.ci_method,
        }


@dataclass(frozen=True)
class OutputFit:
    """Fit quality of one output over the segments.

    nrmse = ||y - y_model|| / ||y - mean_segment(y)|| (0 perfect, 1 no better
    than each segment's mean); ``residual_rms`` in the output's unit.
    """

    column: str
    nrmse: float
    residual_rms: float
    noise_std: float
    samples: int

    def as_dict(self) -> dict:
        return {
            "nrmse": self.nrmse,
            "fit_percent": 100.0 * (1.0 - self.nrmse),
            "residual_rms": self.residual_rms,
            "noise_std": self.noise_std,
            "samples": self.samples,
        }


@dataclass(frozen=True, eq=False)
class Identification:
    """The fitted model, its uncertainty and how well it explains the logs."""

    model: ModelParams
    prior: ModelParams
    estimates: dict[str, ParameterEstimate]
    outputs: dict[str, OutputFit]
    segments: tuple[Segment, ...]
    conditioned: tuple[ConditionedLog, ...]
    timing: tuple[CellTiming, ...]
    robot_phase: tuple[int, ...]  # rows the robot applies: index % hold == phase
    channel: str
    residual_autocorr: float
    iterations: int
    warnings: tuple[str, ...]
    predictions: tuple[tuple[np.ndarray, np.ndarray], ...] = field(repr=False)
    start_index: tuple[int, ...] = field(repr=False, default=())

    @property
    def logs(self) -> tuple[WeldLog, ...]:
        """The rows fitted, one log per input log (conditioned where fswmpc averaged)."""
        return tuple(c.log for c in self.conditioned)

    def to_json(self) -> dict:
        return {
            "model": {name: self.estimates[name].as_dict() for name in PARAM_NAMES},
            "fit": {
                "outputs": {k: v.as_dict() for k, v in self.outputs.items()},
                "nrmse": {k: v.nrmse for k, v in self.outputs.items()},
                "logs": [log.source for log in self.logs],
                "segments": [s.as_dict() for s in self.segments],
                "temperature": self.channel,
                "timing": [t.as_dict() for t in self.timing],
                "robot_hold": [t.hold for t in self.timing],
                "robot_phase": list(self.robot_phase),
                "io_delay_s": [t.io_delay_s for t in self.timing],
                "conditioning": [c.as_dict() for c in self.conditioned],
                "skipped": [c.skipped for c in self.conditioned],
                "residual_autocorr": self.residual_autocorr,
                "ci_method": CI_METHOD,
                "iterations": self.iterations,
                "warnings": list(self.warnings),
            },
        }

    def model_table(self, digits: int = 5) -> dict[str, float]:
        """The fitted values as a recipe [model] table, ``digits`` significant digits."""
        return {name: _round(getattr(self.model, name), digits) for name in PARAM_NAMES}

    def uncertainty_table(self, digits: int = 5) -> dict[str, dict]:
        """The fitted intervals as a recipe [uncertainty] table (normal: the central 95 %).

        Each interval is widened to contain the rounded [model] value and cut at
        the key's own bounds (a time constant below 0 is no plant).
        """
        from fswmpc.recipe.uncertainty import field_bounds

        model = self.model_table(digits)
        out = {}
        for name in PARAM_NAMES:
            e = self.estimates[name]
            lo_b, hi_b = field_bounds(name)
            lo, hi = _round(e.ci95[0], digits), _round(e.ci95[1], digits)
            if lo_b is not None:
                lo = max(lo, lo_b)
            if hi_b is not None:
                hi = min(hi, hi_b)
            lo, hi = min(lo, model[name]), max(hi, model[name])
            out[name] = {
                "interval": [lo, hi],
                "dist": "normal",
                "source": f"identified: {e.ci_method}",
            }
        return out


def _round(x: float, digits: int) -> float:
    return float(f"{x:.{digits}g}")


def fitted_recipe_table(result: Identification, base: Recipe, digits: int = 5) -> dict:
    """The base recipe's tables with [model] and [uncertainty] from the fit (validated)."""
    from fswmpc.recipe import recipe_from_dict

    table = {k: v for k, v in base.raw.items() if k not in ("model", "uncertainty")}
    out = {"model": result.model_table(digits), "uncertainty": result.uncertainty_table(digits), **table}
    recipe_from_dict(out, "<fitted recipe>")
    return out
