"""What the live supervisor would have done in each draw of a batch: its own rules, replayed.

The per-draw simulator runs the supervisor in observe mode inside the weld loop
(:func:`fswmpc.runtime.run.run_weld`); observing never changes the run, so the same
decisions follow from the run's record afterwards. This replays one draw's periods through a
:class:`fswmpc.runtime.supervisor.Supervisor`, with the cell status the simulated cell's I/O
reports (:class:`fswmpc.models.io.SimulatedIO`, on the recorded applied commands), and
keeps what observe mode keeps: each change of decision other than ``continue``, until the
first abort.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

from fswmpc.cellio import VirtualClock
from fswmpc.measurement import Measurement
from fswmpc.models.io import SimulatedIO
from fswmpc.recipe import Recipe
from fswmpc.runtime.supervisor import Supervisor
from fswmpc.scenarios import Scenario
from fswmpc.trace import Trace


def observed_decisions(
    recipe: Recipe, scenario: Scenario, trace: Trace, degraded: tuple[int, str] | None = None
) -> tuple[tuple[float, str, str], ...]:
    """``(t, action, why)`` of every change of the supervisor's decision over ``trace`` (observe mode).

    ``degraded``: (period, text) at which the paper's law took over from the run's controller
    (the loop reports it to the supervisor from the next period on).
    """
    sup = Supervisor(recipe)
    clock = VirtualClock()
    cell = SimpleNamespace(applied=(math.nan, math.nan), scenario=scenario)
    io = SimulatedIO(cell, clock)
    cols = [trace[c] for c in ("t_s", "T_probe_degC", "T_shoulder_degC", "F_N", "rpm_applied", "z_applied_mm")]
    rpm_cmd, z_cmd = trace["rpm_cmd"], trace["z_cmd_mm"]
    L = recipe.limits
    rpm_sent = min(max(float(cols[4][0]), L.rpm_min), L.rpm_max)  # the loop's start: the applied, bounded
    z_sent = min(max(float(cols[5][0]), L.z_min_mm), L.z_max_mm)
    observed: list[tuple[float, str, str]] = []
    last_seen: tuple = ("continue", ())
    live = True
    for k in range(trace.n):
        t, T, Ts_, F, rpm, z = (float(c[k]) for c in cols)
        cell.applied = (rpm, z)
        clock.t = t
        st = io.status()
        meas = Measurement(t, T, Ts_, F, rpm, z, position_mm=st.position_mm)
        if k == 0:
            v = sup.arm(t, Measurement(t, T, Ts_, F, rpm, z), st)
            if v.action != "continue":
                observed.append((t, "abort", v.text))
                live = False
        if live:
            why = degraded[1] if degraded is not None and k > degraded[0] else ""
            seen = sup.check(t, meas, st, rpm_sent, z_sent, why)
            key = (seen.action, seen.codes)
            if key != last_seen and seen.action != "continue":
                observed.append((t, seen.action, seen.text))
            last_seen = key
            live = seen.action != "abort"
        rpm_sent, z_sent = float(rpm_cmd[k]), float(z_cmd[k])
    return tuple(observed)
