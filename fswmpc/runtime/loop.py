"""The live weld loop: clock, cell I/O, supervisor, controller and log, once per control period.

The cell I/O and the clock are injected, so the same loop welds on the real
cell (drivers + wall clock), against the virtual cell, or in virtual time on
the simulated cell in tests.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Protocol

import numpy as np

from fswmpc.controllers import Controller, Plan
from fswmpc.loop import ControlLoop
from fswmpc.measurement import Measurement
from fswmpc.models.cell import SimulatedCell
from fswmpc.recipe import Recipe
from fswmpc.runtime.log import WeldLog
from fswmpc.runtime.supervisor import Supervisor
from fswmpc.scenarios import Scenario


class CellIO(Protocol):
    """What the weld loop needs from a cell."""

    def measure(self, t_s: float) -> Measurement: ...

    def send(self, t_s: float, rpm: float, z_mm: float) -> None: ...

    def link_ok(self) -> bool: ...


class Clock(Protocol):
    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class WallClock:
    """Monotonic wall clock; sleeps until each control instant."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        dt = t - time.monotonic()
        if dt > 0:
            time.sleep(dt)


class VirtualClock:
    """Time that jumps to each control instant (for tests and offline replays)."""

    def __init__(self, t0: float = 0.0):
        self.t = t0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


class SimulatedIO:
    """The simulated cell behind the :class:`CellIO` interface."""

    def __init__(self, cell: SimulatedCell):
        self.cell = cell

    def measure(self, t_s: float) -> Measurement:
        self.cell.advance_to(t_s)
        return self.cell.measure(t_s)

    def send(self, t_s: float, rpm: float, z_mm: float) -> None:
        self.cell.command(t_s, rpm, z_mm)

    def link_ok(self) -> bool:
        return True


@dataclass(frozen=True)
class WeldResult:
    status: str  # completed | aborted | interrupted
    reason: str
    ticks: int
    hold_ticks: int
    overruns: int  # periods whose work ended after the next period began
    max_tick_ms: float
    rows: list[dict] = field(repr=False, default_factory=list)  # what was logged, period by period

    def trace(self) -> dict[str, np.ndarray]:
        """The numeric columns of ``rows`` as arrays (the trace the metrics read)."""
        keys = [k for k, v in self.rows[0].items() if isinstance(v, int | float)] if self.rows else []
        return {k: np.array([float(r[k]) for r in self.rows]) for k in keys}

    def metrics(self, scenario: Scenario, recipe: Recipe):
        """The simulator's metrics (:mod:`fswmpc.metrics`) of this weld's trace."""
        from fswmpc.metrics import compute_metrics

        return compute_metrics(SimpleNamespace(trace=self.trace(), scenario=scenario, recipe=recipe))


def run_weld(
    recipe: Recipe,
    controller: Controller,
    io: CellIO,
    plan: Plan,
    duration_s: float,
    *,
    clock: Clock | None = None,
    log: WeldLog | None = None,
    supervisor: Supervisor | None = None,
) -> WeldResult:
    """Weld for ``duration_s`` (traverse time) or until the supervisor aborts."""
    clock = clock or WallClock()
    supervisor = supervisor or Supervisor(recipe)
    loop = ControlLoop(controller, recipe)
    Ts = recipe.control_period_s
    n = int(round(duration_s / Ts))
    t0 = clock.now()
    holds = overruns = 0
    max_ms = 0.0
    rows: list[dict] = []
    extras = getattr(io, "extras", None)
    status, reason = "completed", ""
    started = holding = False
    k = 0
    try:
        for k in range(n):
            t_tick = t0 + k * Ts
            clock.sleep_until(t_tick)
            t = k * Ts
            w0 = time.perf_counter()
            meas = io.measure(t)
            verdict = supervisor.check(meas, io.link_ok())
            event = ""
            if verdict.action == "abort":
                status, reason = "aborted", verdict.text
                row = _row(t, meas, plan, loop.rpm_sent, loop.z_sent, "", "abort", reason)
                row.update(guard_acted=0.0, fallback=0.0, **(extras() if extras else {}))
                rows.append(row)
                if log is not None:
                    log.write(row)
                break
            if verdict.action == "continue" and (not started or holding):
                loop.start(t, meas, plan)  # bumpless (re)start from what the actuators do now
                event = "resume" if started else "start"
                started, holding = True, False
            guard = fallback = 0.0
            if verdict.action == "continue":
                tick = loop.tick(t, meas)
                rpm, z, status_txt = tick.rpm_cmd, tick.z_cmd_mm, tick.result.status
                solve = tick.result.solve_ms
                guard, fallback = float(tick.guard_acted), float(status_txt == "fallback")
            else:
                holds += 1
                if not holding:
                    event = verdict.text
                holding = True
                rpm, z, status_txt, solve = loop.rpm_sent, loop.z_sent, "hold", None
            io.send(t, rpm, z)
            step_ms = (time.perf_counter() - w0) * 1e3
            max_ms = max(max_ms, step_ms)
            row = _row(t, meas, plan, rpm, z, status_txt, verdict.action, event, step_ms, solve)
            row.update(guard_acted=guard, fallback=fallback, **(extras() if extras else {}))
            rows.append(row)
            if log is not None:
                log.write(row)
            if clock.now() - t_tick > Ts:
                overruns += 1
    except KeyboardInterrupt:
        status, reason = "interrupted", "interrupted by the operator"
    finally:
        if log is not None:
            log.close()
    return WeldResult(status, reason, k + 1, holds, overruns, max_ms, rows)


def _row(t, meas, plan, rpm, z, status, action, event, step_ms=float("nan"), solve_ms=None) -> dict:
    return {
        "t_s": t,
        "rpm_cmd": rpm,
        "z_cmd_mm": z,
        "T_probe_degC": meas.T_probe_degC,
        "T_shoulder_degC": meas.T_shoulder_degC,
        "F_N": meas.F_N,
        "T_ref_degC": plan.T_ref.value(t),
        "F_ref_N": plan.F_ref.value(t),
        "rpm_applied": meas.rpm_applied,
        "z_applied_mm": meas.z_applied_mm,
        "step_ms": step_ms,
        "solve_ms": float("nan") if solve_ms is None else solve_ms,
        "T_degC": plan.temperature(meas),
        "status": status,
        "action": action,
        "event": event,
    }
