"""System identification of equations (7)-(8) from step-test logs.

The paper fitted Table 1 from step-response welds (spindle-speed steps with z*
held, z* steps with speed held); every other cell needs the same. This module
fits all ten ``[model]`` parameters by time-domain least squares (output
error): the model is simulated on the logged commands at the log's sample
instants and compared with the logged revolution averages.

How the model meets the log
---------------------------
* **Exact delays.** Each block is discretised by :func:`zoh_delayed` with its
  fractional delay, so the delays are continuous parameters of the fit (no
  delay grid in the final estimate; a grid only seeds it).
* **The cell's timing.** Table 1's delays are the whole cell's (command to
  measurement). The robot applies only every ``hold``-th command (20 Hz
  commands, 10 Hz robot): a step commanded at one parity of the command ticks
  waits ``hold - 1`` periods longer than at the other. The fit applies the same
  hold to the logged commands, with the robot's tick phase found from the data,
  and gives the mean delay, the one Table 1 and the controllers use. Without
  this a single delay fitted to steps of both parities would smear them into a
  longer time constant.
* **The couplings.** Kp_W F enters the temperature block and Kp_Z T the force
  block. In the cell the coupling runs between process signals, inside the
  link, robot and revolution-average latencies, so its path is shorter than
  Td_T + Td_F by those latencies (``io_delay_s``); the fit models that. The
  coupled response is solved by fixed-point iteration over the whole log
  (exact: the loop holds a delay, so each pass fixes a longer prefix).
* **The revolution average.** The logged signals are means over the last
  spindle revolution; the model output is the same mean (exact, by an
  integrator appended to each block), which also makes the sampled response,
  and so the criterion, smooth in the delays.
* **Ripple and noise.** What is left of the ripple at spindle frequency after
  the revolution average is zero-mean and fast, so it enters the criterion as
  noise and does not bias the output-error estimate. Outputs are weighted by
  their residual RMS (iterated), per-segment output offsets are projected out
  (so slow drift between steps costs nothing).

Limits of 20 Hz logs (measured on the simulated cell, see the tests): gains,
fn, zeta and the delays come out within a few percent / milliseconds; Table
1's tau_T = 0.04 s, shorter than the 50 ms log period, scatters by about
+-15 % between noise seeds (its interval says so), as does the double-zero
tau_z by up to about 10 %; neither moves the margins of the paper's
controller by more than 0.2 dB / 0.5 deg.

Segments
--------
A segment is a window of one log that enters the criterion. By default one
segment per step (or group of steps less than ``MIN_PLATEAU_S`` apart),
starting ``PRE_S`` before it; they can also be given as (t0, t1) windows. Each
log is simulated continuously from the start of its first segment, where the
cell must be at rest.

Confidence intervals
--------------------
95 % intervals from the Jacobian at the optimum (central differences):
cov = s^2 (J^T J)^-1 with the per-segment offsets projected out and s^2 the
weighted residual variance, inflated by (1 + rho) / (1 - rho) for the
residuals' lag-1 autocorrelation rho (residual ripple is not white), and
Student-t quantiles. They describe noise only, not model error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter, ss2tf
from scipy.special import stdtrit

from fswmpc.logformat import WeldLog
from fswmpc.models.discrete import zoh_delayed
from fswmpc.models.process import force_state_space, temperature_state_space
from fswmpc.recipe import ModelParams, Recipe

#: The fitted parameters, named as in the recipe's [model] section.
PARAM_NAMES = ("Kp_T", "tau_T", "Td_T", "Kp_W", "K_F", "tau_z", "zeta", "fn_hz", "Td_F", "Kp_Z")
PARAM_UNITS = {
    "Kp_T": "degC/rpm",
    "tau_T": "s",
    "Td_T": "s",
    "Kp_W": "rpm/N",
    "K_F": "N/mm",
    "tau_z": "s",
    "zeta": "",
    "fn_hz": "Hz",
    "Td_F": "s",
    "Kp_Z": "mm/degC",
}
#: Which logged input must step for each parameter to be identifiable.
NEEDS_INPUT = {
    "rpm_cmd": ("Kp_T", "tau_T", "Td_T", "Kp_Z"),
    "z_cmd_mm": ("K_F", "tau_z", "zeta", "fn_hz", "Td_F", "Kp_W"),
}
#: Which measured output carries each parameter.
NEEDS_OUTPUT = {
    "T": ("Kp_T", "tau_T", "Td_T", "Kp_W"),
    "F": ("K_F", "tau_z", "zeta", "fn_hz", "Td_F", "Kp_Z"),
}
INPUT_UNITS = {"rpm_cmd": "rpm", "z_cmd_mm": "mm"}

#: A segment starts this long before its step [s] (the level before the step).
PRE_S = 1.0
#: Steps closer than this [s] share one segment.
MIN_PLATEAU_S = 1.0
#: A step counts if its predicted response is this many noise standard deviations.
MIN_STEP_SNR = 5.0
#: An output holding one exact value for this long [s] is taken as saturated.
FLAT_S = 1.0
#: Largest delay the fit considers [s] (the recipe's bound).
TD_MAX_S = 5.0


class IdentificationError(ValueError):
    """The logs cannot identify some parameters; the message names them and what is missing."""


# ------------------------------------------------------------------ timing
@dataclass(frozen=True)
class CellTiming:
    """The cell's timing as the fit sees it, for one log.

    ``hold``: the robot applies every hold-th command (control rate / robot
    rate when that is a whole number, else 1). ``window_s``: the revolution
    average's window (one revolution at the log's median speed).
    ``io_delay_s``: the part of each whole-cell delay outside the process
    (serial link, mean robot wait, half the window), by which the coupling
    path between T and F is shorter than Td_T + Td_F.
    """

    period_s: float
    hold: int
    window_s: float
    io_delay_s: float

    @property
    def hold_shift_s(self) -> float:
        """Mean extra wait that the explicit hold represents [s]."""
        return 0.5 * (self.hold - 1) * self.period_s


def cell_timing(log: WeldLog, recipe: Recipe) -> CellTiming:
    """Timing of ``log`` on the cell described by ``recipe``'s [cell] section."""
    Ts = log.period_s
    cell = recipe.cell
    ratio = 1.0 / (Ts * cell.robot_rate_hz)
    whole = round(ratio) >= 1 and abs(ratio - round(ratio)) < 0.01 * ratio
    window = 60.0 / float(np.median(log.rpm_cmd))
    io = cell.link_latency_s + 0.5 / cell.robot_rate_hz + 0.5 * window
    return CellTiming(Ts, int(round(ratio)) if whole else 1, window, io)


