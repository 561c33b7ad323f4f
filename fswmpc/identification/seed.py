"""Seeding the fit: delay and shape grids with the gains solved linearly.

The output-error criterion has local minima in the delays and the force
resonance; grids over (delay, tau_T) for the temperature block and (delay,
fn, zeta) for the force block, each with its direct and coupling gains solved
by linear least squares, start the fit near the global one. A grid delay is a
shift of one response computed at half the row period.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from fswmpc.identification.params import PARAM_NAMES, TD_MAX_S, theta_of
from fswmpc.identification.problem import LogData, demeaned
from fswmpc.identification.response import block_filter
from fswmpc.identification.timing import robot_hold
from fswmpc.recipe import ModelParams


def _shifted(y: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Rows: y delayed by each of ``shifts`` >= 0 samples (zeros before: the cell at rest)."""
    pad = np.concatenate([np.zeros(int(np.max(shifts))), y])
    idx = np.arange(len(y))[None, :] - shifts[:, None] + int(np.max(shifts))
    return pad[idx]


def _grid_block(datas: list[LogData], kind: str, m: ModelParams, td_grid: np.ndarray) -> np.ndarray:
    """RSS[log, phase, delay] of one block shape, gains and offsets solved linearly.

    The unit response (and the coupling response to the other measured output)
    is computed once at half the log period without delay; a grid delay is a
    shift. Phases beyond a log's robot hold are +inf.
    """
    n_ph = max(d.timing.hold for d in datas)
    out = np.full((len(datas), n_ph, len(td_grid)), np.inf)
    for i, d in enumerate(datas):
        h = 0.5 * d.timing.period_s
        W = d.timing.window_s
        b, a = block_filter(kind, m, h, 0.0)
        bw, aw = block_filter(kind, m, h, 0.5 * W, W)
        y = d.yT if kind == "T" else d.yF
        other = d.yF - d.yF[0] if kind == "T" else d.yT - d.yT[0]
        Y = demeaned(y, d.segs)
        cpl_shift = np.maximum(np.round((td_grid - d.timing.io_delay_s) / h).astype(int), 0)
        C = _demeaned_rows(_shifted(lfilter(b, a, np.repeat(other, 2)), cpl_shift)[:, ::2], d.segs)
        ext_shift = np.round((td_grid - d.timing.hold_shift_s - 0.5 * W) / h).astype(int)
        ext_shift = np.maximum(ext_shift, 0)
        for p in range(d.timing.hold):
            u = robot_hold(d.w if kind == "T" else d.z, d.timing.hold, p)
            E = _demeaned_rows(_shifted(lfilter(bw, aw, np.repeat(u, 2)), ext_shift)[:, ::2], d.segs)
            ee, ec, cc = (
                np.einsum("ij,ij->i", E, E),
                np.einsum("ij,ij->i", E, C),
                np.einsum("ij,ij->i", C, C),
            )
            ey, cy, yy = E @ Y, C @ Y, float(Y @ Y)
            det = ee * cc - ec**2
            ok = det > 1e-12 * np.maximum(ee * cc, 1e-300)
            g1 = np.where(ok, (cc * ey - ec * cy) / np.where(ok, det, 1.0), ey / np.maximum(ee, 1e-300))
            g2 = np.where(ok, (ee * cy - ec * ey) / np.where(ok, det, 1.0), 0.0)
            out[i, p] = yy - g1 * ey - g2 * cy
    return out


def _demeaned_rows(X: np.ndarray, segs: list[tuple[int, int]]) -> np.ndarray:
    return np.concatenate([X[:, a:b] - X[:, a:b].mean(axis=1, keepdims=True) for a, b in segs], axis=1)


def _pooled_gains(datas: list[LogData], kind: str, m: ModelParams, Td: float) -> np.ndarray:
    """(direct gain, coupling gain) of one block at delay Td, pooled over logs (exact filters)."""
    Xs, Ys = [], []
    for d in datas:
        h = d.timing.period_s
        b, a = block_filter(kind, m, h, Td - d.timing.hold_shift_s, d.timing.window_s)
        bc, ac = block_filter(kind, m, h, max(Td - d.timing.io_delay_s - 0.5 * h, 0.0))
        u = robot_hold(d.w if kind == "T" else d.z, d.timing.hold, d.phase)
        other = d.yF - d.yF[0] if kind == "T" else d.yT - d.yT[0]
        Xs.append(np.column_stack([demeaned(lfilter(b, a, u), d.segs), demeaned(lfilter(bc, ac, other), d.segs)]))
        Ys.append(demeaned(d.yT if kind == "T" else d.yF, d.segs))
    coef, *_ = np.linalg.lstsq(np.vstack(Xs), np.concatenate(Ys), rcond=None)
    return coef


