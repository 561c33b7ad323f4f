"""An independent step-test cell for the identification tests: equations (7)-(8) at 1 kHz.

Deliberately not fswmpc's simulator: each block of (7)-(8) is discretised
here by scipy's exact zero-order hold at 1 ms, its delay is a whole number of
1 ms samples (exact), and the commands reach the process at once (no robot
tick, no link latency). The sensors add ripple at the spindle frequency
(+-6 degC probe, +-3 degC shoulder, +-750 N) and white noise, and are
written as a lab's DAQ would: every stream at one rate in one file, or each
at its own rate (thermocouples 333 Hz, dynamometer 2500 Hz, commands when
they change) with empty cells.

The whole-cell delay that fswmpc reports is the process delay plus half a
revolution: the revolution average that the controller (and so the fit)
sees lags by that much (:func:`whole_cell_delays`).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from scipy.signal import cont2discrete

#: Three plants that differ from Table 1 and from each other (delays 0.2-0.5 s, fn 0.5-1.2 Hz).
PARAMETER_SETS = {
    "fast_stiff": dict(
        Kp_T=0.05, tau_T=0.10, Td_T=0.25, Kp_W=0.3, K_F=700.0, tau_z=0.06, zeta=0.30, fn_hz=1.1, Td_F=0.20, Kp_Z=0.0
    ),
    "slow_soft": dict(
        Kp_T=0.03, tau_T=0.20, Td_T=0.45, Kp_W=0.6, K_F=400.0, tau_z=0.08, zeta=0.15, fn_hz=0.55, Td_F=0.50, Kp_Z=0.002
    ),
    "mid": dict(
        Kp_T=0.045, tau_T=0.06, Td_T=0.35, Kp_W=0.4, K_F=900.0, tau_z=0.04, zeta=0.40, fn_hz=0.8, Td_F=0.30, Kp_Z=-0.002
    ),
}
RPM_OP, Z_OP, T_OP, F_OP = 2000.0, 10.5, 550.0, 4000.0
DT = 1e-3


def whole_cell_delays(p: dict) -> dict:
    """Td_T, Td_F as fswmpc reports them: process delay + half a revolution at the operating speed."""
    half_rev = 0.5 * 60.0 / RPM_OP
    return {"Td_T": p["Td_T"] + half_rev, "Td_F": p["Td_F"] + half_rev}


def step_program(p: dict, rpm_step: float = 180.0, z_step: float = 0.6, n_rpm: int = 12, n_z: int = 14, seed: int = 0):
    """Command change times and values: a speed train (+A, 0, -A, 0, ...) then a z* train.

    Step times are off any 20 Hz grid (random offsets), as a hand-run test is.
    """
    rng = np.random.default_rng(seed + 1000)
    wn_zeta = 2 * math.pi * p["fn_hz"] * p["zeta"]
    hold_w = max(1.5, p["Td_T"] + 5 * p["tau_T"] + 0.6)
    hold_z = p["Td_F"] + 1.5 / wn_zeta
    last_z = max(p["Td_F"] + 3.0 / wn_zeta + 1.0, 4.5)
    levels = (1.0, 0.0, -1.0, 0.0)
    t = 2.0
    rpm_changes, z_changes = [(0.0, RPM_OP)], [(0.0, Z_OP)]
    for i in range(n_rpm):
        t += float(rng.uniform(0.0, 0.1))
        rpm_changes.append((round(t, 3), RPM_OP + (levels[i % 4] if i < n_rpm - 1 else 0.0) * rpm_step))
        t += hold_w
    for i in range(n_z):
        t += float(rng.uniform(0.0, 0.1))
        last = i == n_z - 1
        z_changes.append((round(t, 3), Z_OP + (0.0 if last else levels[i % 4]) * z_step))
        t += last_z if last else hold_z
    return rpm_changes, z_changes, t


def simulate_cell(p: dict, seed: int = 0, **program) -> dict:
    """1 kHz signals of the cell: t, rpm_cmd, z_cmd_mm, T, F (process, deviations added to the op), angle."""
    rpm_changes, z_changes, duration = step_program(p, seed=seed, **program)
    n = int(round(duration / DT))
    t = np.arange(n) * DT
    w = _held(rpm_changes, t)
    z = _held(z_changes, t)
    wn = 2 * math.pi * p["fn_hz"]
    # temperature block Kp_T / (tau_T s + 1); force block K_F wn^2 (tau_z s + 1)^2 / (s^2 + 2 zeta wn s + wn^2)
    T_blk = cont2discrete(
        (np.array([[-1.0 / p["tau_T"]]]), np.array([[p["Kp_T"] / p["tau_T"]]]), np.eye(1), np.zeros((1, 1))), DT, "zoh"
    )
    gain = p["K_F"] * wn**2
    tz = p["tau_z"]
    num = gain * np.array([tz**2, 2 * tz, 1.0])
    a1, a0 = 2 * p["zeta"] * wn, wn**2
    d = num[0]
    # controllable canonical form of (num - d * den) / den + d
    Ac = np.array([[0.0, 1.0], [-a0, -a1]])
    Bc = np.array([[0.0], [1.0]])
    Cc = np.array([[num[2] - d * a0, num[1] - d * a1]])
    F_blk = cont2discrete((Ac, Bc, Cc, np.array([[d]])), DT, "zoh")
    AT, BT = float(T_blk[0][0, 0]), float(T_blk[1][0, 0])
    AF, BF, CF, DF = F_blk[0], F_blk[1][:, 0], F_blk[2][0], float(F_blk[3][0, 0])
    mT, mF = int(round(p["Td_T"] / DT)), int(round(p["Td_F"] / DT))
    uT = np.zeros(n)  # coupled block inputs (deviations)
    uF = np.zeros(n)
    T = np.zeros(n)
    F = np.zeros(n)
    xT, xF = 0.0, np.zeros(2)
    dw, dz = w - RPM_OP, z - Z_OP
    Kp_W, Kp_Z = p["Kp_W"], p["Kp_Z"]
    for k in range(n):
        inT = uT[k - mT] if k >= mT else 0.0
        inF = uF[k - mF] if k >= mF else 0.0
        T[k] = xT
        F[k] = CF @ xF + DF * inF
        xT = AT * xT + BT * inT
        xF = AF @ xF + BF * inF
        uT[k] = dw[k] + Kp_W * F[k]
        uF[k] = dz[k] + Kp_Z * T[k]
    angle = np.cumsum(w) * (2 * math.pi / 60.0 * DT)
    return {"t": t, "rpm": w, "z": z, "T": T + T_OP, "F": F + F_OP, "angle": angle}


def _held(changes: list[tuple[float, float]], t: np.ndarray) -> np.ndarray:
    times = np.array([c[0] for c in changes])
    values = np.array([c[1] for c in changes])
    return values[np.searchsorted(times, t + 1e-9, side="right") - 1]


def _sensors(sig: dict, times: np.ndarray, rng: np.random.Generator) -> dict:
    """Probe, shoulder [degC] and force [N] at ``times``: process + ripple + white noise."""
    T = np.interp(times, sig["t"], sig["T"])
    F = np.interp(times, sig["t"], sig["F"])
    th = np.interp(times, sig["t"], sig["angle"])
    n = len(times)
    return {
        "T_probe_degC": T + 6.0 * np.sin(th + 0.3) + rng.normal(0, 0.5, n),
        "T_shoulder_degC": T - 25.0 + 3.0 * np.sin(th + 0.9) + rng.normal(0, 0.5, n),
        "F_N": F + 750.0 * np.sin(th + 1.7) + rng.normal(0, 40.0, n),
    }


def write_uniform(sig: dict, path: Path, rate_hz: float = 500.0, seed: int = 0) -> Path:
    """Every column on every row at ``rate_hz`` (raw sensor samples, commands as applied)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, sig["t"][-1], 1.0 / rate_hz)
    sens = _sensors(sig, t, rng)
    k = np.searchsorted(sig["t"], t + 1e-9, side="right") - 1
    cols = {
        "t_s": t,
        "rpm_cmd": sig["rpm"][k],
        "z_cmd_mm": sig["z"][k],
        **sens,
        "rpm_actual": sig["rpm"][k],
    }
    _write(path, cols, [np.ones(len(t), bool)] * len(cols))
    return path


