"""Which draws of a batch the supervisor provably lets through untouched, all draws at once.

Replaying the real :class:`fswmpc.runtime.supervisor.Supervisor` over a draw's record
(:func:`fswmpc.batch.supervision.observed_decisions`) costs more than simulating the draw: its
analytical redundancy (:mod:`fswmpc.runtime.redundancy`) runs a 17-state model and tests two
sliding windows in Python every period. Most draws of a sweep never meet a rule, and for them
the replay only confirms an empty record. This screen settles those draws in numpy.

Why it is exact: while every period's decision is ``continue``, the sensors were usable in
every period, so the supervisor's state (accepted values, the model's inputs and coupling, the
windows) follows the record alone, the same in every draw up to its values. The screen computes
on that path, for every draw and period, each condition that can lead any rule to act in the
simulated cell (a ceiling, a following error, a frozen or jumping reading, the degradation's
temperature, the residual, stuck, shoulder and applied tests), without the hold times that
would make a violation count. A draw none of them touch decides ``continue`` in every period
(by induction over the periods: the first non-``continue`` one would need a condition on the
path). Every other draw, and every batch whose draws do not share the supervisor's model and
settings, goes to the exact replay. The model's outputs here are batched products, not the
replay's per-draw ones, so the residual tests are flagged within :data:`SLACK` of their bounds:
a draw that close is replayed rather than judged on round-off.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from fswmpc.models.simulated_cell import softening_factor
from fswmpc.recipe import Recipe
from fswmpc.runtime.redundancy import APPLIED_TOL_MM, APPLIED_TOL_RPM, AnalyticalRedundancy

#: Columns of the record the supervisor reads, each (periods, N).
COLUMNS = ("t_s", "T_probe_degC", "T_shoulder_degC", "F_N", "rpm_applied", "z_applied_mm", "rpm_cmd", "z_cmd_mm")
#: The safety table's rules (:data:`fswmpc.runtime.safety.RULES`) as the screen sees them: those it
#: tests, those the simulated cell's I/O cannot raise (its robot and drive always answer, follow
#: and acknowledge), those of the loop rather than the supervisor's check (a controller's
#: degradation arrives as ``degraded``). A new rule belongs to one of them before the screen
#: may pass a draw (a test holds the three to the table).
SCREENED_RULES = ("S01", "R05", "R06", "P01", "P02", "P03", "P04", "P05", "P06", "P07", "P08", "P09", "P10", "C01")
SIMULATED_IO_NEVER = ("R01", "R02", "R03", "R04", "D01", "D02", "D03", "D04")
LOOP_RULES = ("S02", "S03", "S04", "S05", "C02", "C03")
#: A residual test within this of its bound (relative to the bound's size, plus one unit of the
#: output: degC or N) counts as met, so round-off never decides a draw.
SLACK = 1e-6


def _shared(recipes: Sequence[Recipe]) -> bool:
    """The draws' supervisors are one: the same rules, model, tolerances, material and timing."""
    r0 = recipes[0]

    def key(r: Recipe) -> tuple:
        c = r.cell
        return (r.supervisor, r.model, r.uncertainty, r.material, r.limits, r.control_period_s, c.link_latency_s)

    try:
        k0 = key(r0)
        return all(r is r0 or key(r) == k0 for r in recipes[1:]) and all(
            r.cell.robot_rate_hz == r0.cell.robot_rate_hz for r in recipes
        )
    except (TypeError, ValueError):  # something without a plain equality: no shortcut
        return False


def _sliding(x: np.ndarray, n: int, how) -> np.ndarray:
    """``how`` (np.max / np.min) over the last ``n`` rows ending at each row from n-1 on, (K-n+1, N)."""
    return how(sliding_window_view(x, n, axis=0), axis=-1)


def quiet_draws(recipes: Sequence[Recipe], cols: dict[str, np.ndarray], degraded: Sequence) -> np.ndarray:
    """(N,) bool: the supervisor (observe mode) decides ``continue`` in every period of draw i.

    ``cols``: the record's :data:`COLUMNS`, (periods, N); ``degraded[i]``: (period, why) at which
    the paper's law took over in draw i, or None. False means "replay it", not "it acts".
    """
    t, T, Tsh, F, rpm, z, rpm_cmd, z_cmd = (np.asarray(cols[c], float) for c in COLUMNS)
    K, N = T.shape
    quiet = np.array([d is None for d in degraded], bool)  # a controller's degradation is reported
    if K < 2 or not _shared(recipes):
        return np.zeros(N, bool)
    r0 = recipes[0]
    p, L = r0.supervisor, r0.limits
    ar = AnalyticalRedundancy(r0)
    Ts = ar.Ts
    if p.drive_stale_s < 0.0 or not np.all(np.round(np.diff(t[:, 0]) / Ts) == 1.0):
        return np.zeros(N, bool)  # a cell whose drive is always stale, or skipped periods: replay
    values = (T, Tsh, F, rpm, z, rpm_cmd, z_cmd)
    quiet &= np.all([np.isfinite(v).all(axis=0) for v in values], axis=0)
    # arm (rule S01) at the first period: the drive turning, the readings inside their ranges
    quiet &= (rpm[0] > 0.0) & (F[0] >= p.F_min_N) & (F[0] <= p.F_max_N) & (T[0] < p.T_max_degC)
    # ceilings P01-P03 and the degradation P04 (its cap is set the first time T exceeds T_degrade)
    quiet &= ~np.any((F > p.F_max_N) | (F < p.F_min_N) | (T > p.T_max_degC) | (T > p.T_degrade_degC), axis=0)
    # what was sent last period: at the start the applied, bounded (the loop's start)
    rpm_sent = np.vstack([np.clip(rpm[:1], L.rpm_min, L.rpm_max), rpm_cmd[:-1]])
    z_sent = np.vstack([np.clip(z[:1], L.z_min_mm, L.z_max_mm), z_cmd[:-1]])
    # following errors R05 (any, however short)
    quiet &= ~np.any((np.abs(z_sent - z) > p.z_follow_mm) | (np.abs(rpm_sent - rpm) > p.rpm_follow), axis=0)
    # frozen (P06: a bit-identical average on consecutive periods) and jumps (P05, from the last period)
    for x in (T, Tsh, F):
        quiet &= ~np.any(x[1:] == x[:-1], axis=0)
    quiet &= ~np.any((np.abs(F[1:] - F[:-1]) > p.F_jump_N) | (np.abs(T[1:] - T[:-1]) > p.T_jump_degC), axis=0)
    quiet &= _redundancy_quiet(ar, T, Tsh, F, rpm, z, rpm_sent, z_sent)
    return quiet