def robot_hold(u: np.ndarray, hold: int, phase: int) -> np.ndarray:
    """The commands the robot applies: every ``hold``-th one from index ``phase``, held."""
    if hold <= 1:
        return u
    k = np.arange(len(u))
    idx = phase + hold * np.floor_divide(k - phase, hold)
    return u[np.clip(idx, 0, None)]


# ------------------------------------------------------------------ simulation
def _difference_equation(A, B, C, D, h: float, delay: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) in powers of z^-1 of the exact ZOH discretisation with input delay ``delay``."""
    z = zoh_delayed(A, B, C, D, h, delay)
    n = z.Phi.shape[0]
    zero = np.zeros((1, 1))
    num0, den = ss2tf(z.Phi, z.G0, z.C, zero)
    num1, _ = ss2tf(z.Phi, z.G1, z.C, zero)
    b = np.zeros(max(z.m + n + 2, z.m_out + n + 1))
    b[z.m : z.m + n + 1] += num0[0]
    b[z.m + 1 : z.m + n + 2] += num1[0]
    d = float(z.D.ravel()[0])
    if d:
        b[z.m_out : z.m_out + n + 1] += d * den
    return b, den


@lru_cache(maxsize=8192)
def _coeffs_cached(
    kind: str, p1: float, p2: float, p3: float, h: float, delay: float, window: float
) -> tuple[np.ndarray, np.ndarray]:
    if kind == "T":
        A, B, C, D = temperature_state_space(ModelParams(1.0, p1, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0))
    else:
        A, B, C, D = force_state_space(ModelParams(1.0, 1.0, 1.0, 0.0, 0.0, 1.0, p1, p2, p3, 1.0))
    if window <= 0.0:
        return _difference_equation(A, B, C, D, h, delay)
    # Mean over (t - window, t] = (I(t) - I(t - window)) / window with I the integral of the
    # output: the block with an integrator appended, at two delays; the pole at z = 1 cancels.
    n = A.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = A
    Aa[n, :n] = C.ravel()
    Ba = np.vstack([B, D])
    Ca = np.zeros((1, n + 1))
    Ca[0, n] = 1.0
    b1, a1 = _difference_equation(Aa, Ba, Ca, np.zeros((1, 1)), h, delay - 0.5 * window)
    b2, _ = _difference_equation(Aa, Ba, Ca, np.zeros((1, 1)), h, delay + 0.5 * window)
    L = max(len(b1), len(b2))
    bd = (np.pad(b1, (0, L - len(b1))) - np.pad(b2, (0, L - len(b2)))) / window
    return np.cumsum(bd)[:-1], np.cumsum(a1)[:-1]


def block_filter(
    kind: str, m: ModelParams, h: float, delay: float, window: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """lfilter coefficients (b, a) of one unit-gain block of (7) (``"T"``) or (8) (``"F"``).

    Exact ZOH at sample time ``h`` with fractional input delay ``delay`` [s]
    (x+ = Phi x + G0 u(k-m) + G1 u(k-m-1), y = C x + D u(k-m_out) as one
    difference equation, so a whole log is filtered in one call). With
    ``window`` > 0 the output is its mean over the last ``window`` seconds (the
    revolution average), centred so that ``delay`` stays the total delay;
    this also makes the sampled response smooth in the delay.
    """
    if kind == "T":
        key = (float(m.tau_T), 0.0, 0.0)
    else:
        key = (float(m.tau_z), float(m.zeta), float(m.fn_hz))
    return _coeffs_cached(kind, *key, float(h), float(delay), float(window))


def simulate_response(
    m: ModelParams, w: np.ndarray, z: np.ndarray, timing: CellTiming, phase: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(T, F) deviations of model ``m`` at the log's instants for command deviations (w*, z*).

    ``w``, ``z``: logged commands minus their values at the start (rpm, mm), the
    cell at rest before. Row k's output depends on commands up to k-1 only.
    """
    h = timing.period_s
    w_r = robot_hold(np.asarray(w, float), timing.hold, phase)
    z_r = robot_hold(np.asarray(z, float), timing.hold, phase)
    ext = timing.hold_shift_s
    W = timing.window_s
    bT, aT = block_filter("T", m, h, m.Td_T - ext, W)
    bF, aF = block_filter("F", m, h, m.Td_F - ext, W)
    T_ext = m.Kp_T * lfilter(bT, aT, w_r)
    F_ext = m.K_F * lfilter(bF, aF, z_r)
    if m.Kp_W == 0.0 and m.Kp_Z == 0.0:
        return T_ext, F_ext
    # Coupling inside the io latencies; the held coupling signal lags h/2, the delay compensates.
    bTc, aTc = block_filter("T", m, h, max(m.Td_T - timing.io_delay_s - 0.5 * h, 0.0))
    bFc, aFc = block_filter("F", m, h, max(m.Td_F - timing.io_delay_s - 0.5 * h, 0.0))
    gT, gF = m.Kp_T * m.Kp_W, m.K_F * m.Kp_Z
    F = F_ext
    T = T_ext + gT * lfilter(bTc, aTc, F) if gT else T_ext
    if gF == 0.0:
        return T, F
    loop_delay = max(m.Td_T + m.Td_F - 2 * timing.io_delay_s - h, h)
    passes = int(math.ceil(len(w) * h / loop_delay)) + 2
    scale = 1e-11 * (np.max(np.abs(T_ext)) + np.max(np.abs(F_ext)) + 1e-12)
    for _ in range(passes):
        F_new = F_ext + gF * lfilter(bFc, aFc, T)
        T_new = T_ext + gT * lfilter(bTc, aTc, F_new) if gT else T_ext
        change = max(np.max(np.abs(T_new - T)), np.max(np.abs(F_new - F)))
        T, F = T_new, F_new
        if change <= scale:
            break
    return T, F


