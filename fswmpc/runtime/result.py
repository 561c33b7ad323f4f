"""How a weld ended: :class:`WeldResult`, the one result of a live weld and of a simulation's run,
and the exit status each ending gives the command line."""

from __future__ import annotations

import math
import traceback
from dataclasses import dataclass, field

from fswmpc.cellio import CellNotReady, StopRequest
from fswmpc.recipe import Recipe
from fswmpc.runtime.control import ControllerFailed
from fswmpc.runtime.exit import ExitStep
from fswmpc.runtime.log import LogWriteError
from fswmpc.runtime.safety import reason as rule_reason
from fswmpc.scenarios import Scenario
from fswmpc.trace import Trace

__all__ = ["EXIT_SEQUENCE_FAILED", "EXIT_STATUS", "WeldResult", "ending"]

#: The exit status of a weld (``fswmpc weld``'s, and the manifest's ``exit_code``) by how it ended ...
EXIT_STATUS = {"completed": 0, "aborted": 1, "interrupted": 130}
#: ... unless its exit sequence failed (a step not confirmed: the cell may not be in a safe state),
#: which overrides every other ending. 2 is the command line's code for bad input (no weld).
EXIT_SEQUENCE_FAILED = 4


@dataclass(frozen=True)
class WeldResult:
    status: str  # completed | aborted | interrupted
    reason: str
    ticks: int  # control periods run
    hold_ticks: int
    degraded_ticks: int
    overruns: int  # periods that started late
    skipped: int  # periods skipped after a late one
    max_tick_ms: float
    rows: list[dict] = field(repr=False, default_factory=list)  # the control periods, as logged
    exit_steps: tuple[ExitStep, ...] = ()
    events: tuple[tuple[float, str, str], ...] = ()  # supervisor state changes (t, state, why)
    error: str = ""  # traceback of an unexpected exception (the weld was stopped safely)
    clock_t0: float = math.nan  # the clock's reading at loop time 0 (the first period)
    observed: tuple[tuple[float, str, str], ...] = ()  # supervise="observe": (t, action, why) it would have
    log_error: str = ""  # the first failure to write the log (rows after it may be missing from the file)

    @property
    def exit_ok(self) -> bool:
        return bool(self.exit_steps) and all(s.ok for s in self.exit_steps)

    @property
    def exit_code(self) -> int:
        """0 completed, 1 aborted, 130 interrupted; 4 (:data:`EXIT_SEQUENCE_FAILED`) whenever a step of
        the exit sequence failed, however the weld ended."""
        if self.exit_steps and not self.exit_ok:
            return EXIT_SEQUENCE_FAILED
        return EXIT_STATUS[self.status]

    def trace(self, scenario: Scenario | None = None, recipe: Recipe | None = None) -> Trace:
        """This weld's :class:`~fswmpc.trace.Trace` (the one record the metrics, plots and reports read)."""
        return Trace.from_rows(self.rows, scenario, recipe)

    def metrics(self, scenario: Scenario, recipe: Recipe):
        """The simulator's metrics (:mod:`fswmpc.metrics`) of this weld's trace; None if it ended
        before the scenario's settling window was over (nothing to measure)."""
        return self.trace(scenario, recipe).metrics()


def ending(exc: BaseException, stop: StopRequest) -> tuple[str, str, str]:
    """(status, reason, traceback) of a run an exception ended, by the safety table's rule for each;
    the traceback only of an exception nobody expected (S04: the cell was stopped safely first)."""
    if isinstance(exc, CellNotReady):
        if stop.requested:
            return "interrupted", rule_reason("S02", f"{stop.reason} before the loops closed"), ""
        text = str(exc)
        return "aborted", text if text.startswith("S01") else rule_reason("S01", text), ""
    if isinstance(exc, ControllerFailed):
        return "aborted", rule_reason("C01", str(exc)), ""
    if isinstance(exc, LogWriteError):  # e.g. the disk is full: a weld that cannot be logged is stopped
        return "aborted", rule_reason("S04", str(exc)), ""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", rule_reason("S02", "interrupted (KeyboardInterrupt)"), ""
    return "aborted", rule_reason("S04", f"{type(exc).__name__}: {exc}"), traceback.format_exc()