def _model_outputs(ar: AnalyticalRedundancy, T, F, rpm, z) -> np.ndarray:
    """The redundancy model's expected (T, F) of every draw and period, (2, K, N), on the all-usable path."""
    K, N = T.shape
    A, B, C = ar.model.A, ar.model.B, ar.model.C
    # inputs set at period k, applied from period k+1: applied less the start, plus the measured coupling
    U = np.stack([rpm - rpm[0] + ar._Kp_W * (F - F[0]), z - z[0] + ar._Kp_Z * (T - T[0])], axis=-1)  # (K, N, 2)
    UB = U @ B.T  # (K, N, nx)
    X = np.zeros((N, A.shape[0]))
    Y = np.empty((K, N, 2))
    Y[0] = 0.0  # the model starts at its origin, its input zero
    for k in range(1, K):
        X = X @ A.T + UB[k - 1]
        Y[k] = X @ C.T
    Y = np.moveaxis(Y, -1, 0) + np.stack([T[0], F[0]])[:, None, :]
    mat = ar.recipe.material
    soft = softening_factor(T, mat.soften_onset_degC, mat.solidus_degC, mat.soften_depth)
    soft0 = softening_factor(T[0], mat.soften_onset_degC, mat.solidus_degC, mat.soften_depth)
    Y[1] = Y[1] * (soft / soft0)
    return Y


def _redundancy_quiet(ar: AnalyticalRedundancy, T, Tsh, F, rpm, z, rpm_sent, z_sent) -> np.ndarray:
    """(N,) bool: none of the redundancy's tests (P08-P10, R06) is near a violation in any period."""
    K, N = T.shape
    quiet = np.ones(N, bool)
    b, nW = ar.bounds, ar._nW
    n = nW + max(ar._nd) + 1  # the windows' length (AnalyticalRedundancy.start)
    Y = _model_outputs(ar, T, F, rpm, z)
    tests = (
        (T, Y[0], b.gain_T, b.allow_T_degC, b.flat_T_degC, b.stuck_T_degC, ar._nd[0]),
        (F, Y[1], b.gain_F, b.allow_F_N, b.flat_F_N, b.stuck_F_N, ar._nd[1]),
    )
    if K >= n:
        for meas, model, gain, allow, band, least, nd in tests:
            k = slice(n - 1, K)  # the periods with a full window
            change = np.abs((meas[k] - meas[n - 1 - nW : K - nW]) - (model[k] - model[n - 1 - nW : K - nW]))
            R_W = _sliding(model, n, np.max) - _sliding(model, n, np.min)
            R_d = _sliding(np.abs(model[nd:] - model[:-nd]), n - nd, np.max)
            recent = meas[n - 1 - nW :]
            flat = _sliding(recent, nW + 1, np.max) - _sliding(recent, nW + 1, np.min)
            bound = gain * R_W + 2.0 * R_d + allow
            moved = (1.0 - gain) * R_W - 2.0 * R_d
            slack = SLACK * (1.0 + np.abs(bound))
            drifts = change - bound > -slack
            stuck = (flat <= band + slack) & (moved >= least - SLACK * (1.0 + np.abs(least)))
            quiet &= ~np.any(drifts | stuck, axis=0)
    if K > nW:  # P09: the probe - shoulder difference over the window
        d = T - Tsh
        quiet &= ~np.any(np.abs(d[nW:] - d[:-nW]) > b.shoulder_degC, axis=0)
    m = ar._nlag
    if K >= m:  # R06: the applied command is one of those sent within the lag
        match = np.zeros((K - m + 1, N), bool)
        for j in range(m):
            rs, zs = rpm_sent[m - 1 - j : K - j], z_sent[m - 1 - j : K - j]
            match |= (np.abs(rs - rpm[m - 1 :]) <= APPLIED_TOL_RPM) & (np.abs(zs - z[m - 1 :]) <= APPLIED_TOL_MM)
        quiet &= match.all(axis=0)
    return quiet
