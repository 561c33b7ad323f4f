"""The weld procedure on a cell: open the drivers, run the supervised loop, always end safely.

:func:`weld_on_cell` is what ``fswmpc weld`` runs: against a virtual cell
started in this process (default) or against the real cell a cell file
describes. The drivers cannot tell the two apart. The procedure is:
prepare (plunge, tare, traverse), arm, weld, exit sequence, end row; the
operator's SIGINT / SIGTERM become a stop request that the loop honours at
its next period (:func:`operator_signals`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import sys
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from fswmpc.controllers import make_controller
from fswmpc.drivers.config import CellConfig
from fswmpc.drivers.interfaces import DriverError
from fswmpc.loop import plan_for
from fswmpc.recipe import Recipe
from fswmpc.runtime.cellio import StopRequest
from fswmpc.runtime.log import WeldLogWriter
from fswmpc.runtime.loop import WeldResult, run_weld
from fswmpc.runtime.manifest import finish_manifest, start_manifest
from fswmpc.scenarios import Scenario


@contextlib.contextmanager
def operator_signals(stop: StopRequest) -> Iterator[StopRequest]:
    """SIGINT and SIGTERM request a stop (no exception is raised into the loop or the exit sequence).

    A second signal while the exit sequence runs only says so: the safe stop is never cut short.
    """

    def handler(signum, frame) -> None:
        name = signal.Signals(signum).name
        if stop.requested:
            sys.stderr.write(f"{name}: the exit sequence is running; the cell is being stopped safely\n")
            return
        stop.request(f"operator stop ({name})")

    old = {}
    try:
        for s in (signal.SIGINT, signal.SIGTERM):
            old[s] = signal.signal(s, handler)
    except ValueError:  # not the main thread: the caller handles signals
        pass
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)


#: The virtual cell's plunge [s]. Its program starts when the cell starts, so this must cover
#: opening the drivers, the first robot frame and the 0.3 s tare; at 1 s a loaded 2-core machine
#: sometimes let the traverse begin during the tare (refused safely, rule S01).
VIRTUAL_PLUNGE_S = 2.0


class CellOpenError(RuntimeError):
    """The cell's devices could not be opened; no weld was started (the message names the device)."""


@dataclass(frozen=True)
class WeldOutcome:
    result: WeldResult
    controller: str
    scenario: Scenario
    cell: str  # "virtual cell" or the cell file
    log_path: Path
    driver_errors: list[tuple[float, str]] = field(default_factory=list)
    driver_error_count: int = 0


def weld_on_cell(
    recipe: Recipe,
    controller: str,
    scenario: Scenario,
    duration_s: float,
    log_path: Path,
    *,
    config: CellConfig | None = None,
    config_name: str = "",
    faults=(),
    feedback: str = "probe",
    stop: StopRequest | None = None,
    approach_s: float = VIRTUAL_PLUNGE_S,
    shadow: str | None = None,
    switch_to: str | None = None,
    switch_at_s: float | None = None,
    live: bool = False,
) -> WeldOutcome:
    """One supervised weld; returns however it ended (the cell has been stopped safely)."""
    from fswmpc.drivers.runner import DriverCell

    stop = stop or StopRequest()
    ctrl = make_controller(controller, recipe)
    # a weld shorter than the settling window keeps the scenario's window: it has no metrics
    sc = scenario.with_duration(duration_s) if duration_s > scenario.settle_s else scenario
    with ExitStack() as stack:
        if config is None:
            from fswmpc.drivers.virtual.cell import VirtualCell, VirtualOptions

            where = "virtual cell"
            opts = VirtualOptions(approach_s=approach_s, traverse_s=duration_s + 1.0)
            try:
                virtual = stack.enter_context(VirtualCell(recipe, sc, faults=faults, options=opts))
            except RuntimeError as exc:  # its Modbus server did not come up
                raise CellOpenError(f"cannot start the virtual cell: {exc}") from exc
            config = virtual.cell_config()
        else:
            where = config_name or "cell"
        log = stack.enter_context(WeldLogWriter(log_path))
        manifest = start_manifest(
            log_path,
            recipe,
            controller=ctrl.name,
            shadow=shadow,
            switch_to=switch_to,
            switch_at_s=switch_at_s,
            scenario=scenario.name,
            duration_s=duration_s,
            feedback=feedback,
            cell=where,
            cell_file=config_name or None,
            faults=[dataclasses.asdict(f) for f in faults],
        )
        try:
            cell = stack.enter_context(DriverCell(config, feedback=feedback))
        except (DriverError, OSError) as exc:  # nothing has moved: the loops never closed
            finish_manifest(log_path, manifest, "not started", f"{type(exc).__name__}: {exc}", 2)
            raise CellOpenError(f"cannot open the drivers of the {where}: {exc}") from exc
        view = None
        if live:
            from fswmpc.runtime.live import LiveView

            title = f"fswmpc weld: {ctrl.name} on {scenario.name} ({where})" + (f", shadow {shadow}" if shadow else "")
            view = stack.enter_context(LiveView(title, duration_s, recipe.control_period_s))
        result = run_weld(
            recipe,
            ctrl,
            cell,
            plan_for(sc, recipe, feedback),
            duration_s,
            log=log,
            stop=stop,
            shadow=make_controller(shadow, recipe) if shadow else None,
            switch_to=make_controller(switch_to, recipe) if switch_to else None,
            switch_at_s=switch_at_s if switch_to else None,
            on_period=view.update if view is not None else None,
        )
        errors, count = list(cell.errors), cell.error_count
        finish_manifest(log_path, manifest, result.status, result.reason, result.exit_code)
    return WeldOutcome(result, ctrl.name, sc, where, Path(log_path), errors, count)
