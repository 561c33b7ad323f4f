"""The simulated weld cell: process, robot, spindle and sensors, at their own rates.

Signal path, as in the paper's cell (section 2)::

    controller --(serial link, latency)--> robot applies at its 10 Hz tick
      --> process: transport delay + eq. (7)-(8) at >= 1 kHz, softening near the solidus
      --> thermocouples 333 Hz (ripple at spindle frequency, noise), dynamometer 2500 Hz
      --> revolution average --> controller at 20 Hz

Table 1's delays are the whole cell's, so the process transport delay is what
is left of Td after the link latency, the robot's mean wait for its tick and
the filter's half revolution (:func:`delay_budget`). The process blocks are
advanced in chunks no longer than their delay, so their inputs are already in
the history and each chunk is a vectorised recursion.

The same object backs the offline simulator (virtual time) and the virtual
weld cell of the drivers (wall-clock time): :meth:`SimulatedCell.command`,
:meth:`SimulatedCell.advance_to`, :meth:`SimulatedCell.measure` and the raw
sample streams :meth:`thermocouple_samples`, :meth:`force_samples`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fswmpc.models.discrete import DelayedBlock
from fswmpc.models.process import force_state_space, temperature_state_space
from fswmpc.recipe import Recipe
from fswmpc.scenarios import Scenario
from fswmpc.measurement import Measurement
from fswmpc.signals import revolution_average


@dataclass(frozen=True)
class DelayBudget:
    """How a whole-cell delay Td splits in the simulated cell [s]."""

    total_s: float
    link_s: float
    robot_wait_s: float
    filter_s: float
    transport_s: float

    @property
    def fixed_s(self) -> float:
        return self.link_s + self.robot_wait_s + self.filter_s


def delay_budget(recipe: Recipe, loop: str, which: str = "plant", rpm: float | None = None) -> DelayBudget:
    """Split Td_T (loop ``"T"``) or Td_F (``"F"``) of the plant (or ``"model"``).

    The robot waits on average half its period for the next tick; the
    revolution average delays by half a revolution at ``rpm`` (default: the
    operating point).
    """
    params = recipe.plant if which == "plant" else recipe.model
    total = params.Td_T if loop == "T" else params.Td_F
    rpm = recipe.operating_point.rpm if rpm is None else rpm
    link = recipe.cell.link_latency_s
    robot = 0.5 / recipe.cell.robot_rate_hz
    filt = 0.5 * 60.0 / rpm
    return DelayBudget(total, link, robot, filt, total - link - robot - filt)


def softening_factor(T_degC: np.ndarray, onset: float, solidus: float, depth: float) -> np.ndarray:
    """Fraction of the force left as the material softens towards the solidus (smooth step)."""
    x = np.clip((np.asarray(T_degC) - onset) / (solidus - onset), 0.0, 1.0)
    return 1.0 - depth * x * x * (3.0 - 2.0 * x)


#: Plant time simulated before scenario time 0, so that sensors have history.
WARMUP_S = 0.25


class SimulatedCell:
    """Process + robot + sensors for one scenario; time starts at 0 on the traverse."""

    def __init__(self, recipe: Recipe, scenario: Scenario, seed: int | None = None, horizon_s: float | None = None):
        self.recipe = recipe
        self.scenario = scenario
        cell = recipe.cell
        self.op = scenario.operating_point(recipe)
        self.dt = 1.0 / cell.plant_rate_hz
        p = recipe.plant
        self.p = p
        bT = delay_budget(recipe, "T", rpm=self.op.rpm)
        bF = delay_budget(recipe, "F", rpm=self.op.rpm)
        self.budget = {"T": bT, "F": bF}
        self.blockT = DelayedBlock(*temperature_state_space(p), self.dt, bT.transport_s)
        self.blockF = DelayedBlock(*force_state_space(p), self.dt, bF.transport_s)
        self.chunk_max = min(self.blockT.max_chunk, self.blockF.max_chunk)
        if self.chunk_max < 1:
            raise ValueError("transport delays must be at least one plant sample")
        self.pad = max(self.blockT.z.history, self.blockF.z.history) + 2
        horizon = scenario.duration_s if horizon_s is None else horizon_s
        n = self.pad + int(math.ceil((horizon + WARMUP_S) / self.dt)) + 4 * self.chunk_max + 10
        # Internal time tau = t + warm-up: sample k sits at tau = (k - pad) dt, so the
        # sensors have a revolution of history already at scenario time 0.
        self.W = WARMUP_S
        self._alloc(n)
        self._grid = np.arange(self.chunk_max + 2, dtype=float)
        self.k = self.pad  # next plant sample to compute
        rng = np.random.default_rng(cell.seed if seed is None else seed)
        self.rng = rng
        self.tc_rate = cell.tc_rate_hz
        self.f_rate = cell.force_rate_hz
        self._alloc_streams(horizon)
        self.tc_phase = rng.uniform(0, 2 * np.pi)
        self.f_phase = rng.uniform(0, 2 * np.pi)
        # robot: ticks at link + Tc/2 + j Tr, so the mean wait after arrival is Tr/2
        self.Tr = 1.0 / cell.robot_rate_hz
        self.tick0 = cell.link_latency_s + 0.5 / cell.control_rate_hz
        self.next_tick = 0
        self.pending: list[tuple[float, float, float]] = []  # (arrival_s, rpm, z)
        self.received = (self.op.rpm, self.op.z_mm)
        self.applied = (self.op.rpm, self.op.z_mm)
        self._rest()
        self.advance_to(0.0)

    # ------------------------------------------------------------------ set-up
    _ARRAYS = ("uT", "uF", "T_dev", "F_dev", "rpm_app", "z_app", "theta", "d_w", "d_z")

    def _alloc(self, n: int) -> None:
        # uT, uF: coupled inputs of the temperature [rpm] and force [mm] blocks;
        # d_w, d_z: the scenario's input disturbances at plant rate.
        for name in self._ARRAYS:
            setattr(self, name, np.zeros(n))
        self._fill_disturbances(0, n)

    def _fill_disturbances(self, k0: int, k1: int) -> None:
        t = (np.arange(k0, k1) - self.pad) * self.dt - self.W
        self.d_w[k0:k1] = self.scenario.heat_rpm(t)
        self.d_z[k0:k1] = self.scenario.surface_mm(t)

    def _rest(self) -> None:
        """Plant at rest at the operating point with the first disturbance values."""
        p = self.p
        d_w, d_z = float(self.d_w[0]), float(self.d_z[0])
        det = 1.0 - p.Kp_T * p.Kp_W * p.K_F * p.Kp_Z
        T = p.Kp_T * (d_w + p.Kp_W * p.K_F * d_z) / det
        Fl = p.K_F * (d_z + p.Kp_Z * T)
        uT = d_w + p.Kp_W * Fl
        uF = d_z + p.Kp_Z * T
        self.blockT.steady_state(uT)
        self.blockF.steady_state(uF)
        sl = slice(0, self.pad)
        self.uT[sl], self.uF[sl], self.T_dev[sl], self.F_dev[sl] = uT, uF, T, Fl
        self.rpm_app[sl], self.z_app[sl] = self.op.rpm, self.op.z_mm

    def _grow(self, need: int) -> None:
        """Extend the run's arrays (the virtual cell runs open-ended)."""
        n_old = len(self.uT)
        if need <= n_old:
            return
        n = max(need, int(n_old * 1.5))
        for name in self._ARRAYS:
            new = np.zeros(n)
            new[:n_old] = getattr(self, name)
            setattr(self, name, new)
        self._fill_disturbances(n_old, n)
        self._grow_streams(n * self.dt)

    # ------------------------------------------------------------------ time
    @property
    def t_s(self) -> float:
        """Time up to which the plant has been computed."""
        return (self.k - self.pad) * self.dt - self.W

    def command(self, t_s: float, rpm: float, z_mm: float) -> None:
        """The controller sends a command at ``t_s``; it arrives after the link latency."""
        self.pending.append((t_s + self.recipe.cell.link_latency_s, float(rpm), float(z_mm)))

    def advance_to(self, t_s: float) -> None:
        """Compute the plant up to time ``t_s`` (whole plant samples)."""
        k_end = self.pad + int(round((t_s + self.W) / self.dt))
        self._grow(k_end + 2)
        while self.k < k_end:
            n = min(self.chunk_max, k_end - self.k)
            self._apply_robot_ticks(self.k, n)
            self._chunk(self.k, n)
            self.k += n

    def _apply_robot_ticks(self, k0: int, n: int) -> None:
        """Fill the applied-command arrays over [k0, k0+n), the robot updating at its ticks."""
        t_end = (k0 + n - self.pad) * self.dt - self.W
        k = k0
        while True:
            t_tick = self.tick0 + self.next_tick * self.Tr
            if t_tick >= t_end - 1e-12:
                break
            k_tick = self.pad + int(math.ceil((t_tick + self.W) / self.dt - 1e-9))
            if k_tick > k:
                self.rpm_app[k:k_tick], self.z_app[k:k_tick] = self.applied
                k = k_tick
            arrived = [c for c in self.pending if c[0] <= t_tick + 1e-12]
            if arrived:
                self.received = arrived[-1][1:]
                self.pending = [c for c in self.pending if c[0] > t_tick + 1e-12]
            self.applied = self.received
            self.next_tick += 1
        self.rpm_app[k : k0 + n], self.z_app[k : k0 + n] = self.applied

    def _chunk(self, k0: int, n: int) -> None:
        p, cell, op = self.p, self.recipe.cell, self.op
        sl = slice(k0, k0 + n)
        T = self.blockT.advance(self.uT, k0, n)
        F_lin = self.blockF.advance(self.uF, k0, n)
        self.T_dev[sl] = T
        F_abs = op.F_N + F_lin
        if op.T_degC + T.max() > cell.soften_onset_degC:
            F_abs = F_abs * softening_factor(op.T_degC + T, cell.soften_onset_degC, cell.solidus_degC, cell.soften_depth)
        F_dev = F_abs - op.F_N
        self.F_dev[sl] = F_dev
        rpm = self.rpm_app[sl]
        self.uF[sl] = self.z_app[sl] - op.z_mm + self.d_z[sl] + p.Kp_Z * T
        self.uT[sl] = rpm - op.rpm + self.d_w[sl] + p.Kp_W * F_dev
        self.theta[sl] = self.theta[k0 - 1] + np.cumsum(rpm) * (2 * np.pi / 60.0 * self.dt)
        self._sense(k0, k0 + n)

    # ------------------------------------------------------------------ sensors
    def _alloc_streams(self, horizon_s: float) -> None:
        """Raw sensor streams for the run, generated chunk by chunk as the plant advances."""
        cell = self.recipe.cell
        n_tc = int(math.ceil((horizon_s + self.W) * self.tc_rate)) + 64
        n_f = int(math.ceil((horizon_s + self.W) * self.f_rate)) + 256
        self.tc_time = np.arange(n_tc) / self.tc_rate - self.W
        self.f_time = np.arange(n_f) / self.f_rate - self.W
        self.tc_probe = np.zeros(n_tc)
        self.tc_shoulder = np.zeros(n_tc)
        self.tc_angle = np.zeros(n_tc)
        self.f_axial = np.zeros(n_f)
        self.tc_noise = self.rng.standard_normal((2, n_tc)) * cell.T_noise_degC
        self.f_noise = self.rng.standard_normal(n_f) * cell.F_noise_N
        self.n_tc = 0  # samples generated so far
        self.n_f = 0

    def _grow_streams(self, horizon_s: float) -> None:
        old = (self.tc_time, self.tc_probe, self.tc_shoulder, self.tc_angle, self.f_axial, self.tc_noise, self.f_noise)
        n_tc_old, n_f_old = len(self.tc_time), len(self.f_time)
        done = (self.n_tc, self.n_f)
        self._alloc_streams(horizon_s)
        self.n_tc, self.n_f = done
        self.tc_probe[:n_tc_old], self.tc_shoulder[:n_tc_old], self.tc_angle[:n_tc_old] = old[1:4]
        self.f_axial[:n_f_old] = old[4]
        self.tc_noise[:, :n_tc_old] = old[5]
        self.f_noise[:n_f_old] = old[6]

    def _interp(self, x: np.ndarray, tau: np.ndarray, k0: int, k1: int) -> np.ndarray:
        """Linear interpolation of plant-rate array x (samples k0..k1-1) at internal times tau."""
        return np.interp(tau * (1.0 / self.dt) + self.pad, self._grid[: k1 - k0] + k0, x[k0:k1])

    def _sense(self, k0: int, k1: int) -> None:
        """Generate the sensor samples that fall within plant samples [k0-1, k1-1]."""
        cell = self.recipe.cell
        lo = max(k0 - 1, 0)
        tau_last = (k1 - 1 - self.pad) * self.dt
        j1 = int(math.floor(tau_last * self.tc_rate + 1e-9)) + 1
        if j1 > self.n_tc:
            j = slice(self.n_tc, j1)
            tau = self.tc_time[j] + self.W
            T = self.op.T_degC + self._interp(self.T_dev, tau, lo, k1)
            th = self._interp(self.theta, tau, lo, k1) + self.tc_phase
            self.tc_probe[j] = T + cell.T_ripple_probe_degC * np.sin(th) + self.tc_noise[0, j]
            self.tc_shoulder[j] = (
                T + cell.shoulder_offset_degC + cell.T_ripple_shoulder_degC * np.sin(th + 0.6) + self.tc_noise[1, j]
            )
            self.tc_angle[j] = np.mod(th, 2 * np.pi)
            self.n_tc = j1
        j1 = int(math.floor(tau_last * self.f_rate + 1e-9)) + 1
        if j1 > self.n_f:
            j = slice(self.n_f, j1)
            tau = self.f_time[j] + self.W
            F = self.op.F_N + self._interp(self.F_dev, tau, lo, k1)
            th = self._interp(self.theta, tau, lo, k1) + self.f_phase
            self.f_axial[j] = F + cell.F_ripple_N * np.sin(th) + self.f_noise[j]
            self.n_f = j1

    def thermocouple_samples(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Raw 333 Hz samples with t in (t0, t1]: (t, probe degC, shoulder degC, rotation angle rad)."""
        j0, j1 = self._stream_slice(self.tc_time, self.n_tc, t0, t1)
        return self.tc_time[j0:j1], self.tc_probe[j0:j1], self.tc_shoulder[j0:j1], self.tc_angle[j0:j1]

    def force_samples(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        """Raw 2500 Hz axial force samples with t in (t0, t1]: (t, F N)."""
        j0, j1 = self._stream_slice(self.f_time, self.n_f, t0, t1)
        return self.f_time[j0:j1], self.f_axial[j0:j1]

    @staticmethod
    def _stream_slice(times: np.ndarray, n: int, t0: float, t1: float) -> tuple[int, int]:
        j0 = int(np.searchsorted(times[:n], t0, side="right"))
        j1 = int(np.searchsorted(times[:n], t1, side="right"))
        return j0, j1

    def measure(self, t_s: float | None = None) -> Measurement:
        """Revolution averages of the sensors at ``t_s`` (default: now)."""
        t_now = self.t_s if t_s is None else t_s
        rpm = self.applied[0]
        window = 60.0 / rpm + 2.0 / self.tc_rate
        tt, probe, shoulder, _ = self.thermocouple_samples(t_now - window, t_now)
        tf, F = self.force_samples(t_now - window, t_now)
        return Measurement(
            t_s=t_now,
            T_probe_degC=revolution_average(tt, probe, t_now, rpm),
            T_shoulder_degC=revolution_average(tt, shoulder, t_now, rpm),
            F_N=revolution_average(tf, F, t_now, rpm),
            rpm_applied=rpm,
            z_applied_mm=self.applied[1],
        )

    # ------------------------------------------------------------------ truth
    def truth(self) -> dict[str, np.ndarray]:
        """Plant-rate true signals computed so far (absolute units)."""
        k0 = self.pad + int(round(self.W / self.dt))
        sl = slice(k0, self.k)
        return {
            "t_s": (np.arange(k0, self.k) - self.pad) * self.dt - self.W,
            "T_degC": self.op.T_degC + self.T_dev[sl],
            "F_N": self.op.F_N + self.F_dev[sl],
            "rpm_applied": self.rpm_app[sl].copy(),
            "z_applied_mm": self.z_app[sl].copy(),
        }
