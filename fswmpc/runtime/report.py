"""What a weld log says about its weld: metrics, loop timing, supervisor events, exit, how it ended.

:func:`weld_report` reads a live weld's log (and its run manifest, for the
recipe and the scenario the metrics need) and computes the simulator's
metrics (:mod:`fswmpc.metrics`) on the logged trace, the periods held,
degraded, late and skipped, the period jitter and the measurement-to-command
latency (p50 / p99 / max), every supervisor event with its time and cause,
the exit steps, and the end. A log cut short by a crash or ``kill -9`` is
read up to its last whole period and said to have no end row. The log and
the manifest are read and checked by :func:`fswmpc.logformat.read_weld_log`
and :func:`fswmpc.logformat.read_run_manifest`: a file that is not a weld
log or a manifest is a :class:`~fswmpc.logformat.LogFormatError` naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fswmpc.logformat import LogFormatError, log_number, read_run_manifest, read_weld_log
from fswmpc.trace import Trace

#: Columns of a weld log the report reads (the metrics' and the timing's).
REPORT_COLUMNS = (
    *("t_s", "t_cmd_s", "rpm_cmd", "z_cmd_mm", "T_degC", "T_ref_degC", "F_N", "F_ref_N", "guard_acted", "fallback"),
    *("state", "status", "action", "event"),
)


@dataclass(frozen=True)
class WeldReport:
    log: str
    ended: str  # the end row's event, or why there is none
    manifest: dict
    periods: int
    held: int
    degraded: int
    late: int
    skipped: int
    jitter_ms: dict[str, float]
    latency_ms: dict[str, float]
    events: list[dict] = field(default_factory=list)  # supervisor events: t_s, action, event
    exit_steps: list[dict] = field(default_factory=list)
    metrics: dict | None = None
    shadow: dict | None = None
    #: what held (or degraded, or aborted) periods were attributed to, from the log's ``cause``:
    #: kind ("host late", "force stale", "probe open", a rule's code, ...) -> periods
    held_causes: dict[str, int] = field(default_factory=dict)
    #: the loop's wake-up lateness (``late_ms``) over the periods that logged it [ms]
    wakeup_late_ms: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The report as JSON-able values (a figure with no sample, NaN here, is None)."""
        return _json_safe(dict(self.__dict__))


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    return v


def _pct(a: np.ndarray) -> dict[str, float]:
    if not len(a):
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(np.max(a))}


def shadow_summary(trace) -> dict | None:
    """How far the shadow's commands were from the ones sent (None without a shadow)."""
    if "rpm_shadow" not in trace:
        return None
    on = np.isfinite(trace["rpm_shadow"])
    if not on.any():
        return None
    dr = np.abs(trace["rpm_cmd"][on] - trace["rpm_shadow"][on])
    dz = np.abs(trace["z_cmd_mm"][on] - trace["z_shadow_mm"][on])
    return {
        "periods": int(on.sum()),
        "rpm_diff_mean": float(dr.mean()),
        "rpm_diff_max": float(dr.max()),
        "z_diff_mean_mm": float(dz.mean()),
        "z_diff_max_mm": float(dz.max()),
    }


def cause_kinds(cause: str) -> list[str]:
    """The kinds of a period's ``cause`` (``host late 42 ms; force stale: newest ...`` ->
    ``["host late", "force stale"]``); a rule's text counts by its code (``P01``)."""
    out = []
    for part in (p.strip() for p in (cause or "").split(";")):
        if not part:
            continue
        words = part.replace(":", " ").split()
        if part.startswith("host late"):
            out.append("host late")
        elif len(words) >= 2 and words[1] in ("silent", "stale", "frozen", "open", "saturated"):
            out.append(f"{words[0]} {words[1]}")
        elif words and len(words[0]) == 3 and words[0][0].isalpha() and words[0][1:].isdigit():
            out.append(words[0])
        else:
            out.append(part[:40])
    return list(dict.fromkeys(out))


def _held_causes(periods: list[dict]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for r in periods:
        if r.get("action") in ("hold", "degrade", "abort"):
            for kind in cause_kinds(r.get("cause") or "") or ["(not attributed)"]:
                counts[kind] = counts.get(kind, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))


