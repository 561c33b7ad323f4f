"""The simulated weld cell: process, robot, spindle and sensors, at their own rates.

Signal path, as in the paper's cell (section 2)::

    controller --(serial link, latency)--> robot applies at its 10 Hz tick
      --> process: transport delay + eq. (7)-(8) at >= 1 kHz, softening near the solidus
      --> thermocouples 333 Hz (ripple at spindle frequency, noise), dynamometer 2500 Hz
      --> revolution average --> controller at 20 Hz

Table 1's delays are the whole cell's, so the process transport delay is what
is left of Td after the link latency, the robot's mean wait for its tick and
the filter's half revolution (:func:`fswmpc.recipe.delays.delay_budget`). The process blocks are
advanced in chunks no longer than their delay, so their inputs are already in
the history and each chunk is a vectorised recursion.

Softening near the solidus lowers the axial force a given plunge produces
(the corner case of the paper's Fig. 3). The heat input keeps following the
unsoftened force of eq. (8): Kp_W was identified below the softening range,
and most of Td_T is measurement delay, so routing the softened force back
into the heat input would put a fast physical self-regulation behind a delay
it does not have. A force loop that plunges deeper to restore softened force
therefore adds heat, which is the runaway of Fig. 3.

The same object backs the offline simulator (virtual time) and the virtual
weld cell of the drivers (wall-clock time): :meth:`SimulatedCell.command`,
:meth:`SimulatedCell.advance_to`, :meth:`SimulatedCell.measure` and the raw
sample streams :meth:`thermocouple_samples`, :meth:`force_samples`.
"""

from __future__ import annotations

import math

import numpy as np

from fswmpc.measurement import Measurement
from fswmpc.models.discrete import DelayedBlock
from fswmpc.process import force_state_space, temperature_state_space
from fswmpc.recipe import Recipe
from fswmpc.recipe.delays import delay_budget
from fswmpc.scenarios import Scenario
from fswmpc.signals import revolution_average


