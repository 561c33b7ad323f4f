"""What the linear and the nonlinear MPC share around their optimisers: set-point previews, the
commands' origin and limits, open-loop programs, the paper's law as the safe answer.

Why one place: both controllers predict from deviations around the values at start, over the same
horizon, with the same previews of the set-point schedules and the same rate-limited programs for
an open loop; both answer a failed or late solve with the paper's integral law, kept aligned with
the applied commands so that the switch is bumpless. Only the optimisers differ
(:mod:`fswmpc.controllers.mpc.controller`, :mod:`fswmpc.controllers.nmpc.controller`).
"""

from __future__ import annotations

import numpy as np

from fswmpc.controllers.base import Controller
from fswmpc.controllers.integral import DecoupledIntegral
from fswmpc.limits import LimitFlags, bounded, toward
from fswmpc.measurement import Measurement
from fswmpc.recipe import MPCParams, Recipe
from fswmpc.signals import Profile


class Preview:
    """A profile sampled on the control grid, evaluated in chunks (no per-step Profile calls)."""

    CHUNK = 400

    def __init__(
        self,
        profile: Profile,
        t0: float,
        Ts: float,
        length: int,
        offset: float = 0.0,
        ceiling: float = np.inf,
    ):
        self.profile = profile
        self.t0 = t0
        self.Ts = Ts
        self.length = length
        self.offset = offset
        self.ceiling = ceiling
        self.base = 0
        self.values = np.empty(0)
        self._fill(0)

    def _fill(self, k: int) -> None:
        self.base = k
        t = self.t0 + self.Ts * np.arange(k, k + self.CHUNK + self.length)
        self.values = np.minimum(self.profile(t), self.ceiling) - self.offset

    def window(self, k: int) -> np.ndarray:
        """Values at grid indices k .. k+length-1."""
        i = k - self.base
        if i < 0 or i + self.length > len(self.values):
            self._fill(k)
            i = 0
        return self.values[i : i + self.length]


class RampedPreview(Preview):
    """A set-point preview whose changes are rate limited both ways in time and averaged (zero phase):
    a step of A becomes a centred ramp of 2 A / ``rate`` per sample, a change slower than the rate
    (fig26's sinusoid) passes unchanged. The force the optimiser tracks then rises no faster than a
    plant off the model (stiffer, slower) follows without overshoot. ``rate`` 0: the plain preview."""

    PAD = 100  # samples of the profile before and after a chunk, so a ramp across its edge is whole

    def __init__(self, *args, rate: float = 0.0, **kw):
        self.rate = rate  # per sample; 0: no ramp
        super().__init__(*args, **kw)

    def _fill(self, k: int) -> None:
        if self.rate <= 0.0:
            super()._fill(k)
            return
        pad, d = self.PAD, self.rate
        t = self.t0 + self.Ts * np.arange(k - pad, k + self.CHUNK + self.length + pad)
        raw = (np.minimum(self.profile(t), self.ceiling) - self.offset).tolist()  # floats: a fast loop
        fwd, bwd = raw[:], raw[:]
        for i in range(1, len(raw)):
            fwd[i] = min(max(raw[i], fwd[i - 1] - d), fwd[i - 1] + d)
        for i in range(len(raw) - 2, -1, -1):
            bwd[i] = min(max(raw[i], bwd[i + 1] - d), bwd[i + 1] + d)
        self.base = k
        self.values = 0.5 * (np.array(fwd) + np.array(bwd))[pad:-pad]