def weld_report(log_path: str | Path) -> WeldReport:
    path = Path(log_path)
    log = read_weld_log(path, REPORT_COLUMNS)
    rows, periods, end = log.rows, log.periods, log.end
    if end is not None:
        ended = end["event"] or ""
    else:
        ended = "no end row: the weld was cut short (crash or kill -9)" + (
            "; the last row was incomplete and is left out" if log.cut else ""
        )
    run = read_run_manifest(path)
    manifest, recipe = run.data, run.recipe
    Ts = recipe.control_period_s
    trace = Trace.from_rows(periods, run.scenario, recipe, manifest.get("controller", ""))
    t = trace["t_s"] if periods else np.zeros(0)
    gaps = np.diff(t)
    late = int(np.count_nonzero(gaps > 1.5 * Ts))
    skipped = int(np.sum(np.maximum(np.round(gaps / Ts) - 1, 0)))
    m = trace.metrics()
    return WeldReport(
        log=str(path),
        ended=ended,
        manifest={k: v for k, v in manifest.items() if k != "recipe"} | {"recipe": manifest["recipe"]["path"]},
        periods=len(periods),
        held=sum(r["action"] == "hold" for r in periods),
        degraded=sum(r["action"] == "degrade" for r in periods),
        late=late,
        skipped=skipped,
        jitter_ms=_pct(np.abs(gaps - Ts) * 1e3),
        latency_ms=_pct((trace["t_cmd_s"] - t) * 1e3 if periods else np.zeros(0)),
        events=[
            {"t_s": log_number(r["t_s"]), "action": r["action"], "state": r["state"], "event": r["event"]}
            for r in periods
            if r["event"]
        ],
        exit_steps=[
            {"t_s": log_number(r["t_s"]), "ok": r["status"] == "ok", "step": r["event"]}
            for r in rows
            if r["action"] == "exit"
        ],
        metrics=m.as_dict() if m is not None else None,
        held_causes=_held_causes(periods),
        wakeup_late_ms=_pct(np.array([v for r in periods if (v := log_number(r.get("late_ms") or "")) == v])),
        shadow=shadow_summary(trace),
    )


def plot_report(log_path: str | Path, png: str | Path) -> None:
    """Temperature and force against their set-points, the commands (and the shadow's), holds shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_weld_log(log_path, REPORT_COLUMNS).periods
    # a weld that ended before its first period (a start-up check) gets empty panels
    trace = Trace.from_rows(rows, None, None, names=None if rows else ("t_s",))
    t = trace["t_s"]
    col = {
        k: trace.column(k)
        for k in ("T_degC", "T_ref_degC", "F_N", "F_ref_N", "rpm_cmd", "z_cmd_mm", "rpm_shadow", "z_shadow_mm")
    }
    try:  # the recipe names the figure and gives the quality windows; a log without a manifest: the paper's
        run = read_run_manifest(log_path)
        recipe, recipe_name = run.recipe, Path(str(run.data["recipe"]["path"])).stem
    except (LogFormatError, KeyError, TypeError):
        from fswmpc.recipe import load_recipe

        recipe, recipe_name = load_recipe(), None
    windows = {"T_ref_degC": recipe.weld.T_window_degC, "F_ref_N": recipe.weld.F_window_N}
    fig, ax = plt.subplots(4, 1, sharex=True, figsize=(8, 9))
    panels = (
        ("T_degC", "T_ref_degC", None, "temperature [\N{DEGREE SIGN}C]"),
        ("F_N", "F_ref_N", None, "axial force [N]"),
        ("rpm_cmd", None, "rpm_shadow", "w* [rpm]"),
        ("z_cmd_mm", None, "z_shadow_mm", "z* [mm]"),
    )
    held = np.array([r["action"] != "continue" for r in rows])
    for a, (y, ref, shadow, label) in zip(ax, panels, strict=True):
        a.plot(t, col[y], lw=1.0, color="tab:blue" if ref else "tab:purple", label="measured" if ref else "sent")
        if ref:
            a.plot(t, col[ref], "k--", lw=0.8, label="set-point")
            w = windows[ref]
            a.fill_between(t, col[ref] - w, col[ref] + w, color="tab:green", alpha=0.12, lw=0, label="quality window")
        if shadow and np.isfinite(col[shadow]).any():
            a.plot(t, col[shadow], lw=0.8, alpha=0.8, label="shadow (not sent)")
        if held.any():
            a.fill_between(t, 0, 1, where=held, transform=a.get_xaxis_transform(), color="0.85", label="hold/degrade")
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[-1].set_xlabel("time since the first period [s]")
    handles: dict[str, object] = {}  # one legend for the figure: each label once
    for a in ax:
        for h, lab in zip(*a.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    name = Path(log_path).name
    fig.suptitle(f"weld log {name}, recipe {recipe_name}" if recipe_name else f"weld log {name} (no run manifest)")
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="upper center", ncol=len(handles), fontsize=7,
                   bbox_to_anchor=(0.5, 0.962))  # fmt: skip
    fig.tight_layout(rect=(0, 0, 1, 0.945))
    fig.savefig(png, dpi=120)
    plt.close(fig)