# ------------------------------------------------------------------ segments
@dataclass(frozen=True)
class StepEvent:
    """A change of one logged command: samples [k0, k1) moved it by ``size`` (rpm or mm)."""

    log: int
    input: str
    k0: int
    k1: int
    t_s: float
    size: float


@dataclass(frozen=True)
class Segment:
    """Samples [k0, k1) of log ``log`` entering the fit, and what steps in it."""

    log: int
    k0: int
    k1: int
    t0_s: float
    t1_s: float
    steps: tuple[StepEvent, ...] = ()

    def as_dict(self) -> dict:
        return {
            "log": self.log,
            "t0_s": self.t0_s,
            "t1_s": self.t1_s,
            "steps": [{"input": e.input, "t_s": e.t_s, "size": e.size} for e in self.steps],
        }


def find_events(u: np.ndarray, t: np.ndarray, name: str, log: int = 0, gap: int = 2) -> list[StepEvent]:
    """Changes of command ``u``; changes at most ``gap`` samples apart form one event (a ramp)."""
    u = np.asarray(u, float)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(u))))
    moving = np.flatnonzero(np.abs(np.diff(u)) > tol) + 1
    events: list[StepEvent] = []
    if len(moving) == 0:
        return events
    start = prev = int(moving[0])
    for k in [*moving[1:].tolist(), None]:
        if k is not None and k - prev <= gap:
            prev = k
            continue
        events.append(StepEvent(log, name, start, prev + 1, float(t[start]), float(u[prev] - u[start - 1])))
        if k is not None:
            start = prev = k
    return events


def noise_std(y: np.ndarray) -> float:
    """Robust noise estimate of a sampled signal: MAD of first differences / sqrt 2."""
    d = np.diff(np.asarray(y, float))
    if len(d) == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def auto_segments(events: list[StepEvent], log: WeldLog, log_index: int) -> list[Segment]:
    """One segment per step, or group of steps closer than MIN_PLATEAU_S, from PRE_S before it."""
    Ts = log.period_s
    n = len(log)
    events = sorted(events, key=lambda e: e.k0)
    groups: list[list[StepEvent]] = []
    plateau = int(round(MIN_PLATEAU_S / Ts))
    for e in events:
        if groups and e.k0 - max(g.k1 for g in groups[-1]) < plateau:
            groups[-1].append(e)
        else:
            groups.append([e])
    pre = int(round(PRE_S / Ts))
    starts = []
    for i, g in enumerate(groups):
        k0 = g[0].k0 - pre
        if i:
            k0 = max(
                k0,
                max(e.k1 for e in groups[i - 1]) + (g[0].k0 - max(e.k1 for e in groups[i - 1])) // 2,
            )
        starts.append(max(k0, 0))
    segs = []
    for i, g in enumerate(groups):
        k0, k1 = starts[i], starts[i + 1] if i + 1 < len(groups) else n
        segs.append(Segment(log_index, k0, k1, float(log.t_s[k0]), float(log.t_s[k1 - 1]), tuple(g)))
    return segs