class PredictiveController(Controller):
    """The part of :class:`~fswmpc.controllers.mpc.MPCController` and
    :class:`~fswmpc.controllers.nmpc.NMPCController` outside their optimisers (module docstring).

    Deviations: ``u0`` (rpm, mm) and ``y0`` (degC in the regulated channel, N) are the commands and
    outputs at start; ``lo_dev``/``hi_dev`` the command bounds and ``step_max`` the per-period rate
    limits in those deviations.
    """

    def __init__(self, recipe: Recipe, params: MPCParams):
        super().__init__(recipe)
        self.params = params
        self.Ny = int(round(params.horizon_s / self.Ts))
        self.fallback_law = DecoupledIntegral(recipe.controller("integral"), self.Ts)
        self.closed = (True, True)
        self.u0 = np.zeros(2)
        self.y0 = np.zeros(2)
        self._traj = (np.zeros(0), np.zeros(0))
        self._k = 0
        self.t0 = 0.0

    def _start_previews(self, t_s: float, meas: Measurement, F_ramp_per_sample: float = 0.0) -> float:
        """Origins, bounds, rate limits and the set-point previews for the outputs y(k+1 .. k+Ny),
        never above the ceilings (the optimiser should not aim where the slack must pay). Returns
        the temperature ceiling in the regulated channel: the ceiling is a probe temperature, the
        loop may regulate the shoulder (``Plan.feedback``), which moves with the probe at its offset."""
        plan, prm, L = self.plan, self.params, self.recipe.limits
        Ts, Ny = self.Ts, self.Ny
        self.u0[:] = self.own_last  # origin of the model's input (commands less feedforward)
        self.y0[:] = (plan.temperature(meas), meas.F_N)
        self.t0, self._k = t_s, 0
        self.fallback_law.start(*self.own_last)
        self.closed = (plan.temperature_loop, plan.force_loop)
        self.lo_dev = np.array([L.rpm_min, L.z_min_mm]) - self.u0
        self.hi_dev = np.array([L.rpm_max, L.z_max_mm]) - self.u0
        self.step_max = np.array([L.rpm_rate, L.z_rate]) * Ts
        T_ceiling = prm.T_ceiling_degC + self.y0[0] - meas.T_probe_degC
        self.ref = (
            Preview(plan.T_ref, t_s + Ts, Ts, Ny, self.y0[0], T_ceiling),
            RampedPreview(plan.F_ref, t_s + Ts, Ts, Ny, self.y0[1], prm.F_ceiling_N, rate=F_ramp_per_sample),
        )
        return T_ceiling

    def _start_programs(self, t_s: float, Nu: int) -> None:
        """The open loops' programs for u(k .. k+Nu-1), as deviations (``Nu`` 1: no loop is closed)."""
        plan = self.plan
        self.prog = tuple(
            Preview(pr, t_s, self.Ts, Nu, u0)
            for pr, u0 in zip((plan.rpm_program, plan.z_program), self.u0, strict=True)
        )
        self._traj = (np.zeros(Nu), np.zeros(Nu))

    def _program(self, ch: int, u_prev: float) -> np.ndarray:
        """An open loop's commands over the move horizon: its program, bounded and rate limited."""
        target = self.prog[ch].window(self._k)
        lo, hi, d = self.lo_dev[ch], self.hi_dev[ch], self.step_max[ch]
        out = self._traj[ch]
        u = u_prev
        for j in range(len(target)):
            u = toward(u, bounded(target[j], lo, hi), d)
            out[j] = u
        return out

    def _open_command(self, ch: int) -> float | None:
        """An open loop's programmed command now (absolute); None for a closed loop."""
        if self.closed[ch]:
            return None
        return float(self.u0[ch] + self.prog[ch].window(self._k)[0])

    def _first_commands(self, first: np.ndarray, u_prev: np.ndarray, cmd: np.ndarray) -> list[bool]:
        """The commands (deviations) from the optimiser's first moves (rpm, mm), clipped to the rate
        limits (an open loop's: its rate-limited program); which loops moved at their rate limit."""
        at_rate = [False, False]
        for ch in (0, 1):
            if not self.closed[ch]:
                cmd[ch] = self._traj[ch][0]
                continue
            d = self.step_max[ch]
            at_rate[ch] = abs(first[ch]) >= d * (1.0 - 1e-6)
            cmd[ch] = u_prev[ch] + min(max(first[ch], -d), d)
        return at_rate

    def _paper_law(self, t_s: float, meas: Measurement, z_open: float | None) -> tuple[float, float]:
        """The safe answer: the paper's integral law, bumpless (it tracks the applied commands every
        step). ``z_open``: z* to hold (an open force loop's program, or a hand-over's back-off)."""
        plan, law = self.plan, self.fallback_law
        e_T = plan.T_ref.value(t_s) - plan.temperature(meas)
        e_F = plan.F_ref.value(t_s) - meas.F_N
        law.integrate(e_T if plan.temperature_loop else None, e_F if z_open is None else None)
        return law.command(self._open_command(0), z_open)

    def _follow(self, rpm: float, z_mm: float) -> None:
        self.fallback_law.track(*self.own_last, self.plan.temperature_loop, self.plan.force_loop)

    @staticmethod
    def _with_rate_flags(flags: LimitFlags, at_rate: list[bool]) -> LimitFlags:
        """The limiter's flags, with the loops the optimiser moved at their rate limit."""
        if not (at_rate[0] or at_rate[1]):
            return flags
        return LimitFlags(flags.rpm_bound, flags.rpm_rate or at_rate[0], flags.z_bound, flags.z_rate or at_rate[1])

    def _estimate_terms(self, xa: np.ndarray, slack: tuple[float, float]) -> dict[str, float]:
        """The logged disturbance estimates (levels and slopes of heat input and surface) and the
        largest ceiling slacks (degC, N)."""
        lvl, slp = self.aug.level.start, self.aug.slope.start
        return {
            "d_heat_rpm": float(xa[lvl]),
            "d_surface_mm": float(xa[lvl + 1]),
            "s_heat_rpm_s": float(xa[slp]),
            "s_surface_mm_s": float(xa[slp + 1]),
            "slack_T_degC": slack[0],
            "slack_F_N": slack[1],
        }
