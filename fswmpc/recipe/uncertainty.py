"""The ``[uncertainty]`` section of a recipe: how far the real plant may lie from ``[model]``.

The controllers trust ``[model]``; robustness sweeps, tuning with ``--robust``,
controller selection and the multi-stage MPC draw plants from this section. It is
written by hand, or by ``fswmpc identify --out`` from the fitted intervals.

One entry per ``[model]`` key, an inline table with exactly one of

- ``rel = 0.2``: +-20 % of the ``[model]`` value;
- ``abs = 0.05``: +-0.05 in the key's unit;
- ``interval = [lo, hi]``: absolute bounds, with ``lo <= [model] value <= hi``;

and optionally ``dist`` (``"uniform"``, the default: every value of the interval
equally likely; or ``"normal"``: the interval is the central 95 % of a normal
distribution, sigma = half-width / 1.96, draws truncated at +-3 sigma and at the
key's own bounds) and ``source`` (free text: where the spread comes from).

Keys the section does not list keep :data:`DEFAULT_SPREADS`, so a recipe without
the section gets them all. Why these defaults (a recipe whose model was not
identified on the cell that welds with it):

- gains ``Kp_T``, ``K_F``, ``Kp_W`` +-20 %: Table 1's gains were fitted on one robot,
  one alloy and one tool; another plate thickness or robot pose moves them that much;
- ``fn_hz`` +-15 %: the paper observed the resonance between 0.6 and 0.8 Hz (0.7 Hz +-14 %);
- ``zeta``, ``tau_T``, ``tau_z`` +-30 %: weakly identified from step responses;
- delays ``Td_T``, ``Td_F`` +-15 %: a whole-cell delay is measured to about a robot
  update tick (0.05-0.1 s of 0.3-0.4 s);
- ``Kp_Z`` +-0 (absolute): Table 1 sets the coupling to 0 and the paper gives no spread.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fswmpc.recipe.sections import ModelParams
from fswmpc.schema import ConfigError, brief, check_bounds, key_name

MODEL_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(ModelParams))
DISTRIBUTIONS = ("uniform", "normal")
#: Normal draws are truncated at this many standard deviations (and the key's bounds).
NORMAL_TRUNCATION_SIGMA = 3.0
#: Half-width of a 95 % interval in standard deviations.
Z_95 = 1.959963984540054

#: Spreads for every [model] key a recipe's [uncertainty] does not list (why: module docstring).
DEFAULT_SPREADS: dict[str, dict[str, Any]] = {
    "Kp_T": {"rel": 0.2},
    "tau_T": {"rel": 0.3},
    "Td_T": {"rel": 0.15},
    "Kp_W": {"rel": 0.2},
    "Kp_Z": {"abs": 0.0},
    "K_F": {"rel": 0.2},
    "tau_z": {"rel": 0.3},
    "zeta": {"rel": 0.3},
    "fn_hz": {"rel": 0.15},
    "Td_F": {"rel": 0.15},
}


@dataclass(frozen=True)
class Spread:
    """One model parameter's range: absolute bounds ``lo..hi`` and a distribution over them."""

    key: str
    nominal: float
    lo: float
    hi: float
    dist: str = "uniform"
    source: str = ""
    #: the entry as written (``rel``/``abs``/``interval`` and its value), for writing it back
    form: tuple[str, Any] = ("abs", 0.0)

    @property
    def fixed(self) -> bool:
        return self.hi <= self.lo

    @property
    def sigma(self) -> float:
        """Standard deviation of a ``normal`` spread (the interval is its central 95 %)."""
        return 0.5 * (self.hi - self.lo) / Z_95

    def draw(self, rng: np.random.Generator) -> float:
        """One value. ``rng`` is always advanced by one draw, fixed or not (streams stay aligned)."""
        u = rng.random()
        if self.fixed:
            return self.nominal
        if self.dist == "uniform":
            return self.lo + u * (self.hi - self.lo)
        centre = 0.5 * (self.lo + self.hi)
        a, b = self._normal_support()
        # inverse CDF of the normal truncated to [a, b]: one uniform per draw, exact truncation
        from scipy.stats import norm

        pa, pb = norm.cdf((a - centre) / self.sigma), norm.cdf((b - centre) / self.sigma)
        return float(centre + self.sigma * norm.ppf(pa + u * (pb - pa)))

    def _normal_support(self) -> tuple[float, float]:
        centre = 0.5 * (self.lo + self.hi)
        a = centre - NORMAL_TRUNCATION_SIGMA * self.sigma
        b = centre + NORMAL_TRUNCATION_SIGMA * self.sigma
        lo_bound, hi_bound = field_bounds(self.key)
        eps = 1e-9 * max(1.0, abs(centre))
        if lo_bound is not None:
            a = max(a, lo_bound + eps)
        if hi_bound is not None:
            b = min(b, hi_bound - eps)
        return a, b

    @property
    def support(self) -> tuple[float, float]:
        """The values a draw can take."""
        if self.fixed or self.dist == "uniform":
            return self.lo, self.hi
        return self._normal_support()

    def table(self) -> dict[str, Any]:
        """The entry as a TOML inline table (what the recipe said, or the resolved interval)."""
        out: dict[str, Any] = {self.form[0]: self.form[1]}
        if self.dist != "uniform":
            out["dist"] = self.dist
        if self.source:
            out["source"] = self.source
        return out