def write_multirate(sig: dict, path: Path, seed: int = 0, tc_hz: float = 333.0, f_hz: float = 2500.0) -> Path:
    """Each stream at its own rate, empty cells elsewhere: thermocouples, dynamometer, torque, commands on change.

    333 Hz is not a whole number of samples per 2500 Hz tick: the rows are not
    uniform. The spindle torque (5 Hz, as over Modbus) is read and checked,
    not fitted.
    """
    rng = np.random.default_rng(seed)
    end = sig["t"][-1]
    t_tc = np.arange(0.0, end, 1.0 / tc_hz)
    t_f = np.arange(0.0, end, 1.0 / f_hz)
    t_q = np.arange(0.0, end, 0.2)
    # commands logged when they change (the DAQ's event log), and at the start
    changed = (np.diff(sig["rpm"]) != 0) | (np.diff(sig["z"]) != 0)
    t_cmd = np.concatenate([[0.0], sig["t"][1:][changed]])
    t = np.unique(np.round(np.concatenate([t_tc, t_f, t_q, t_cmd]), 7))  # rows: every stream's instants
    tc, f = _sensors(sig, t_tc, rng), _sensors(sig, t_f, rng)
    k = np.searchsorted(sig["t"], t_cmd + 1e-9, side="right") - 1
    streams = {
        "rpm_cmd": (t_cmd, sig["rpm"][k]),  # both commands at every change of either
        "z_cmd_mm": (t_cmd, sig["z"][k]),
        "T_probe_degC": (t_tc, tc["T_probe_degC"]),
        "T_shoulder_degC": (t_tc, tc["T_shoulder_degC"]),
        "F_N": (t_f, f["F_N"]),
        "torque_Nm": (t_q, 40.0 + 0.01 * (np.interp(t_q, sig["t"], sig["rpm"]) - RPM_OP)),
    }
    cols = {"t_s": t}
    have = [np.ones(len(t), bool)]
    for c, (times, values) in streams.items():
        i = np.searchsorted(t, np.round(times, 7))
        cols[c] = np.full(len(t), np.nan)
        cols[c][i] = values
        have.append(np.zeros(len(t), bool))
        have[-1][i] = True
    _write(path, cols, have)
    return path


