"""Analytical redundancy: the shared model checks that each sensor and the robot tell the truth.

A sensor can lie plausibly: a thermocouple stuck near its set-point with its
noise still on it, a dynamometer whose reading drifts, a robot that
acknowledges every command and applies none. Range, jump and frozen checks
(rules P01-P07) pass all three. What gives them away is that the measured
output stops doing what the process must do with the commands actually
applied. The supervisor therefore runs the recipe's ``[model]`` (Table 1,
delays included, :func:`fswmpc.models.discrete.discretize`) from the robot's
*applied* commands, from the instant the loops close, and watches the
residual ``r = y_measured - y_model`` of the probe temperature and the force.
The two blocks run apart, each with the other output as measured for its
coupling input, so a disturbance of one loop is no residual of the other.

Model mismatch and disturbances make ``r`` wander; a healthy plant bounds how
fast. Over a window of ``W = residual_window_s`` the residual's change is
compared with the largest change a healthy plant can give::

    |r(t) - r(t - W)|  <=  g R_W + 2 R_d + A

* ``R_W`` -- the model output's range over the window (and ``d`` before it):
  a plant whose gain is off by up to ``g`` moves that much more or less;
* ``R_d`` -- the model output's largest change within ``d``: a plant whose
  delay is off by up to ``d`` is that far ahead of or behind the model;
* ``A`` -- the allowance for noise and disturbances: what a backing plate, a
  ramp or a corner can do in ``W``, given as process inputs (``residual_heat_rpm``,
  ``residual_surface_mm``) and turned into degC and N by the recipe's gains, so a
  stiffer or hotter process gets its own allowance.

``g`` and ``d`` are the recipe's ``[uncertainty]`` half-widths of the loop's
gain and delay, and at least ``residual_gain_tol`` and ``residual_delay_tol``
(the robustness study's corner plants: Kp_T +-50 %, K_F +-40 %, delays
+-25 %), so a mismatched but healthy plant never trips. A stuck or drifting
sensor breaks the bound because its reading does not move while the model's
prediction (and the true process) does, or moves while nothing was
commanded. Two model-free checks complete it: the probe and the shoulder
thermocouple sit in one tool, so their difference changes slowly
(``shoulder_follow_degC`` per window), and the robot's reported applied
command must be one the host sent within the command path's lag
(rule R06).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from fswmpc.models.discrete import ModelRun, discretize
from fswmpc.models.simulated_cell import softening_factor
from fswmpc.recipe import Recipe

#: The applied values the robot reports carry 1 decimal of rpm and 3 of mm, and the host's
#: commands are rounded the same way: an applied value within this of a sent one is that one.
APPLIED_TOL_RPM = 0.2
APPLIED_TOL_MM = 0.002


@dataclass(frozen=True)
class ResidualBounds:
    """The healthy plant's envelope the residual test allows (see the module docstring)."""

    gain_T: float  # relative
    gain_F: float
    delay_T_s: float
    delay_F_s: float
    allow_T_degC: float
    allow_F_N: float
    flat_T_degC: float
    flat_F_N: float
    stuck_T_degC: float
    stuck_F_N: float
    window_s: float
    hold_s: float  # a violation must last this long to count
    shoulder_degC: float
    applied_lag_s: float  # the robot applies what the host sent at most this long ago

    @classmethod
    def from_recipe(cls, recipe: Recipe) -> ResidualBounds:
        p = recipe.supervisor
        m = recipe.model

        def rel(key: str) -> float:
            u = recipe.uncertainty
            if u is None:
                return 0.0
            lo, hi = u[key].support
            nominal = getattr(m, key)
            return max(abs(hi - nominal), abs(nominal - lo)) / abs(nominal) if nominal else 0.0

        gain_T = max(p.residual_gain_tol, rel("Kp_T"))
        gain_F = max(p.residual_gain_tol, rel("K_F"))
        # the disturbance allowances are given as process inputs (heat as rpm, surface as mm); the most
        # responsive plant the tolerances allow turns them into degC and N
        allow_T = p.residual_heat_rpm * m.Kp_T * (1.0 + gain_T)
        allow_F = p.residual_surface_mm * m.K_F * (1.0 + gain_F)
        delay_T = max(p.residual_delay_tol, rel("Td_T")) * m.Td_T
        delay_F = max(p.residual_delay_tol, rel("Td_F")) * m.Td_F
        c = recipe.cell
        # link out, the robot's tick, one control period of reporting, the ACK back, and slack for a late read
        lag = 2 * c.link_latency_s + 1.0 / c.robot_rate_hz + 2.0 * recipe.control_period_s + 0.25
        return cls(
            gain_T,
            gain_F,
            delay_T,
            delay_F,
            allow_T,
            allow_F,
            p.flat_T_degC,
            p.flat_F_N,
            p.stuck_T_degC,
            p.stuck_F_N,
            p.residual_window_s,
            p.residual_hold_s,
            p.shoulder_follow_degC,
            lag,
        )


