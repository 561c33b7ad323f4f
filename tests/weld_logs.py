"""Weld logs and run manifests as ``fswmpc weld`` leaves them, made in virtual time.

:func:`virtual_weld` runs the live weld's loop (supervisor, exit sequence, log writer) on the
simulated cell in virtual time and writes the run manifest before and after it, as
:func:`fswmpc.runtime.procedure.weld_on_cell` does on a cell: a 20 s weld takes well under a
second. ``freeze_force_at_s`` sticks the force reading at its value from then on (the supervisor
aborts on it). :func:`killed` is what ``kill -9`` leaves of a weld: the whole rows written up to
the kill, no exit or end row, and the manifest as it was written at the start.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from fswmpc.cellio import VirtualClock
from fswmpc.controllers import make_controller
from fswmpc.models.io import SimulatedIO
from fswmpc.models.simulated_cell import SimulatedCell
from fswmpc.runtime.control import plan_for
from fswmpc.runtime.log import WeldLogWriter
from fswmpc.runtime.manifest import finish_manifest, manifest_path, start_manifest
from fswmpc.runtime.run import run_weld


class _FrozenForceIO(SimulatedIO):
    """The simulated cell whose force reading sticks at its value from ``freeze_at_s`` on."""

    def __init__(self, cell, clock, freeze_at_s: float | None):
        super().__init__(cell, clock)
        self.freeze_at_s = freeze_at_s
        self._frozen: float | None = None

    def measure(self, t_s):
        m = super().measure(t_s)
        if self.freeze_at_s is not None and t_s >= self.freeze_at_s:
            if self._frozen is None:
                self._frozen = m.F_N
            m = dataclasses.replace(m, F_N=self._frozen)
        return m


def virtual_weld(
    path: Path,
    recipe,
    scenario,
    duration_s: float,
    controller: str = "integral",
    freeze_force_at_s: float | None = None,
) -> str:
    """Weld ``scenario`` for ``duration_s`` into the log ``path`` with its manifest; returns the status."""
    sc = scenario.with_duration(duration_s) if duration_s > scenario.settle_s else scenario
    clock = VirtualClock()
    io = _FrozenForceIO(SimulatedCell(recipe, sc), clock, freeze_force_at_s)
    ctrl = make_controller(controller, recipe)
    with WeldLogWriter(path) as log:
        manifest = start_manifest(
            path,
            recipe,
            controller=ctrl.name,
            shadow=None,
            switch_to=None,
            switch_at_s=None,
            scenario=scenario.name,
            duration_s=duration_s,
            feedback="probe",
            cell="virtual cell",
            cell_file=None,
            faults=[],
        )
        res = run_weld(recipe, ctrl, io, plan_for(sc, recipe), duration_s, clock=clock, log=log)
    finish_manifest(path, manifest, res.status, res.reason, res.exit_code)
    return res.status


def killed(src: Path, dst: Path, at_s: float) -> Path:
    """The log and manifest of ``src`` as ``kill -9`` at ``at_s`` leaves them (at ``dst``)."""
    lines = src.read_text().splitlines(keepends=True)
    kept = [lines[0]]
    for line in lines[1:]:
        if float(line.split(",", 1)[0]) >= at_s:
            break
        kept.append(line)
    dst.write_text("".join(kept))
    manifest = json.loads(manifest_path(src).read_text())
    for key in ("reason", "exit_code", "ended_utc"):
        manifest.pop(key, None)
    manifest["log"] = dst.name
    manifest["status"] = None  # what start_manifest wrote
    manifest_path(dst).write_text(json.dumps(manifest, indent=2))
    return dst
