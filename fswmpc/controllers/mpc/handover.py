"""The linear MPCs' own check for the softening their prediction cannot represent, and its hand-over.

Every linear prediction model says that a deeper plunge raises the force (eq. 8). Past the
material's soften onset the sign reverses: the force falls as the tool heats, the MPC reads the
shortfall as a surface falling away, plunges deeper, heats the tool further and runs away to the
z* limit (Fig. 3's failure; on the plant Kp_T 0.06, K_F 700, fn_hz 0.5 both ``mpc`` and
``mpc_robust`` do on fig22). No re-tuning of a linear model fixes a sign it does not have, so the
controller watches for that signature itself and hands the weld over to the paper's law:

* **the signature**: the measured probe temperature at or above the recipe's ``[cell]
  soften_onset_degC`` (the softening's own description, the one the simulator applies), and
  over the last :attr:`SofteningRule.window_s` the measured force fell by more than
  :attr:`SofteningRule.fall_windows` force quality windows (``[weld] F_window_N``) while z*
  did not retreat (its plunge by the recipe's model, ``K_F * dz*``, at least
  :attr:`SofteningRule.plunge_windows` windows). A linear model says that force cannot fall
  without z* backing off (beyond the ringing of a step, which is below the onset on every
  nominal run); past the onset it is the softening's first sign. It fires before the plunge:
  waiting for the weld verdict's runaway signature itself (:mod:`fswmpc.verdict`, the plunge
  and the fall both 2 windows over 2 s) at half its size fired on the hot plant's fig22 at
  6.45 s, when the verdict's window already held a runaway (2.8 windows, the step's own move
  counted in).
* **the hand-over**: the paper's integral law taken over mid-runaway keeps plunging too (the
  force is still low, its integral still rising), so z* first backs off at the rate limit to
  the shallowest command of the last :attr:`SofteningRule.backoff_s` (where the plunge into the
  softening started: on the hot plant's fig22 the z* before the force step), then the law runs
  from there, its integrators tracking the applied commands (bumpless). Backing off only to the
  shallowest z* of the detection window (1 s) left the tool at the onset on that plant, and the
  law's integral plunged it back into the softening. The hand-over
  lasts for the rest of the weld: the MPC that ran into the softening would run into it again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fswmpc.recipe import Recipe


@dataclass(frozen=True)
class SofteningRule:
    """The thresholds of the softening check (module docstring)."""

    #: s, the plunge and the force fall are measured over this long
    window_s: float = 1.0
    #: the measured force must fall by more than this many ``[weld] F_window_N``
    fall_windows: float = 1.0
    #: ... while z* plunges by at least this many (``K_F * dz*``; 0: z* did not retreat)
    plunge_windows: float = 0.0
    #: degC, the probe temperature must be at least the soften onset plus this
    above_onset_degC: float = 0.0
    #: s, z* backs off to its shallowest command over this long before the detection (at least window_s)
    backoff_s: float = 2.0
    #: s, z* waits this long at the back-off before the law integrates again
    hold_s: float = 2.0


@dataclass(frozen=True)
class Handover:
    """A hand-over decided by the check: when, why, and where z* backs off to."""

    t_s: float
    z_backoff_mm: float  # the controller's own part of z* (less the feedforward)
    reason: str


class SofteningWatch:
    """The softening check over the last ``window_s`` of one weld (module docstring)."""

    def __init__(self, recipe: Recipe, Ts: float, rule: SofteningRule | None = None):
        self.rule = rule or SofteningRule()
        self.K_F = recipe.model.K_F
        self.onset = recipe.material.soften_onset_degC
        self.fall_N = self.rule.fall_windows * recipe.weld.F_window_N
        self.plunge_N = self.rule.plunge_windows * recipe.weld.F_window_N
        self.n = max(1, int(round(self.rule.window_s / Ts)))
        self.size = max(self.n, int(round(self.rule.backoff_s / Ts))) + 1  # ring buffers' length
        self._z = np.full(self.size, np.nan)  # whole z* applied before each measurement
        self._z_own = np.full(self.size, np.nan)  # its own part (less the feedforward)
        self._F = np.full(self.size, np.nan)  # measured force
        self._i = 0

    def reset(self) -> None:
        self._z[:] = np.nan
        self._z_own[:] = np.nan
        self._F[:] = np.nan
        self._i = 0

    def update(
        self, t_s: float, z_mm: float, z_own_mm: float, F_N: float, T_probe_degC: float, valid: bool
    ) -> Handover | None:
        """Record one period (z* applied so far, the force and probe temperature measured now) and say
        whether the signature is there. An invalid sensor leaves a gap that no window spans."""
        i = self._i % self.size
        self._i += 1
        if not valid:
            self._z[i] = self._z_own[i] = self._F[i] = np.nan
            return None
        self._z[i], self._z_own[i], self._F[i] = z_mm, z_own_mm, F_N
        if T_probe_degC < self.onset + self.rule.above_onset_degC:
            return None
        j = (i - self.n) % self.size  # n periods ago
        plunge_N = self.K_F * (z_mm - self._z[j])
        fall_N = self._F[j] - F_N
        if not (fall_N > self.fall_N and plunge_N >= self.plunge_N):  # NaN (a gap in the window) never fires
            return None
        z_back = float(np.nanmin(self._z_own))
        if not math.isfinite(z_back):
            return None
        reason = (
            f"softening at {T_probe_degC:.1f} degC (onset {self.onset:g}): the force fell {fall_N:.0f} N "
            f"within {self.rule.window_s:g} s while z* moved {plunge_N / self.K_F:+.2f} mm"
        )
        return Handover(float(t_s), z_back, reason)