class _Window:
    """The last ``n`` samples of one output: measured (NaN when unusable) and the model's."""

    def __init__(self, n: int):
        self.meas: collections.deque[float] = collections.deque(maxlen=n)
        self.model: collections.deque[float] = collections.deque(maxlen=n)

    def push(self, y_meas: float, y_model: float) -> None:
        self.meas.append(y_meas)
        self.model.append(y_model)

    def full(self) -> bool:
        return len(self.meas) == self.meas.maxlen


@dataclass(frozen=True)
class ResidualCheck:
    """One output's two tests this period (an excess > 0 is a violation)."""

    change: float  # |r(t) - r(t - W)|
    bound: float  # g R_W + 2 R_d + A
    moved: float  # (1 - g) R_W - 2 R_d: the least a healthy plant's output moves in the window
    flat: float  # the measured output's range over the window

    @property
    def excess(self) -> float:
        return self.change - self.bound

    def stuck(self, band: float, least: float) -> bool:
        """The reading stayed within its noise ``band`` while a healthy plant moved at least ``least``."""
        return self.flat <= band and self.moved >= least


class AnalyticalRedundancy:
    """Runs the model from the applied commands and tests each period's residuals.

    :meth:`start` at the first period (the model's origin is the state then),
    :meth:`update` every period the sensors were usable or not (the model
    advances either way; an unusable period's measurement is left out).
    """

    def __init__(self, recipe: Recipe):
        self.recipe = recipe
        self.Ts = recipe.control_period_s
        self.bounds = ResidualBounds.from_recipe(recipe)
        # the two blocks apart: each output's coupling input is the other output as measured (Kp_W F into
        # the temperature, Kp_Z T into the force), so a disturbance of one loop, seen by its own sensor,
        # is no residual of the other
        m = recipe.model
        self._Kp_W, self._Kp_Z = m.Kp_W, m.Kp_Z
        dm = discretize(m.replace(Kp_W=0.0, Kp_Z=0.0), self.Ts)
        self.model = ModelRun(dm)
        b = self.bounds
        self._nW = max(2, int(round(b.window_s / self.Ts)))
        self._nd = (max(1, int(math.ceil(b.delay_T_s / self.Ts))), max(1, int(math.ceil(b.delay_F_s / self.Ts))))
        self._nlag = max(2, int(math.ceil(b.applied_lag_s / self.Ts)) + 1)
        self.started = False

    # ------------------------------------------------------------------ life cycle
    def start(self, t: float, rpm_applied: float, z_applied: float, T: float, T_shoulder: float, F: float) -> None:
        self.model.reset()
        self.u0 = np.array([rpm_applied, z_applied], float)
        self.y0 = np.array([T, F], float)
        self.t_last = t
        self._n = self._nW + max(self._nd) + 1  # window plus delay slack
        self.win = (_Window(self._n), _Window(self._n))
        self.diff: collections.deque[float] = collections.deque(maxlen=self._nW + 1)  # probe - shoulder
        self.sent: collections.deque[tuple[float, float]] = collections.deque(maxlen=self._nlag)
        self._since = {"T": None, "F": None, "shoulder": None, "applied": None}
        self._u = np.zeros(2)
        self._coupling = (0.0, 0.0)  # Kp_W dF, Kp_Z dT from the last usable measurement
        self.last: dict[str, ResidualCheck] = {}
        self.started = all(math.isfinite(v) for v in (rpm_applied, z_applied, T, F))
        c = self.recipe.material
        self._soft0 = (
            float(softening_factor(T, c.soften_onset_degC, c.solidus_degC, c.soften_depth)) if self.started else 1.0
        )

    def _advance(self, t: float) -> None:
        """Advance the model to ``t`` with the input held since the last period (skipped periods too)."""
        steps = max(1, int(round((t - self.t_last) / self.Ts)))
        for _ in range(min(steps, self._n)):
            self.model.advance(self._u)
        self.t_last = t

    # ------------------------------------------------------------------ every period
    def update(
        self,
        t: float,
        rpm_applied: float,
        z_applied: float,
        T: float,
        T_shoulder: float,
        F: float,
        usable: bool,
        rpm_sent: float,
        z_sent: float,
        acked: bool,
    ) -> list[tuple[str, str]]:
        """This period's violations as ``(rule code, text)``, each after lasting ``hold_s``.

        ``rpm_sent`` / ``z_sent``: the command sent last period (what the robot should
        apply next); ``acked``: the robot acknowledged commands and reported no problem.
        """
        if not self.started:
            return []
        self._advance(t)
        y = self.model.output() + self.y0
        if math.isfinite(T):  # the material softens past the onset: the force the model expects falls with it
            c = self.recipe.material
            y[1] *= float(softening_factor(T, c.soften_onset_degC, c.solidus_degC, c.soften_depth)) / self._soft0
        if usable and math.isfinite(T) and math.isfinite(F):
            self._coupling = (self._Kp_W * (F - self.y0[1]), self._Kp_Z * (T - self.y0[0]))
        if math.isfinite(rpm_applied) and math.isfinite(z_applied):
            self._u[0] = rpm_applied - self.u0[0] + self._coupling[0]
            self._u[1] = z_applied - self.u0[1] + self._coupling[1]
        out: list[tuple[str, str]] = []
        names = (("T", "P08", "probe temperature", "degC", T), ("F", "P10", "axial force", "N", F))
        for i, (key, code, what, unit, value) in enumerate(names):
            ok = usable and math.isfinite(value)
            self.win[i].push(value if ok else math.nan, float(y[i]))
            check = self._test(i)
            if check is not None:
                self.last[key] = check
            b = self.bounds
            band, least = (b.flat_T_degC, b.stuck_T_degC) if i == 0 else (b.flat_F_N, b.stuck_F_N)
            drifts = check is not None and check.excess > 0
            stuck = check is not None and check.stuck(band, least)
            if self._lasting(key, t, drifts or stuck):
                W = f"{self.bounds.window_s:g} s"
                if stuck:
                    why = (
                        f"it moved {check.flat:.1f} {unit} in {W} while the applied commands move a healthy "
                        f"plant at least {check.moved:.1f} {unit} (stuck?)"
                    )
                else:
                    why = f"its residual moved {check.change:.1f} {unit} in {W}, a healthy plant's {check.bound:.1f}"
                out.append((code, f"{what} does not follow the model of the applied commands: {why}"))
        shoulder = self._shoulder(usable, T, T_shoulder)
        if self._lasting("shoulder", t, shoulder is not None):
            out.append(
                (
                    "P09",
                    f"probe and shoulder thermocouples disagree: their difference moved {shoulder:.1f} degC in "
                    f"{self.bounds.window_s:g} s (at most {self.bounds.shoulder_degC:g})",
                )
            )
        if math.isfinite(rpm_sent) and math.isfinite(z_sent):
            self.sent.append((rpm_sent, z_sent))
        stalled = self._not_applying(rpm_applied, z_applied, acked)
        if self._lasting("applied", t, stalled is not None):
            out.append(("R06", f"the robot acknowledges commands but does not apply them ({stalled})"))
        return out

    def _lasting(self, key: str, t: float, violated: bool) -> bool:
        if not violated:
            self._since[key] = None
            return False
        if self._since[key] is None:
            self._since[key] = t
        return t - self._since[key] >= self.bounds.hold_s - 1e-9

    def _test(self, i: int) -> ResidualCheck | None:
        w = self.win[i]
        if not w.full():
            return None
        meas, model = w.meas, w.model
        y_now, y_then = meas[-1], meas[-1 - self._nW]
        if not (math.isfinite(y_now) and math.isfinite(y_then)):
            return None
        change = abs((y_now - y_then) - (model[-1] - model[-1 - self._nW]))
        b = self.bounds
        gain, allow = (b.gain_T, b.allow_T_degC) if i == 0 else (b.gain_F, b.allow_F_N)
        m = np.fromiter(model, float)
        R_W = float(m.max() - m.min())
        nd = self._nd[i]
        R_d = float(np.max(np.abs(m[nd:] - m[:-nd])))
        recent = np.fromiter(meas, float)[-1 - self._nW :]
        flat = float(np.nanmax(recent) - np.nanmin(recent)) if np.isfinite(recent).any() else math.inf
        return ResidualCheck(change, gain * R_W + 2.0 * R_d + allow, (1.0 - gain) * R_W - 2.0 * R_d, flat)

    def _shoulder(self, usable: bool, T: float, T_shoulder: float) -> float | None:
        d = T - T_shoulder if usable else math.nan
        self.diff.append(d)
        if len(self.diff) < self.diff.maxlen or not (math.isfinite(d) and math.isfinite(self.diff[0])):
            return None
        moved = abs(d - self.diff[0])
        return moved if moved > self.bounds.shoulder_degC else None

    def _not_applying(self, rpm_applied: float, z_applied: float, acked: bool) -> str | None:
        """Why the applied command is none the host sent within the command path's lag (None: it is one)."""
        if not acked or len(self.sent) < self.sent.maxlen:
            return None
        if not (math.isfinite(rpm_applied) and math.isfinite(z_applied)):
            return None
        rpm, z = self.sent[-1]
        p = self.recipe.supervisor
        if abs(z - z_applied) > p.z_follow_mm or abs(rpm - rpm_applied) > p.rpm_follow:
            return None  # a following error of its own size: rule R05
        for rpm_i, z_i in self.sent:
            if abs(rpm_i - rpm_applied) <= APPLIED_TOL_RPM and abs(z_i - z_applied) <= APPLIED_TOL_MM:
                return None
        return (
            f"applies {rpm_applied:.1f} rpm / {z_applied:.3f} mm, none of the commands sent in the last "
            f"{self.bounds.applied_lag_s:.2f} s (the last {rpm:.1f} rpm / {z:.3f} mm)"
        )