@dataclass(frozen=True)
class Uncertainty:
    """Every [model] key's :class:`Spread` (the recipe's, or the defaults)."""

    spreads: Mapping[str, Spread]
    #: keys the recipe's [uncertainty] listed (the others are defaults)
    given: tuple[str, ...] = ()

    def __getitem__(self, key: str) -> Spread:
        return self.spreads[key]

    def __iter__(self) -> Iterator[Spread]:
        return iter(self.spreads.values())

    @property
    def uncertain_keys(self) -> tuple[str, ...]:
        return tuple(k for k, s in self.spreads.items() if not s.fixed)

    def draw(self, rng: np.random.Generator) -> ModelParams:
        """One plant: every key drawn independently, in the order of [model]'s fields."""
        values = {key: self.spreads[key].draw(rng) for key in MODEL_KEYS}
        return ModelParams(**values)

    def draws(self, n: int, seed: int) -> list[ModelParams]:
        """``n`` plants; draw ``i`` depends only on ``(seed, i)``, so a sweep split over any
        number of workers, or cut short, sees the same plants."""
        return [self.draw_at(i, seed) for i in range(n)]

    def draw_at(self, index: int, seed: int) -> ModelParams:
        """Plant number ``index`` of the stream ``seed`` (see :meth:`draws`)."""
        return self.draw(np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(index,))))

    def corners(self, keys: tuple[str, ...] | None = None) -> list[ModelParams]:
        """Every combination of the ends of the intervals of ``keys`` (default: all uncertain keys),
        the other keys nominal."""
        keys = self.uncertain_keys if keys is None else keys
        nominal = {k: s.nominal for k, s in self.spreads.items()}
        out = []
        for mask in range(2 ** len(keys)):
            values = dict(nominal)
            for bit, key in enumerate(keys):
                lo, hi = self.spreads[key].support
                values[key] = hi if mask >> bit & 1 else lo
            out.append(ModelParams(**values))
        return out

    def table(self) -> dict[str, dict[str, Any]]:
        """The section as a TOML table: every key (the defaults written out)."""
        return {key: self.spreads[key].table() for key in MODEL_KEYS}


def field_bounds(key: str) -> tuple[float | None, float | None]:
    meta = next(f.metadata for f in dataclasses.fields(ModelParams) if f.name == key)
    lo = meta.get("gt") if meta.get("gt") is not None else meta.get("ge")
    hi = meta.get("lt") if meta.get("lt") is not None else meta.get("le")
    return lo, hi