def given_segments(
    windows: list[tuple[float, float]], events: list[StepEvent], log: WeldLog, log_index: int
) -> list[Segment]:
    """Segments from (t0, t1) windows [s] of ``log``."""
    segs = []
    for t0, t1 in sorted(windows):
        if not t1 > t0:
            raise IdentificationError(f"{log.source}: segment {t0:g}:{t1:g}: the end must be after the start")
        if t1 < log.t_s[0] or t0 > log.t_s[-1]:
            raise IdentificationError(
                f"{log.source}: segment {t0:g}:{t1:g} lies outside the log ({log.t_s[0]:g} .. {log.t_s[-1]:g} s)"
            )
        k0 = int(np.searchsorted(log.t_s, t0, side="left"))
        k1 = int(np.searchsorted(log.t_s, t1, side="right"))
        if segs and k0 < segs[-1].k1:
            raise IdentificationError(f"{log.source}: segment {t0:g}:{t1:g} overlaps the previous one")
        if k1 - k0 < 3:
            raise IdentificationError(f"{log.source}: segment {t0:g}:{t1:g} holds fewer than 3 samples")
        steps = tuple(e for e in events if k0 <= e.k0 < k1)
        segs.append(Segment(log_index, k0, k1, float(log.t_s[k0]), float(log.t_s[k1 - 1]), steps))
    return segs


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted [model] parameter with its 95 % confidence interval."""

    name: str
    value: float
    ci95: tuple[float, float]
    stderr: float
    unit: str
    prior: float

    def as_dict(self) -> dict:
        return {
            "value": self.value,
            "ci95": list(self.ci95),
            "stderr": self.stderr,
            "unit": self.unit,
        }


@dataclass(frozen=True)
class OutputFit:
    """Fit quality of one output over the segments.

    nrmse = ||y - y_model|| / ||y - mean_segment(y)|| (0 perfect, 1 no better
    than each segment's mean); ``residual_rms`` in the output's unit.
    """

    column: str
    nrmse: float
    residual_rms: float
    noise_std: float
    samples: int

    def as_dict(self) -> dict:
        return {
            "nrmse": self.nrmse,
            "fit_percent": 100.0 * (1.0 - self.nrmse),
            "residual_rms": self.residual_rms,
            "noise_std": self.noise_std,
            "samples": self.samples,
        }


CI_METHOD = (
    "Jacobian at the optimum (central differences), cov = s^2 (J^T J)^-1 with per-segment offsets "
    "projected out, inflated by (1+rho)/(1-rho) for the residuals' lag-1 autocorrelation rho, "
    "Student-t 95%"
)


@dataclass(frozen=True, eq=False)
class Identification:
    """The fitted model, its uncertainty and how well it explains the logs."""

    model: ModelParams
    prior: ModelParams
    estimates: dict[str, ParameterEstimate]
    outputs: dict[str, OutputFit]
    segments: tuple[Segment, ...]
    logs: tuple[WeldLog, ...]
    timing: tuple[CellTiming, ...]
    robot_phase: tuple[int, ...]  # command ticks the robot applies: index % hold == phase
    channel: str
    residual_autocorr: float
    iterations: int
    warnings: tuple[str, ...]
    predictions: tuple[tuple[np.ndarray, np.ndarray], ...] = field(repr=False)
    start_index: tuple[int, ...] = field(repr=False, default=())

    def to_json(self) -> dict:
        return {
            "model": {name: self.estimates[name].as_dict() for name in PARAM_NAMES},
            "fit": {
                "outputs": {k: v.as_dict() for k, v in self.outputs.items()},
                "nrmse": {k: v.nrmse for k, v in self.outputs.items()},
                "logs": [log.source for log in self.logs],
                "segments": [s.as_dict() for s in self.segments],
                "temperature": self.channel,
                "robot_hold": [t.hold for t in self.timing],
                "robot_phase": list(self.robot_phase),
                "io_delay_s": [t.io_delay_s for t in self.timing],
                "residual_autocorr": self.residual_autocorr,
                "ci_method": CI_METHOD,
                "iterations": self.iterations,
                "warnings": list(self.warnings),
            },
        }

    def model_table(self, digits: int = 5) -> dict[str, float]:
        """The fitted values as a recipe [model] table, ``digits`` significant digits."""
        return {name: float(f"{getattr(self.model, name):.{digits}g}") for name in PARAM_NAMES}


# ------------------------------------------------------------------ the fit
@dataclass
class _LogData:
    """One log as the fit uses it: deviations from the start of its first segment."""

    log: WeldLog
    timing: CellTiming
    k_start: int
    w: np.ndarray
    z: np.ndarray
    yT: np.ndarray
    yF: np.ndarray
    segs: list[tuple[int, int]]  # [a, b) relative to k_start
    phase: int = 0


def _demeaned(e: np.ndarray, segs: list[tuple[int, int]]) -> np.ndarray:
    return np.concatenate([e[a:b] - np.mean(e[a:b]) for a, b in segs])


def _params(theta: np.ndarray) -> ModelParams:
    return ModelParams(**{n: float(v) for n, v in zip(PARAM_NAMES, theta, strict=True)})


def _theta(m: ModelParams) -> np.ndarray:
    return np.array([getattr(m, n) for n in PARAM_NAMES], dtype=float)


def _bounds(datas: list[_LogData]) -> tuple[np.ndarray, np.ndarray]:
    """Physical bounds; delays must exceed the io latencies (positive process transport)."""
    td_lo = max(d.timing.io_delay_s + 0.5 * d.timing.period_s for d in datas) + 1e-3
    fn_hi = min(0.45 / d.timing.period_s for d in datas)
    lo = np.array([1e-12, 1e-3, td_lo, -np.inf, 1e-9, 0.0, 0.01, 0.02, td_lo, -np.inf])
    hi = np.array([np.inf, 20.0, TD_MAX_S, np.inf, np.inf, 5.0, 5.0, fn_hi, TD_MAX_S, np.inf])
    return lo, hi


class _Problem:
    """Weighted residuals of all logs, per-segment offsets projected out."""

    def __init__(self, datas: list[_LogData], sigma_T: float, sigma_F: float):
        self.datas = datas
        self.sigma = [sigma_T, sigma_F]
        self.nfev = 0

    def log_residuals(self, theta: np.ndarray, d: _LogData, phase: int) -> tuple[np.ndarray, np.ndarray]:
        T, F = simulate_response(_params(theta), d.w, d.z, d.timing, phase)
        return _demeaned(d.yT - T, d.segs) / self.sigma[0], _demeaned(d.yF - F, d.segs) / self.sigma[1]

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        self.nfev += 1
        parts: list[np.ndarray] = []
        for d in self.datas:
            parts.extend(self.log_residuals(theta, d, d.phase))
        return np.concatenate(parts)

    def split(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weighted residual vector -> (T part, F part)."""
        rT, rF, i = [], [], 0
        for d in self.datas:
            n = sum(b - a for a, b in d.segs)
            rT.append(r[i : i + n])
            rF.append(r[i + n : i + 2 * n])
            i += 2 * n
        return np.concatenate(rT), np.concatenate(rF)


def _shifted(y: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Rows: y delayed by each of ``shifts`` >= 0 samples (zeros before: the cell at rest)."""
    pad = np.concatenate([np.zeros(int(np.max(shifts))), y])
    idx = np.arange(len(y))[None, :] - shifts[:, None] + int(np.max(shifts))
    return pad[idx]


def _grid_block(datas: list[_LogData], kind: str, m: ModelParams, td_grid: np.ndarray) -> np.ndarray:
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
        Y = _demeaned(y, d.segs)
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


def _pooled_gains(datas: list[_LogData], kind: str, m: ModelParams, Td: float) -> np.ndarray:
    """(direct gain, coupling gain) of one block at delay Td, pooled over logs (exact filters)."""
    Xs, Ys = [], []
    for d in datas:
        h = d.timing.period_s
        b, a = block_filter(kind, m, h, Td - d.timing.hold_shift_s, d.timing.window_s)
        bc, ac = block_filter(kind, m, h, max(Td - d.timing.io_delay_s - 0.5 * h, 0.0))
        u = robot_hold(d.w if kind == "T" else d.z, d.timing.hold, d.phase)
        other = d.yF - d.yF[0] if kind == "T" else d.yT - d.yT[0]
        Xs.append(np.column_stack([_demeaned(lfilter(b, a, u), d.segs), _demeaned(lfilter(bc, ac, other), d.segs)]))
        Ys.append(_demeaned(d.yT if kind == "T" else d.yF, d.segs))
    coef, *_ = np.linalg.lstsq(np.vstack(Xs), np.concatenate(Ys), rcond=None)
    return coef


def _initial_guess(datas: list[_LogData], prior: ModelParams, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Seed the fit (and each log's robot phase) from grids; gains by linear least squares.

    Temperature: delay x tau_T. Force: delay x fn x zeta (tau_z from the base
    recipe). Each log's robot phase is the one both outputs fit best.
    """
    h = 0.5 * min(d.timing.period_s for d in datas)
    td_max = min(TD_MAX_S, max(2.0, 3.0 * max(prior.Td_T, prior.Td_F)))
    td_grid = np.arange(math.ceil(lo[2] / h), math.floor(td_max / h) + 1) * h
    tau_grid = np.geomspace(0.01, 2.0, 10)
    fn_grid = np.geomspace(0.15, min(5.0, 0.9 * hi[7]), 11)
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
    theta = np.array([Kp_T, mT.tau_T, TdT, gT[1] / Kp_T, K_F, prior.tau_z, mF.zeta, mF.fn_hz, TdF, gF[1] / K_F])
    span = np.where(np.isfinite(hi - lo), hi - lo, np.abs(theta) + 1.0)
    return np.clip(theta, lo + 1e-6 * span, hi - 1e-6 * span)


def _typical(theta: np.ndarray, prior: ModelParams) -> np.ndarray:
    floor = np.array([1e-6, 1e-3, 1e-2, 1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-5])
    return np.maximum(np.maximum(np.abs(theta), np.abs(_theta(prior))), floor)


def _jacobian(prob: _Problem, theta: np.ndarray, typ: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian (one-sided at a bound)."""
    r0 = prob(theta)
    J = np.empty((len(r0), len(theta)))
    for i in range(len(theta)):
        step = 1e-5 * typ[i]
        up, dn = theta.copy(), theta.copy()
        up[i] = min(theta[i] + step, hi[i])
        dn[i] = max(theta[i] - step, lo[i])
        J[:, i] = (prob(up) - prob(dn)) / (up[i] - dn[i])
    return J


def _lag1(parts: list[np.ndarray]) -> float:
    num = sum(float(p[1:] @ p[:-1]) for p in parts if len(p) > 1)
    den = sum(float(p @ p) for p in parts)
    return num / den if den > 0 else 0.0


@dataclass(frozen=True)
class _Check:
    """Everything wrong with the logs for identification, collected before fitting."""

    problems: list[str]
    warnings: list[str]


def _flat_runs(y: np.ndarray, n_min: int) -> tuple[int, int] | None:
    """Longest run of exactly repeated values if at least n_min samples long: (start, stop)."""
    same = np.concatenate([[False], np.diff(y) == 0])
    best, start, run_start = (0, 0), None, 0
    for k, s in enumerate(same):
        if s:
            if start is None:
                start = k - 1
            run_start = start
            if k + 1 - run_start > best[1] - best[0]:
                best = (run_start, k + 1)
        else:
            start = None
    return best if best[1] - best[0] >= n_min else None


def _check_logs(
    datas: list[_LogData],
    events: list[list[StepEvent]],
    recipe: Recipe,
    channel: str,
    sT: float,
    sF: float,
    given: bool,
) -> _Check:
    """Find missing steps, too-short steps, saturated commands or sensors (raised together)."""
    prior, lim = recipe.model, recipe.limits
    problems: list[str] = []
    warnings: list[str] = []
    tcol = "T_probe_degC" if channel == "probe" else "T_shoulder_degC"
    # commands beyond the cell's limits: the cell saturated, the logged command was not applied
    for d in datas:
        log = d.log
        for col, lo, hi, unit, key in (
            ("rpm_cmd", lim.rpm_min, lim.rpm_max, "rpm", "rpm"),
            ("z_cmd_mm", lim.z_min_mm, lim.z_max_mm, "mm", "z"),
        ):
            u = getattr(log, col)
            bad = np.flatnonzero((u < lo - 1e-9) | (u > hi + 1e-9))
            if len(bad):
                k = int(bad[0])
                side = f"{key}_max" if u[k] > hi else f"{key}_min"
                bound = hi if u[k] > hi else lo
                problems.append(
                    f"{log.source}: {col} = {u[k]:g} {unit} at t = {log.t_s[k]:g} s is beyond "
                    f"[limits] {side} "
                    f"= {bound:g} {unit} of {recipe.source}, so the cell saturated there and the "
                    "logged command "
                    "was not applied (give the recipe of the cell that made the log, or cut that "
                    "part out with --segment)"
                )
    # saturated (flat) sensors over the fitted range
    for d in datas:
        n_min = max(int(round(FLAT_S / d.timing.period_s)), 5)
        used = slice(d.segs[0][0], d.segs[-1][1])
        for col, y, params in ((tcol, d.yT, NEEDS_OUTPUT["T"]), ("F_N", d.yF, NEEDS_OUTPUT["F"])):
            run = _flat_runs(y[used], n_min)
            if run:
                k0, k1 = d.k_start + d.segs[0][0] + run[0], d.k_start + d.segs[0][0] + run[1] - 1
                problems.append(
                    f"cannot identify {', '.join(params)}: {col} in {d.log.source} holds "
                    f"{y[k0 - d.k_start]:g} exactly from t = {d.log.t_s[k0]:g} to "
                    f"{d.log.t_s[k1]:g} s "
                    "(sensor saturated or disconnected); cut it out with --segment"
                )
    # steps in each input, large enough and long enough
    min_size = {
        "rpm_cmd": MIN_STEP_SNR * sT / prior.Kp_T,
        "z_cmd_mm": MIN_STEP_SNR * sF / prior.K_F,
    }
    need_s = {
        "rpm_cmd": prior.Td_T + 5.0 * prior.tau_T + 0.5,
        "z_cmd_mm": prior.Td_F + 3.0 / (prior.zeta * prior.wn),
    }
    need_why = {
        "rpm_cmd": "the temperature response needs about {:.1f} s (Td_T + 5 tau_T + 0.5 s of the base model)",
        "z_cmd_mm": "the force response needs about {:.1f} s (Td_F + 3/(zeta wn) of the base model)",
    }
    big_all = [e for ev in events for e in ev if abs(e.size) >= min_size[e.input]]
    for col, params in NEEDS_INPUT.items():
        unit = INPUT_UNITS[col]
        big = [e for e in big_all if e.input == col]
        if not big:
            largest = max((abs(e.size) for ev in events for e in ev if e.input == col), default=0.0)
            sat = _saturation_note(datas, col, recipe)
            problems.append(
                f"cannot identify {', '.join(params)}: no step in {col} (largest change "
                f"{largest:.3g} {unit}; a usable step is at least {min_size[col]:.3g} {unit} for a "
                f"response of {MIN_STEP_SNR:g} noise standard deviations){sat}; "
                f"add {col} steps (fswmpc plan-steps)"
            )
            continue
        longest = 0.0
        for e in big:
            d = datas[e.log]
            end = d.k_start + d.segs[-1][1]
            if given:
                end = next(d.k_start + b for a, b in d.segs if d.k_start + a <= e.k0 < d.k_start + b)
            nxt = [f.k0 for f in big_all if f.log == e.log and f.k0 >= e.k1]
            longest = max(longest, (min([*nxt, end]) - e.k0) * d.timing.period_s)
        if longest < need_s[col]:
            problems.append(
                f"cannot identify {', '.join(params)}: log too short after the {col} steps: "
                f"the longest is followed by {longest:.2f} s before the next step or the end of "
                f"its segment, but {need_why[col].format(need_s[col])}; hold the steps longer"
            )
    # nonlinearity: softening near the solidus
    if channel == "probe":
        for d in datas:
            T_max = float(np.max(d.log.T_probe_degC[d.k_start :]))
            if T_max > recipe.cell.soften_onset_degC:
                warnings.append(
                    f"{d.log.source}: the probe reaches {T_max:.1f} degC, above [cell] "
                    "soften_onset_degC "
                    f"= {recipe.cell.soften_onset_degC:g}: the force falls there, which the "
                    "linear model cannot follow"
                )
    return _Check(problems, warnings)


def _saturation_note(datas: list[_LogData], col: str, recipe: Recipe) -> str:
    lim = recipe.limits
    lo, hi, key = (lim.rpm_min, lim.rpm_max, "rpm") if col == "rpm_cmd" else (lim.z_min_mm, lim.z_max_mm, "z")
    u = np.concatenate([getattr(d.log, col)[d.k_start :] for d in datas])
    for bound, name in ((hi, f"{key}_max"), (lo, f"{key}_min")):
        frac = float(np.mean(np.abs(u - bound) <= 1e-6 * (hi - lo)))
        if frac >= 0.5:
            share = f"{100 * frac:.0f}% of the log"
            return f"; it sits at [limits] {name} = {bound:g} for {share} (saturated)"
    return ""


def identify(
    logs: list[WeldLog],
    recipe: Recipe,
    segments: list[list[tuple[float, float]]] | None = None,
    channel: str = "probe",
) -> Identification:
    """Fit the [model] of equations (7)-(8) to step-test logs (see the module docstring).

    ``recipe`` is the base: its [cell] gives the cell's timing, its [model]
    the prior (step-size and duration checks, tau_z seed), its [limits] the
    command range. ``segments``: per log, (t0, t1) windows [s], or None for
    automatic segments. ``channel``: the thermocouple the model's T is.
    Raises :class:`IdentificationError` naming what cannot be identified.
    """
    if not logs:
        raise IdentificationError("no logs given")
    if segments is not None and len(segments) != len(logs):
        raise ValueError("segments: one list of windows per log")
    datas: list[_LogData] = []
    events: list[list[StepEvent]] = []
    all_segments: list[Segment] = []
    for i, log in enumerate(logs):
        y_T = log.temperature(channel)
        ev = find_events(log.rpm_cmd, log.t_s, "rpm_cmd", i) + find_events(log.z_cmd_mm, log.t_s, "z_cmd_mm", i)
        if segments is not None and segments[i]:
            segs = given_segments(segments[i], ev, log, i)
        elif ev:
            segs = auto_segments(ev, log, i)
        else:
            segs = [Segment(i, 0, len(log), float(log.t_s[0]), float(log.t_s[-1]))]
        k_start = segs[0].k0
        ev = [e for e in ev if e.k0 >= k_start]
        events.append(ev)
        all_segments.extend(segs)
        datas.append(
            _LogData(
                log=log,
                timing=cell_timing(log, recipe),
                k_start=k_start,
                w=log.rpm_cmd[k_start:] - log.rpm_cmd[k_start],
                z=log.z_cmd_mm[k_start:] - log.z_cmd_mm[k_start],
                yT=y_T[k_start:].copy(),
                yF=log.F_N[k_start:].copy(),
                segs=[(s.k0 - k_start, s.k1 - k_start) for s in segs],
            )
        )
    sT = float(np.median([noise_std(d.yT) for d in datas]))
    sF = float(np.median([noise_std(d.yF) for d in datas]))
    check = _check_logs(datas, events, recipe, channel, sT, sF, segments is not None)
    if check.problems:
        raise IdentificationError("; ".join(check.problems))
    warnings = list(check.warnings)
    prior = recipe.model
    lo, hi = _bounds(datas)
    theta = _initial_guess(datas, prior, lo, hi)
    # weights: robust noise first, then each output's residual RMS
    prob = _Problem(datas, max(sT, 1e-9), max(sF, 1e-9))
    iterations = 0
    for _ in range(3):
        res = least_squares(prob, theta, bounds=(lo, hi), x_scale="jac", method="trf", xtol=1e-10, ftol=1e-10)
        theta, iterations = res.x, iterations + res.nfev
        rT, rF = prob.split(res.fun)
        rmsT = float(np.sqrt(np.mean(rT**2))) * prob.sigma[0]
        rmsF = float(np.sqrt(np.mean(rF**2))) * prob.sigma[1]
        changed = _best_phases(prob, theta)
        reweight = abs(rmsT / prob.sigma[0] - 1) > 0.05 or abs(rmsF / prob.sigma[1] - 1) > 0.05
        prob.sigma = [max(rmsT, 1e-12), max(rmsF, 1e-12)]
        if not changed and not reweight:
            break
    warnings += _phase_warnings(prob, theta)
    typ = _typical(theta, prior)
    J = _jacobian(prob, theta, typ, lo, hi)
    r = prob(theta)
    n_obs = len(r)
    n_off = 2 * sum(len(d.segs) for d in datas)
    dof = max(n_obs - len(theta) - n_off, 1)
    s2 = float(r @ r) / dof
    parts = []
    rT, rF = prob.split(r)
    for d_parts in (rT, rF):
        i = 0
        for d in datas:
            for a, b in d.segs:
                parts.append(d_parts[i : i + b - a])
                i += b - a
    rho = _lag1(parts)
    inflate = (1 + rho) / (1 - rho) if 0 < rho < 1 else 1.0
    cov = np.linalg.pinv(J.T @ J) * s2 * inflate
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    q = float(stdtrit(dof, 0.975))
    model = _params(theta)
    estimates = {}
    for i, name in enumerate(PARAM_NAMES):
        lo_ci, hi_ci = theta[i] - q * se[i], theta[i] + q * se[i]
        estimates[name] = ParameterEstimate(
            name,
            float(theta[i]),
            (float(lo_ci), float(hi_ci)),
            float(se[i]),
            PARAM_UNITS[name],
            float(getattr(prior, name)),
        )
        if name not in ("Kp_W", "Kp_Z") and q * se[i] > 0.25 * abs(theta[i]):
            warnings.append(
                f"{name} is poorly identified (95% interval "
                f"+-{100 * q * se[i] / abs(theta[i]):.0f}%): "
                "larger or more steps would pin it down"
            )
    outputs, predictions = _quality(prob, theta, channel, sT, sF)
    return Identification(
        model=model,
        prior=prior,
        estimates=estimates,
        outputs=outputs,
        segments=tuple(all_segments),
        logs=tuple(logs),
        timing=tuple(d.timing for d in datas),
        robot_phase=tuple((d.k_start + d.phase) % d.timing.hold for d in datas),
        channel=channel,
        residual_autocorr=rho,
        iterations=iterations,
        warnings=tuple(warnings),
        predictions=tuple(predictions),
        start_index=tuple(d.k_start for d in datas),
    )


def _best_phases(prob: _Problem, theta: np.ndarray) -> bool:
    """Give each log the robot phase that fits it best at ``theta``; True if any changed."""
    changed = False
    for d in prob.datas:
        costs = [sum(float(r @ r) for r in prob.log_residuals(theta, d, p)) for p in range(d.timing.hold)]
        best = int(np.argmin(costs))
        if best != d.phase:
            d.phase, changed = best, True
    return changed


def _phase_warnings(prob: _Problem, theta: np.ndarray) -> list[str]:
    out = []
    for d in prob.datas:
        if d.timing.hold < 2:
            continue
        costs = sorted(sum(float(r @ r) for r in prob.log_residuals(theta, d, p)) for p in range(d.timing.hold))
        if costs[1] - costs[0] < 4.0:  # less than a 2-sigma likelihood difference
            out.append(
                f"{d.log.source}: the robot's tick phase is not identifiable (steps at one "
                "command parity only?); "
                "the delays may be off by up to "
                f"{0.5 * (d.timing.hold - 1) * d.timing.period_s:.3f} s"
            )
    return out


def _quality(
    prob: _Problem, theta: np.ndarray, channel: str, sT: float, sF: float
) -> tuple[dict[str, OutputFit], list[tuple[np.ndarray, np.ndarray]]]:
    """NRMSE per output and the model's prediction of every log (NaN outside the segments)."""
    m = _params(theta)
    num = [0.0, 0.0]
    den = [0.0, 0.0]
    n = 0
    preds = []
    for d in prob.datas:
        T, F = simulate_response(m, d.w, d.z, d.timing, d.phase)
        pT = np.full(len(d.log), np.nan)
        pF = np.full(len(d.log), np.nan)
        for a, b in d.segs:
            n += b - a
            for j, (y, yhat, p) in enumerate(((d.yT, T, pT), (d.yF, F, pF))):
                off = np.mean(y[a:b] - yhat[a:b])
                e = y[a:b] - yhat[a:b] - off
                num[j] += float(e @ e)
                yc = y[a:b] - np.mean(y[a:b])
                den[j] += float(yc @ yc)
                p[d.k_start + a : d.k_start + b] = yhat[a:b] + off
        preds.append((pT, pF))
    tcol = "T_probe_degC" if channel == "probe" else "T_shoulder_degC"
    outputs = {
        tcol: OutputFit(tcol, math.sqrt(num[0] / den[0]) if den[0] else math.nan, math.sqrt(num[0] / n), sT, n),
        "F_N": OutputFit("F_N", math.sqrt(num[1] / den[1]) if den[1] else math.nan, math.sqrt(num[1] / n), sF, n),
    }
    return outputs, preds


def fitted_recipe_table(result: Identification, base: Recipe, digits: int = 5) -> dict:
    """The base recipe's tables with [model] replaced by the fit (validated)."""
    from fswmpc.recipe import recipe_from_dict

    table = {k: v for k, v in base.raw.items() if k != "model"}
    out = {"model": result.model_table(digits), **table}
    recipe_from_dict(out, "<fitted recipe>")
    return out