def softening_factor(T_degC, onset: float, solidus: float, depth: float, clip=None):
    """Fraction of the force left as the material softens towards the solidus (smooth step).

    The one description of the softening: the simulated cell applies it to the process force and
    the nonlinear MPC (:mod:`fswmpc.controllers.nmpc`) predicts with it. ``clip`` clamps the
    fraction of the way from onset to solidus to [0, 1]: numpy's by default; a symbolic caller
    passes its own (CasADi's ``fmin``/``fmax``), the rest is arithmetic.
    """
    x = (np.asarray(T_degC) if clip is None else T_degC) - onset
    x = x / (solidus - onset)
    x = np.clip(x, 0.0, 1.0) if clip is None else clip(x)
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
        self.k = self.pad  # next plant sample whose inputs are to be applied
        self.k_out = self.pad  # outputs are computed up to here (exclusive)
        seq = np.random.SeedSequence(cell.seed if seed is None else seed)
        rng_phase, self.rng_tc, self.rng_f = (np.random.default_rng(s) for s in seq.spawn(3))
        self.tc_rate = cell.tc_rate_hz
        self.f_rate = cell.force_rate_hz
        self._noise_arrays = {"tc": np.zeros((2, 0)), "f": np.zeros(0)}
        self._noise("tc", int((horizon + WARMUP_S) * self.tc_rate) + 64)
        self._noise("f", int((horizon + WARMUP_S) * self.f_rate) + 256)
        self.tc_phase = rng_phase.uniform(0, 2 * np.pi)
        self.f_phase = rng_phase.uniform(0, 2 * np.pi)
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
    _ARRAYS = ("uT", "uF", "T_dev", "F_dev", "F_lin", "rpm_app", "z_app", "theta", "d_w", "d_z")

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
        self.uT[sl], self.uF[sl], self.T_dev[sl], self.F_dev[sl], self.F_lin[sl] = uT, uF, T, Fl, Fl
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

    # ------------------------------------------------------------------ time
    @property
    def t_s(self) -> float:
        """Time up to which the plant has been computed (inputs applied)."""
        return (self.k - self.pad) * self.dt - self.W

    def command(self, t_s: float, rpm: float, z_mm: float) -> None:
        """The controller sends a command at ``t_s``; it arrives after the link latency."""
        self.pending.append((t_s + self.recipe.cell.link_latency_s, float(rpm), float(z_mm)))

    def advance_to(self, t_s: float) -> None:
        """Compute the plant up to time ``t_s`` (whole plant samples).

        Outputs run ahead of the inputs: outputs up to sample k + m - 1 depend
        on inputs before k only (m = the shorter whole-sample transport delay),
        so they are computed in batches of up to m samples, and each call only
        fills in the inputs the robot applied.
        """
        k_end = self.pad + int(round((t_s + self.W) / self.dt))
        self._grow(k_end + self.chunk_max + 2)
        while self.k < k_end:
            n = min(self.chunk_max, k_end - self.k)
            if self.k_out < self.k + n:
                self._outputs(self.k_out, self.k + self.chunk_max - self.k_out)
            self._apply_robot_ticks(self.k, n)
            self._inputs(self.k, n)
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

    def _outputs(self, k0: int, n: int) -> None:
        """Process outputs T, F over [k0, k0+n) from inputs already in the history."""
        op = self.op
        sl = slice(k0, k0 + n)
        T = self.blockT.advance(self.uT, k0, n)
        F_lin = self.blockF.advance(self.uF, k0, n)
        self.T_dev[sl] = T
        self.F_lin[sl] = F_lin
        mat = self.recipe.material
        if op.T_degC + T.max() > mat.soften_onset_degC:
            soft = softening_factor(op.T_degC + T, mat.soften_onset_degC, mat.solidus_degC, mat.soften_depth)
            self.F_dev[sl] = soft * (op.F_N + F_lin) - op.F_N
        else:
            self.F_dev[sl] = F_lin
        self.k_out = k0 + n

    def _inputs(self, k0: int, n: int) -> None:
        """Coupled process inputs and spindle angle over [k0, k0+n) (outputs known there)."""
        p, op = self.p, self.op
        sl = slice(k0, k0 + n)
        rpm = self.rpm_app[sl]
        self.uF[sl] = self.z_app[sl] + (self.d_z[sl] + (p.Kp_Z * self.T_dev[sl] - op.z_mm))
        self.uT[sl] = rpm + (self.d_w[sl] + (p.Kp_W * self.F_lin[sl] - op.rpm))
        self.theta[sl] = self.theta[k0 - 1] + np.cumsum(rpm) * (2 * np.pi / 60.0 * self.dt)

    # ------------------------------------------------------------------ sensors
    def _noise(self, kind: str, j1: int) -> np.ndarray:
        """Noise for sample indices < j1; drawn in blocks, so sample j always gets the same value."""
        arr = self._noise_arrays[kind]
        if j1 > arr.shape[-1]:
            cell = self.recipe.cell
            n_new = max(j1, int(arr.shape[-1] * 1.5) + 1024) - arr.shape[-1]
            if kind == "tc":
                more = self.rng_tc.standard_normal((2, n_new)) * cell.T_noise_degC
            else:
                more = self.rng_f.standard_normal(n_new) * cell.F_noise_N
            arr = np.concatenate([arr, more], axis=-1)
            self._noise_arrays[kind] = arr
        return arr

    def _interp(self, j: np.ndarray, rate: float, *arrays: np.ndarray) -> list[np.ndarray]:
        """Plant-rate arrays linearly interpolated at the sample instants tau = j / rate (j contiguous)."""
        pos = j * (1.0 / (rate * self.dt)) + self.pad
        i0 = int(pos[0])
        i1 = int(pos[-1]) + 2
        grid = np.arange(i0, i1, dtype=float)
        return [np.interp(pos, grid, x[i0:i1]) for x in arrays]

    def _indices(self, rate: float, t0: float, t1: float) -> np.ndarray:
        """Sample indices j (sample at tau = j/rate) with t in (t0, t1], within computed plant time."""
        tau1 = min(t1 + self.W, (self.k - 1 - self.pad) * self.dt)
        j0 = max(0, int(math.floor((t0 + self.W) * rate + 1e-9)) + 1)
        j1 = int(math.floor(tau1 * rate + 1e-9))
        return np.arange(j0, max(j0, j1 + 1))

    def _tc(self, j: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Probe and shoulder samples [degC] and rotation angle [rad] at thermocouple samples j."""
        cell = self.recipe.cell
        noise = self._noise("tc", int(j[-1]) + 1)
        T, th = self._interp(j, self.tc_rate, self.T_dev, self.theta)
        T = T + self.op.T_degC
        th = th + self.tc_phase
        sl = slice(int(j[0]), int(j[-1]) + 1)  # j is contiguous
        probe = T + cell.T_ripple_probe_degC * np.sin(th) + noise[0, sl]
        shoulder = T + (cell.shoulder_offset_degC + cell.T_ripple_shoulder_degC * np.sin(th + 0.6)) + noise[1, sl]
        return probe, shoulder, th

    def _force(self, j: np.ndarray) -> np.ndarray:
        """Axial force samples [N] at dynamometer samples j."""
        noise = self._noise("f", int(j[-1]) + 1)
        F, th = self._interp(j, self.f_rate, self.F_dev, self.theta)
        sl = slice(int(j[0]), int(j[-1]) + 1)
        return (F + self.op.F_N) + self.recipe.cell.F_ripple_N * np.sin(th + self.f_phase) + noise[sl]

    def thermocouple_samples(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Raw 333 Hz samples with t in (t0, t1]: (t, probe degC, shoulder degC, rotation angle rad)."""
        j = self._indices(self.tc_rate, t0, t1)
        if len(j) == 0:
            e = np.empty(0)
            return e, e, e, e
        probe, shoulder, th = self._tc(j)
        return j / self.tc_rate - self.W, probe, shoulder, np.mod(th, 2 * np.pi)

    def force_samples(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        """Raw 2500 Hz axial force samples with t in (t0, t1]: (t, F N)."""
        j = self._indices(self.f_rate, t0, t1)
        if len(j) == 0:
            e = np.empty(0)
            return e, e
        return j / self.f_rate - self.W, self._force(j)

    def measure(self, t_s: float | None = None) -> Measurement:
        """Revolution averages (:func:`fswmpc.signals.revolution_average`) of the sensors at ``t_s``."""
        t_now = self.t_s if t_s is None else t_s
        rpm, z = self.applied
        t_from = t_now - 60.0 / rpm
        j = self._indices(self.tc_rate, t_from - 2.0 / self.tc_rate, t_now)
        probe, shoulder, _ = self._tc(j)
        tt = j / self.tc_rate - self.W
        jf = self._indices(self.f_rate, t_from - 2.0 / self.f_rate, t_now)
        tf = jf / self.f_rate - self.W
        return Measurement(
            t_s=t_now,
            T_probe_degC=revolution_average(tt, probe, t_now, rpm),
            T_shoulder_degC=revolution_average(tt, shoulder, t_now, rpm),
            F_N=revolution_average(tf, self._force(jf), t_now, rpm),
            rpm_applied=rpm,
            z_applied_mm=z,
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