def _number(value: Any, source: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(source, where, f"expected a finite number, got {brief(value)}")
    return float(value)


def _spread(key: str, entry: Any, nominal: float, source: str) -> Spread:
    where = f"[uncertainty] {key}"
    forms = ("rel", "abs", "interval")
    example = f"e.g. {key} = {{ rel = 0.2 }}, {{ abs = 0.05 }} or {{ interval = [lo, hi] }}"
    if not isinstance(entry, Mapping):
        raise ConfigError(source, where, f"expected an inline table, got {brief(entry)}; {example}")
    unknown = sorted(set(entry) - {*forms, "dist", "source"})
    if unknown:
        raise ConfigError(
            source, f"{where}.{key_name(unknown[0])}", "unknown key; allowed: rel, abs, interval, dist, source"
        )
    given = [f for f in forms if f in entry]
    if len(given) != 1:
        problem = "no spread given" if not given else f"give only one of {', '.join(given)}"
        raise ConfigError(source, where, f"{problem}; exactly one of rel, abs or interval ({example})")
    form = given[0]
    if form == "interval":
        value = entry["interval"]
        if not isinstance(value, list) or len(value) != 2:
            raise ConfigError(source, f"{where}.interval", f"expected [lo, hi], got {brief(value)}")
        lo = _number(value[0], source, f"{where}.interval[0]")
        hi = _number(value[1], source, f"{where}.interval[1]")
        if not lo <= nominal <= hi:
            raise ConfigError(
                source,
                f"{where}.interval",
                f"[{lo:g}, {hi:g}] does not contain the [model] value {nominal:g}; allowed: lo <= {nominal:g} <= hi",
            )
        form_value: Any = [lo, hi]
    else:
        half = _number(entry[form], source, f"{where}.{form}")
        if half < 0:
            raise ConfigError(source, f"{where}.{form}", f"{half:g} is negative; a spread is >= 0")
        width = half * abs(nominal) if form == "rel" else half
        lo, hi = nominal - width, nominal + width
        form_value = half
    dist = entry.get("dist", "uniform")
    if dist not in DISTRIBUTIONS:
        raise ConfigError(source, f"{where}.dist", f"{brief(dist)} is not allowed; allowed: 'uniform', 'normal'")
    text = entry.get("source", "")
    if not isinstance(text, str):
        raise ConfigError(source, f"{where}.source", f"expected a string, got {brief(text)}")
    spread = Spread(key, nominal, lo, hi, dist, text, (form, form_value))
    meta = next(f.metadata for f in dataclasses.fields(ModelParams) if f.name == key)
    for end, value in (("lower", spread.support[0]), ("upper", spread.support[1])):
        try:
            check_bounds(value, meta, source, where)
        except ConfigError as exc:
            raise ConfigError(
                source,
                where,
                f"the {end} end of the spread, {value:g}, is outside what [model] {key} allows: {exc.problem}; "
                "give a narrower spread",
            ) from None
    return spread


def uncertainty_from_table(table: Any, model: ModelParams, source: str) -> Uncertainty:
    """Validate an ``[uncertainty]`` table against ``model`` (the recipe's ``[model]``)."""
    if table is None:
        table = {}
    if not isinstance(table, Mapping):
        raise ConfigError(source, "[uncertainty]", f"expected a table of [model] keys, got {brief(table)}")
    for key in table:
        if key not in MODEL_KEYS:
            raise ConfigError(
                source,
                f"[uncertainty] {key_name(key)}",
                f"unknown key; [uncertainty] takes [model] keys: {', '.join(MODEL_KEYS)}",
            )
    spreads = {}
    for key in MODEL_KEYS:
        entry = table.get(key, DEFAULT_SPREADS[key])
        spreads[key] = _spread(key, entry, getattr(model, key), source)
    return Uncertainty(spreads, tuple(k for k in MODEL_KEYS if k in table))
