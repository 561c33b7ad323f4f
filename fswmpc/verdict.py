"""The weld verdict: what a simulated (or logged) run would have done to a real weld.

The metrics (:mod:`fswmpc.metrics`) say how well a run tracked; the verdict says whether a
welding engineer could let it happen at all. It is read from the nonlinear closed loop,
on every output whether its loop is closed or not, in two parts:

* **the live supervisor** (:mod:`fswmpc.runtime.supervisor`, rules of
  :mod:`fswmpc.runtime.safety`): the simulator runs it in ``observe`` mode
  (``run_weld(..., supervise="observe")``), so ``observed`` holds every change of what it
  would have done, ``(t, action, why)``. The verdict takes the rule codes from the
  reasons themselves, so whatever rules the table has (and gains) are the verdict's rules:
  nothing here repeats a threshold of the supervisor.
* **the process's own outcomes**, from the trace: the peak process temperature against
  the recipe's soften onset, solidus and ``[supervisor] T_max_degC``; how long z* sat at a
  limit of ``[limits]``; a force collapse; a runaway; the controller's fallback steps.

A **runaway** is Fig. 3's failure: a force loop that keeps plunging while the force falls. On
the real process a deeper plunge raises the force (eq. 8); only softening near the solidus
(or a surface falling away faster than the loop follows) reverses that. It is judged only
where the force loop is closed: an open loop's plunge is its program's, and what it does to
the process is judged by the collapse and the temperature. Over any
:data:`RUNAWAY_WINDOW_S`, the plunge's force by the recipe's model, ``K_F * dz*``, and the
fall of the process force, ``-dF``, must both exceed :data:`RUNAWAY_WINDOWS` force quality
windows. On the paper's recipe the healthy runs of every scenario and controller reach at
most 0.42 windows (fig23b); against the plant Kp_T 0.06, K_F 700, fn_hz 0.5 the MPC's healthy
fig25 run 0.73, its fig22 runaway 7.3.

A **force collapse**: the process force more than :data:`COLLAPSE_WINDOWS` force windows
below every force set-point of the last ``[weld] window_grace_s`` (a set-point step up is
not a collapse while the loop answers it).

``ok`` is the absence of every problem: no rule would have held, degraded or aborted the
weld, no runaway, no collapse, the process below ``T_max_degC``, z* at a limit for less than
:data:`Z_LIMIT_S`, and the run finished. Fallback steps and time above the soften onset are
reported, not judged: the fallback is the MPC's designed safe mode, and the temperature's
consequence is judged by the supervisor's own limits.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: A runaway's plunge and force fall are measured over this long (s).
RUNAWAY_WINDOW_S = 2.0
#: ... and each must exceed this many ``[weld] F_window_N``.
RUNAWAY_WINDOWS = 2.0
#: A force collapse: the process force this many ``F_window_N`` below every recent set-point.
COLLAPSE_WINDOWS = 3.0
#: z* at a limit of ``[limits]`` for this long or longer is a problem (s): the loop has lost its actuator.
Z_LIMIT_S = 0.5

#: A rule code as the safety table writes it (``P03``, ``R06``...): the first word of each reason.
_CODE = re.compile(r"^[A-Z]+[0-9]+$")
#: The supervisor's actions in order of severity (``continue`` never appears in ``observed``).
SEVERITY = ("hold", "degrade", "abort")


@dataclass(frozen=True)
class RuleEvent:
    """One decision the supervisor would have taken: the first time a rule said it."""

    t_s: float
    action: str  # hold | degrade | abort
    code: str  # the safety table's code (P03 ...)
    reason: str  # the supervisor's own words

    def as_dict(self) -> dict[str, Any]:
        return {"t_s": self.t_s, "action": self.action, "code": self.code, "reason": self.reason}


@dataclass(frozen=True)
class WeldVerdict:
    """What the run would have done to a weld (module docstring). Every figure is the process's own
    where the run knows it (a simulation), else the measured one."""

    ok: bool
    runaway: bool
    would_abort: bool
    would_hold: bool
    would_degrade: bool
    rules: tuple[str, ...]  # every rule code that would have held, degraded or aborted, in order
    events: tuple[RuleEvent, ...]  # the first time each (action, rule) happened
    abort_rule: str  # the rule that would have stopped the weld ("" if none)
    abort_t_s: float  # when (NaN if never)
    peak_process_T_degC: float
    soften_onset_degC: float
    solidus_degC: float
    T_max_degC: float
    above_soften_s: float  # time with the process above the soften onset
    z_at_limit_s: float  # time with z* at a limit of [limits]
    force_collapse: bool
    min_process_F_N: float
    runaway_windows: float  # the largest min(K_F dz*, -dF) over RUNAWAY_WINDOW_S, in force windows
    runaway_t_s: float  # where it ends (NaN if the run has no such stretch)
    fallback_steps: int
    problems: tuple[str, ...] = field(default=())  # why it is not ok, in words
    #: one word per problem, for ``select --allow``: ``stopped``, ``<action> <code>`` (``degrade P04``),
    #: ``runaway``, ``collapse``, ``T_max``, ``z_limit``
    kinds: tuple[str, ...] = field(default=())

    @property
    def label(self) -> str:
        """A short word for a table: ``ok``, ``runaway``, ``abort P03``, ``hold P06``, ``bad``."""
        if self.ok:
            return "ok"
        if self.runaway:
            return "runaway"
        for action in reversed(SEVERITY):
            codes = [e.code for e in self.events if e.action == action]
            if codes:
                return f"{action} {codes[0]}"
        return "bad"

    def as_dict(self) -> dict[str, Any]:
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "ok": self.ok,
            "runaway": self.runaway,
            "would_abort": self.would_abort,
            "would_hold": self.would_hold,
            "would_degrade": self.would_degrade,
            "rules": list(self.rules),
            "abort_rule": self.abort_rule or None,
            "abort_t_s": num(self.abort_t_s),
            "events": [e.as_dict() for e in self.events],
            "peak_process_T_degC": num(self.peak_process_T_degC),
            "soften_onset_degC": self.soften_onset_degC,
            "solidus_degC": self.solidus_degC,
            "T_max_degC": self.T_max_degC,
            "above_soften_s": self.above_soften_s,
            "z_at_limit_s": self.z_at_limit_s,
            "force_collapse": self.force_collapse,
            "min_process_F_N": num(self.min_process_F_N),
            "runaway_windows": num(self.runaway_windows),
            "runaway_t_s": num(self.runaway_t_s),
            "fallback_steps": self.fallback_steps,
            "problems": list(self.problems),
            "kinds": list(self.kinds),
        }


def rule_events(observed: Iterable[tuple[float, str, str]]) -> tuple[RuleEvent, ...]:
    """The supervisor's decisions, one per (action, rule code), at its first time.

    A decision's text joins its reasons with ``"; "``, each starting with its rule's code; a
    reason part without a code (a continuation) belongs to the code before it.
    """
    seen: set[tuple[str, str]] = set()
    out = []
    for t, action, why in observed:
        for part in why.split("; "):
            code = part.split(" ", 1)[0]
            if not _CODE.match(code) or (action, code) in seen:
                continue
            seen.add((action, code))
            out.append(RuleEvent(float(t), action, code, part))
    return tuple(out)


def _first_finite(*columns: np.ndarray) -> np.ndarray:
    """The first column with any finite value (the process's own, else the measured)."""
    for c in columns:
        if np.isfinite(c).any():
            return c
    return columns[-1]


def _runaway_index(t: np.ndarray, z: np.ndarray, F: np.ndarray, K_F: float, Ts: float) -> tuple[float, float]:
    """(largest min(K_F dz*, -dF) over RUNAWAY_WINDOW_S [N], the time it ends) of a trace."""
    k = max(1, int(round(RUNAWAY_WINDOW_S / Ts)))
    if len(t) <= k:
        return 0.0, math.nan
    both = np.minimum(K_F * (z[k:] - z[:-k]), -(F[k:] - F[:-k]))
    both = np.where(np.isfinite(both), both, -np.inf)
    i = int(np.argmax(both))
    return (float(both[i]), float(t[i + k])) if math.isfinite(both[i]) else (0.0, math.nan)


def _recent_lowest(ref: np.ndarray, n: int) -> np.ndarray:
    """The lowest set-point of the last ``n`` periods (this one included)."""
    out = ref.copy()
    for j in range(1, min(n, len(ref))):
        out[j:] = np.minimum(out[j:], ref[:-j])
    return out


def _process_problems(
    recipe,
    runaway: bool,
    run_N: float,
    run_t: float,
    collapse: bool,
    min_F: float,
    peak_T: float,
    z_limit_s: float,
) -> list[tuple[str, str]]:
    """(kind, words) of each of the process's own outcomes a weld cannot have, in the verdict's order."""
    mat, sup, weld = recipe.material, recipe.supervisor, recipe.weld
    out = []
    if runaway:
        out.append(
            (
                "runaway",
                f"runaway: within {RUNAWAY_WINDOW_S:g} s (until {run_t:.2f} s) z* plunged at least "
                f"{run_N / recipe.model.K_F:.2f} mm deeper while the process force fell at least {run_N:.0f} N",
            )
        )
    if collapse:
        out.append(
            (
                "collapse",
                f"force collapse: down to {min_F:.0f} N, more than {COLLAPSE_WINDOWS * weld.F_window_N:g} N "
                "below every recent set-point",
            )
        )
    if math.isfinite(peak_T) and peak_T >= sup.T_max_degC:
        where = (
            f"above the solidus ({mat.solidus_degC:g} degC)"
            if peak_T >= mat.solidus_degC
            else f"at or above [supervisor] T_max_degC ({sup.T_max_degC:g} degC)"
        )
        out.append(("T_max", f"process temperature {peak_T:.1f} degC, {where}"))
    if z_limit_s >= Z_LIMIT_S:
        out.append(("z_limit", f"z* at a limit of [limits] for {z_limit_s:.2f} s"))
    return out


def weld_verdict(trace, observed: Iterable[tuple[float, str, str]] = (), stopped: str = "") -> WeldVerdict:
    """The verdict of one run: its :class:`~fswmpc.trace.Trace` and what the supervisor would have
    done (``observed``, :attr:`fswmpc.runtime.loop.WeldResult.observed`). ``stopped``: why the run
    did not finish ("" if it did)."""
    recipe = trace.recipe
    Ts = recipe.control_period_s
    mat, sup, L, weld = recipe.material, recipe.supervisor, recipe.limits, recipe.weld
    events = rule_events(observed)
    codes = tuple(dict.fromkeys(e.code for e in events))
    aborts = [e for e in events if e.action == "abort"]
    n = trace.n
    t = trace["t_s"] if n else np.zeros(0)
    T = _first_finite(trace.column("T_true_degC"), trace.column("T_probe_degC"))
    F = _first_finite(trace.column("F_true_N"), trace.column("F_N"))
    z = trace.column("z_cmd_mm")
    peak_T = float(np.nanmax(T)) if np.isfinite(T).any() else math.nan
    min_F = float(np.nanmin(F)) if np.isfinite(F).any() else math.nan
    tol = 1e-6 * (L.z_max_mm - L.z_min_mm)
    z_limit_s = float(np.count_nonzero((z >= L.z_max_mm - tol) | (z <= L.z_min_mm + tol)) * Ts)
    above_soften_s = float(np.count_nonzero(T > mat.soften_onset_degC) * Ts)
    run_N, run_t = _runaway_index(t, z, F, recipe.model.K_F, Ts)
    run_windows = run_N / weld.F_window_N
    force_loop = bool(getattr(trace.scenario, "force_loop", True))  # a log without its scenario: closed
    runaway = force_loop and run_windows >= RUNAWAY_WINDOWS
    grace = max(1, int(round(weld.window_grace_s / Ts)))
    ref = trace.column("F_ref_N")
    shortfall = _recent_lowest(ref, grace) - F if n else np.zeros(0)
    collapse = bool(np.any(shortfall > COLLAPSE_WINDOWS * weld.F_window_N))
    fallback = int(np.nansum(trace.column("fallback"))) if n else 0

    problems, kinds = [], []
    if stopped:
        problems.append(f"the run stopped: {stopped}")
        kinds.append("stopped")
    for e in events:
        problems.append(f"the supervisor would {e.action} at {e.t_s:.2f} s: {e.reason}")
        kinds.append(f"{e.action} {e.code}")
    for kind, problem in _process_problems(recipe, runaway, run_N, run_t, collapse, min_F, peak_T, z_limit_s):
        kinds.append(kind)
        problems.append(problem)
    return WeldVerdict(
        ok=not problems,
        runaway=runaway,
        would_abort=bool(aborts),
        would_hold=any(e.action == "hold" for e in events),
        would_degrade=any(e.action == "degrade" for e in events),
        rules=codes,
        events=events,
        abort_rule=aborts[0].code if aborts else "",
        abort_t_s=aborts[0].t_s if aborts else math.nan,
        peak_process_T_degC=peak_T,
        soften_onset_degC=mat.soften_onset_degC,
        solidus_degC=mat.solidus_degC,
        T_max_degC=sup.T_max_degC,
        above_soften_s=above_soften_s,
        z_at_limit_s=z_limit_s,
        force_collapse=collapse,
        min_process_F_N=min_F,
        runaway_windows=run_windows,
        runaway_t_s=run_t,
        fallback_steps=fallback,
        problems=tuple(problems),
        kinds=tuple(kinds),
    )


def allowed(kind: str, allow: Iterable[str]) -> bool:
    """Whether a problem ``kind`` is one ``allow`` accepts: the kind itself (``degrade P04``), its
    action (``degrade``), its rule code (``P04``), or ``any``."""
    words = {kind, *kind.split(" ")}
    return any(a == "any" or a in words for a in allow)


def stopped_verdict(recipe, why: str) -> WeldVerdict:
    """The verdict of a run that stopped before its end (nothing measured: every figure NaN)."""
    nan = math.nan
    return WeldVerdict(
        ok=False,
        runaway=False,
        would_abort=False,
        would_hold=False,
        would_degrade=False,
        rules=(),
        events=(),
        abort_rule="",
        abort_t_s=nan,
        peak_process_T_degC=nan,
        soften_onset_degC=recipe.material.soften_onset_degC,
        solidus_degC=recipe.material.solidus_degC,
        T_max_degC=recipe.supervisor.T_max_degC,
        above_soften_s=nan,
        z_at_limit_s=nan,
        force_collapse=False,
        min_process_F_N=nan,
        runaway_windows=nan,
        runaway_t_s=nan,
        fallback_steps=0,
        problems=(f"the run stopped: {why}",),
        kinds=("stopped",),
    )


def verdict_lines(v: WeldVerdict) -> list[str]:
    """The verdict in words, for a command's text output."""
    head = (
        f"verdict: {v.label}: peak process T {v.peak_process_T_degC:.1f} degC (soften onset "
        f"{v.soften_onset_degC:g}, T_max {v.T_max_degC:g}, solidus {v.solidus_degC:g}), z* at a limit "
        f"{v.z_at_limit_s:.2f} s, fallback steps {v.fallback_steps}"
    )
    return [head, *(f"  {p}" for p in v.problems)]