def _write(path: Path, cols: dict, have: list[np.ndarray]) -> None:
    names = list(cols)
    arrays = [cols[c] for c in names]
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for k in range(len(arrays[0])):
            w.writerow([f"{a[k]:.6f}" if h[k] else "" for a, h in zip(arrays, have, strict=True)])


def write_streams(sig: dict, directory: Path, stem: str, seed: int = 0) -> list[Path]:
    """One file per stream group: commands on change, thermocouples 333 Hz, dynamometer 2500 Hz."""
    rng = np.random.default_rng(seed)
    end = sig["t"][-1]
    t_tc, t_f = np.arange(0.0, end, 1.0 / 333.0), np.arange(0.0, end, 1.0 / 2500.0)
    change = np.concatenate([[0], np.flatnonzero((np.diff(sig["rpm"]) != 0) | (np.diff(sig["z"]) != 0)) + 1])
    tc, f = _sensors(sig, t_tc, rng), _sensors(sig, t_f, rng)
    files = {
        "commands": {"t_s": sig["t"][change], "rpm_cmd": sig["rpm"][change], "z_cmd_mm": sig["z"][change]},
        "thermocouples": {"t_s": t_tc, "T_probe_degC": tc["T_probe_degC"], "T_shoulder_degC": tc["T_shoulder_degC"]},
        "dynamometer": {"t_s": t_f, "F_N": f["F_N"]},
    }
    paths = []
    for part, cols in files.items():
        path = Path(directory) / f"{stem}_{part}.csv"
        _write(path, cols, [np.ones(len(cols["t_s"]), bool)] * len(cols))
        paths.append(path)
    return paths


def write_examples(directory: Path) -> None:
    """The small example logs of docs/logs.md: 0.8 s of the "mid" cell around a z* step, each form."""
    p = PARAMETER_SETS["mid"]
    sig = simulate_cell(p, seed=5, n_rpm=2, n_z=2)
    k0 = int(np.flatnonzero(np.diff(sig["z"]) != 0)[0])
    cut = {key: v[k0 - 150 : k0 + 650] for key, v in sig.items()}
    cut["t"] = cut["t"] - cut["t"][0]
    directory = Path(directory)
    write_uniform(cut, directory / "uniform_500hz.csv", seed=5)
    write_multirate(cut, directory / "multirate_empty_cells.csv", seed=5)
    write_streams(cut, directory, "streams", seed=5)