def delay_grid(datas: list[LogData], prior: ModelParams, lo: np.ndarray) -> np.ndarray:
    h = 0.5 * min(d.timing.period_s for d in datas)
    td_max = min(TD_MAX_S, max(2.0, 3.0 * max(prior.Td_T, prior.Td_F)))
    return np.arange(math.ceil(lo[PARAM_NAMES.index("Td_T")] / h), math.floor(td_max / h) + 1) * h


def initial_guess(
    datas: list[LogData], prior: ModelParams, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, tuple[ModelParams, ModelParams]]:
    """Seed the fit (and each log's robot phase) from grids; gains by linear least squares.

    Temperature: delay x tau_T. Force: delay x fn x zeta (tau_z from the base
    recipe). Each log's robot phase is the one both outputs fit best. Returns
    the seed and the best (temperature, force) block shapes.
    """
    td_grid = delay_grid(datas, prior, lo)
    tau_grid = np.geomspace(0.01, 2.0, 10)
    fn_grid = np.geomspace(0.15, min(5.0, 0.9 * hi[PARAM_NAMES.index("fn_hz")]), 11)
    zeta_grid = (0.06, 0.12, 0.2, 0.35, 0.6, 1.0)
    shapes_T = [prior.replace(tau_T=float(tau)) for tau in tau_grid]
    shapes_F = [prior.replace(fn_hz=float(fn), zeta=float(z)) for fn in fn_grid for z in zeta_grid]
    rss_T = np.array([_grid_block(datas, "T", m, td_grid) for m in shapes_T])  # [shape, log, phase, delay]
    rss_F = np.array([_grid_block(datas, "F", m, td_grid) for m in shapes_F])
    sT2 = max(np.min(rss_T), 1e-300)
    sF2 = max(np.min(rss_F), 1e-300)
    for i, d in enumerate(datas):
        per_phase = rss_T[:, i].min(axis=(0, 2)) / sT2 + rss_F[:, i].min(axis=(0, 2)) / sF2
        d.phase = int(np.argmin(per_phase))
    idx = [d.phase for d in datas]
    tot_T = sum(rss_T[:, i, p, :] for i, p in enumerate(idx))  # [shape, delay]
    tot_F = sum(rss_F[:, i, p, :] for i, p in enumerate(idx))
    sT, jT = np.unravel_index(np.argmin(tot_T), tot_T.shape)
    sF, jF = np.unravel_index(np.argmin(tot_F), tot_F.shape)
    mT, TdT = shapes_T[sT], float(td_grid[jT])
    mF, TdF = shapes_F[sF], float(td_grid[jF])
    gT = _pooled_gains(datas, "T", mT, TdT)
    gF = _pooled_gains(datas, "F", mF, TdF)
    Kp_T = gT[0] if gT[0] > 0 else prior.Kp_T
    K_F = gF[0] if gF[0] > 0 else prior.K_F
    seed = prior.replace(
        Kp_T=float(Kp_T),
        tau_T=mT.tau_T,
        Td_T=TdT,
        Kp_W=float(gT[1] / Kp_T),
        K_F=float(K_F),
        zeta=mF.zeta,
        fn_hz=mF.fn_hz,
        Td_F=TdF,
        Kp_Z=float(gF[1] / K_F),
    )
    theta = theta_of(seed)
    span = np.where(np.isfinite(hi - lo), hi - lo, np.abs(theta) + 1.0)
    return np.clip(theta, lo + 1e-6 * span, hi - 1e-6 * span), (mT, mF)


def tick_scores(
    d: LogData, shapes: tuple[ModelParams, ModelParams], td_grid: np.ndarray, holds: list[int]
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per robot tick ``hold`` (rows): the grid's least (T, F) residual sums per tick phase."""
    out = {}
    keep = d.timing
    for hold in holds:
        d.timing = keep.with_hold(hold)
        rT = _grid_block([d], "T", shapes[0], td_grid)[0].min(axis=1)[:hold]  # [phase]
        rF = _grid_block([d], "F", shapes[1], td_grid)[0].min(axis=1)[:hold]
        out[hold] = (rT, rF)
    d.timing = keep
    return out
