"""N simulated cells advanced together: one scenario, one plant per draw, the same cell physics.

Each draw starts from its own :class:`fswmpc.models.simulated_cell.SimulatedCell` (the per-draw
simulator's cell): its delay budget, its exact zero-order-hold blocks, its plant at rest at
the operating point after the warm-up, its sensor noise and ripple phases. So the noise is
made in one place for both engines, and draw ``i`` here meets the very numbers it meets in
``fswmpc simulate``. From scenario time 0 on, the draws advance together:

* the process in chunks of at most one control period (and never longer than the shortest
  whole-sample transport delay), each chunk two stacked matrix products per block
  (:meth:`fswmpc.models.discrete.DelayedBlock.chunk_matrices`), the input history of each
  draw in a ring buffer read at that draw's own delay;
* the robot on the cell's shared tick schedule (commands are sent at the same instants in
  every draw, so which command a tick applies is the same; only its values differ);
* the thermocouples and the dynamometer at their rates on the shared sample grid, with
  each draw's ripple phase and noise, and the revolution average over each draw's own
  revolution (:mod:`fswmpc.batch.sensors`).

Memory is the ring buffers plus the noise of the run (about 1 MB per draw for 40 s): each
draw's cell is dropped once the batch has taken its blocks, noise and the start of its history,
and a sweep runs its draws in chunks (:func:`fswmpc.robustness.sweep.run_chunk`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from fswmpc.batch.sensors import revolution_average_batch
from fswmpc.models.simulated_cell import SimulatedCell, softening_factor
from fswmpc.recipe import Recipe
from fswmpc.scenarios import Scenario


@dataclass(frozen=True)
class BatchMeasurement:
    """What the controllers of all draws see at one control instant (revolution averages), shape (N,)."""

    t_s: float
    T_probe_degC: np.ndarray
    T_shoulder_degC: np.ndarray
    F_N: np.ndarray
    rpm_applied: np.ndarray
    z_applied_mm: np.ndarray
    position_mm: float  # along the seam, the same in every draw (the traverse is the scenario's)


class _Block:
    """One process block (temperature or force) of every draw: stacked chunk matrices and states."""

    def __init__(self, blocks: Sequence):
        self.blocks = blocks
        self.x = np.stack([b.state for b in blocks])  # (N, nx)
        self.m = np.array([b.z.m for b in blocks])  # whole-sample delay per draw
        self._mats: dict[int, tuple[np.ndarray, ...]] = {}

    def _matrices(self, n: int) -> tuple[np.ndarray, ...]:
        if n not in self._mats:
            mats = [b.chunk_matrices(n) for b in self.blocks]
            self._mats[n] = tuple(np.stack([m[i] for m in mats]) for i in range(4))
        return self._mats[n]

    def advance(self, hist: np.ndarray, s0: int, n: int) -> np.ndarray:
        """Outputs over plant samples [s0, s0+n) of every draw, (N, n); ``hist`` is the input ring."""
        O, M, P, R = self._matrices(n)
        B = hist.shape[1]
        cols = (s0 - self.m[:, None] - 1 + np.arange(n + 1)) % B
        seg = np.take_along_axis(hist, cols, axis=1)  # u[s0-m-1 : s0-m+n] of each draw
        y = np.einsum("dij,dj->di", O, self.x) + np.einsum("dij,dj->di", M, seg)
        self.x = np.einsum("dij,dj->di", P, self.x) + np.einsum("dij,dj->di", R, seg)
        return y


class BatchCell:
    """Process + robot + sensors of N draws of one scenario (module docstring).

    ``recipes[i]`` is draw i's recipe (its ``[plant]`` and ``[cell] seed`` are the draw's);
    everything the draws share -- rates, limits, operating point, scenario -- must be equal.
    Time runs on plant samples ``s`` counted from the start of the warm-up (tau = s dt).
    """

    def __init__(self, recipes: Sequence[Recipe], scenario: Scenario):
        self.recipe, self.scenario, self.N = recipes[0], scenario, len(recipes)
        # the draws' cells one at a time: each keeps its blocks, noise and the start of its history,
        # and is dropped (its plant-rate arrays for the whole run are 5-6 MB: a batch's peak memory)
        kept = [self._take(i, SimulatedCell(r, scenario)) for i, r in enumerate(recipes)]
        cfg = self.recipe.cell
        self.tc_rate, self.f_rate = cfg.tc_rate_hz, cfg.force_rate_hz
        self.link_s = cfg.link_latency_s
        steps = int(round(self.recipe.control_period_s / self.dt))
        self.chunk = max(1, min(steps, *(k.chunk_max for k in kept)))
        hist = max(max(k.blockT.z.history, k.blockF.z.history) for k in kept) + 2
        rev = int(math.ceil(60.0 / self.recipe.limits.rpm_min / self.dt)) + 8
        self.B = 1 << int(math.ceil(math.log2(hist + rev + 2 * steps + self.chunk)))
        self._copy_state(kept)
        self.Tblk = _Block([k.blockT for k in kept])
        self.Fblk = _Block([k.blockF for k in kept])
        self.Kp_W = np.array([k.p.Kp_W for k in kept])[:, None]
        self.Kp_Z = np.array([k.p.Kp_Z for k in kept])[:, None]
        self.tc_phase = np.array([k.tc_phase for k in kept])[:, None]
        self.f_phase = np.array([k.f_phase for k in kept])[:, None]
        self.received = np.array([k.received for k in kept], float).T.copy()  # (2, N): rpm, z
        self.applied = np.array([k.applied for k in kept], float).T.copy()
        self.pending: list[tuple[float, np.ndarray, np.ndarray]] = []  # (arrival_s, rpm (N,), z (N,))

    # ------------------------------------------------------------------ set-up
    _RING = ("uT", "uF", "T_dev", "F_dev", "F_lin", "theta")

    def _take(self, i: int, c: SimulatedCell) -> SimpleNamespace:
        """What the batch keeps of draw ``i``'s cell; the first cell also sets what the draws share."""
        if i == 0:
            self.op, self.dt, self.W = c.op, c.dt, c.W
            self.Tr, self.tick0, self.next_tick = c.Tr, c.tick0, c.next_tick
            self.s = int(round(self.W / self.dt))  # the next plant sample whose input is to be applied
            # the one noise of each draw, as its SimulatedCell drew it for the run's horizon
            tc, f = c._noise("tc", 0), c._noise("f", 0)
            self.noise_tc = np.empty((self.N, *tc.shape))  # (N, 2, n_tc) degC
            self.noise_f = np.empty((self.N, *f.shape))  # (N, n_f) N
        if c.pending or c.next_tick != self.next_tick:
            raise AssertionError("the draws' robots must start from the same schedule")
        self.noise_tc[i] = c._noise("tc", 0)
        self.noise_f[i] = c._noise("f", 0)
        head = self.s + c.pad  # the history the rings take: plant samples before s
        return SimpleNamespace(
            pad=c.pad,
            head={name: getattr(c, name)[:head].copy() for name in self._RING},
            blockT=c.blockT,
            blockF=c.blockF,
            chunk_max=c.chunk_max,
            p=c.p,
            tc_phase=c.tc_phase,
            f_phase=c.f_phase,
            received=c.received,
            applied=c.applied,
        )

    def _copy_state(self, kept: Sequence[SimpleNamespace]) -> None:
        """The last B plant samples of each draw's cell (its warm-up and rest history) into the rings."""
        N, B = len(kept), self.B
        s_idx = np.arange(self.s - B, self.s)
        cols = s_idx % B
        for name in self._RING:
            ring = np.zeros((N, B))
            for i, c in enumerate(kept):
                k = np.clip(s_idx + c.pad, 0, None)  # before the cell's history: its rest values
                ring[i, cols] = c.head[name][k]
            setattr(self, name, ring)

    def copy(self) -> BatchCell:
        """The cell as it is now, for another controller: its own plant and robot state, the same
        (read-only) noise and chunk matrices."""
        other = copy.copy(self)
        for name in self._RING:
            setattr(other, name, getattr(self, name).copy())
        for name in ("Tblk", "Fblk"):
            blk = copy.copy(getattr(self, name))
            blk.x = blk.x.copy()
            setattr(other, name, blk)
        other.received, other.applied, other.pending = self.received.copy(), self.applied.copy(), list(self.pending)
        return other

    # ------------------------------------------------------------------ time
    @property
    def t_s(self) -> float:
        """Scenario time up to which the plant has been computed."""
        return self.s * self.dt - self.W

    def command(self, t_s: float, rpm: np.ndarray, z_mm: np.ndarray) -> None:
        """Every draw's controller sends at ``t_s``; the commands arrive after the link latency."""
        self.pending.append((t_s + self.link_s, np.asarray(rpm, float).copy(), np.asarray(z_mm, float).copy()))

    def advance_to(self, t_s: float) -> None:
        """Compute every draw's plant up to time ``t_s`` (whole plant samples)."""
        s_end = int(round((t_s + self.W) / self.dt))
        while self.s < s_end:
            n = min(self.chunk, s_end - self.s)
            self._outputs(self.s, n)
            rpm, z = self._robot(self.s, n)
            self._inputs(self.s, n, rpm, z)
            self.s += n

    def _robot(self, s0: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Applied (rpm, z*) of every draw over [s0, s0+n), the robot updating at its ticks, (N, n) each."""
        rpm = np.empty((self.N, n))
        z = np.empty((self.N, n))
        t_end = (s0 + n) * self.dt - self.W
        i = 0
        while True:
            t_tick = self.tick0 + self.next_tick * self.Tr
            if t_tick >= t_end - 1e-12:
                break
            s_tick = int(math.ceil((t_tick + self.W) / self.dt - 1e-9))
            if s_tick > s0 + i:
                j = s_tick - s0
                rpm[:, i:j] = self.applied[0][:, None]
                z[:, i:j] = self.applied[1][:, None]
                i = j
            arrived = [c for c in self.pending if c[0] <= t_tick + 1e-12]
            if arrived:
                self.received = np.stack(arrived[-1][1:])
                self.pending = [c for c in self.pending if c[0] > t_tick + 1e-12]
            self.applied = self.received
            self.next_tick += 1
        rpm[:, i:] = self.applied[0][:, None]
        z[:, i:] = self.applied[1][:, None]
        return rpm, z

    def _outputs(self, s0: int, n: int) -> None:
        """Process outputs T, F of every draw over [s0, s0+n), from inputs already in the rings."""
        op, mat = self.op, self.recipe.material
        cols = np.arange(s0, s0 + n) % self.B
        T = self.Tblk.advance(self.uT, s0, n)
        F_lin = self.Fblk.advance(self.uF, s0, n)
        self.T_dev[:, cols] = T
        self.F_lin[:, cols] = F_lin
        hot = op.T_degC + T > mat.soften_onset_degC
        if hot.any():
            soft = softening_factor(op.T_degC + T, mat.soften_onset_degC, mat.solidus_degC, mat.soften_depth)
            self.F_dev[:, cols] = np.where(hot, soft * (op.F_N + F_lin) - op.F_N, F_lin)
        else:
            self.F_dev[:, cols] = F_lin

    def _inputs(self, s0: int, n: int, rpm: np.ndarray, z: np.ndarray) -> None:
        """Coupled process inputs and spindle angle of every draw over [s0, s0+n)."""
        op, sc = self.op, self.scenario
        t = np.arange(s0, s0 + n) * self.dt - self.W
        cols = np.arange(s0, s0 + n) % self.B
        T, F_lin = self.T_dev[:, cols], self.F_lin[:, cols]
        self.uF[:, cols] = z + (sc.surface_mm(t) + (self.Kp_Z * T - op.z_mm))
        self.uT[:, cols] = rpm + (sc.heat_rpm(t) + (self.Kp_W * F_lin - op.rpm))
        last = self.theta[:, (s0 - 1) % self.B]
        self.theta[:, cols] = last[:, None] + np.cumsum(rpm, axis=1) * (2 * np.pi / 60.0 * self.dt)

    # ------------------------------------------------------------------ sensors
    def _interp(self, j: np.ndarray, rate: float, *rings: np.ndarray) -> list[np.ndarray]:
        """Plant-rate rings linearly interpolated at the sample instants tau = j / rate, (N, len(j)) each."""
        pos = j * (1.0 / (rate * self.dt))
        i0 = np.floor(pos).astype(int)
        frac = pos - i0
        a, b = i0 % self.B, (i0 + 1) % self.B
        return [x[:, a] + frac * (x[:, b] - x[:, a]) for x in rings]

    def _window_samples(self, rate: float, t_now: float, rpm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The sensor samples each draw's revolution average reads at ``t_now``: the indices j (sample
        at tau = j / rate) of the union of the draws' sets, and where each draw's own set starts in
        it. A draw's set is the per-draw cell's: the samples after ``t_now`` less a revolution at its
        speed less two samples, up to the newest within computed plant time."""
        tau1 = min(t_now + self.W, (self.s - 1) * self.dt)
        j1 = int(math.floor(tau1 * rate + 1e-9))
        t_from = t_now - 60.0 / rpm - 2.0 / rate
        j0 = np.maximum(0, np.floor((t_from + self.W) * rate + 1e-9).astype(int) + 1)
        j = np.arange(int(j0.min()), j1 + 1)
        return j, j0 - j[0]

    def measure(self, t_s: float) -> BatchMeasurement:
        """Revolution averages of every draw's sensors at ``t_s`` (after :meth:`advance_to`)."""
        cfg, op = self.recipe.cell, self.op
        rpm, z = self.applied
        j, first = self._window_samples(self.tc_rate, t_s, rpm)
        T, th = self._interp(j, self.tc_rate, self.T_dev, self.theta)
        T = T + op.T_degC
        th = th + self.tc_phase
        probe = T + cfg.T_ripple_probe_degC * np.sin(th) + self.noise_tc[:, 0, j]
        shoulder = T + (cfg.shoulder_offset_degC + cfg.T_ripple_shoulder_degC * np.sin(th + 0.6))
        shoulder = shoulder + self.noise_tc[:, 1, j]
        tt = j / self.tc_rate - self.W
        jf, first_f = self._window_samples(self.f_rate, t_s, rpm)
        F, thf = self._interp(jf, self.f_rate, self.F_dev, self.theta)
        force = (F + op.F_N) + cfg.F_ripple_N * np.sin(thf + self.f_phase) + self.noise_f[:, jf]
        tf = jf / self.f_rate - self.W
        return BatchMeasurement(
            t_s=t_s,
            T_probe_degC=revolution_average_batch(tt, probe, rpm, first),
            T_shoulder_degC=revolution_average_batch(tt, shoulder, rpm, first),
            F_N=revolution_average_batch(tf, force, rpm, first_f),
            rpm_applied=rpm.copy(),
            z_applied_mm=z.copy(),
            position_mm=self.scenario.position_mm(max(t_s, 0.0)),
        )

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        """True (noise-free) process T [degC] and F [N] of every draw at the last computed plant sample."""
        col = (self.s - 1) % self.B
        return self.op.T_degC + self.T_dev[:, col], self.op.F_N + self.F_dev[:, col]
