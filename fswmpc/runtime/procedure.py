"""The weld procedure on a cell: open the drivers, run the supervised loop, always end safely.

:func:`weld_on_cell` is what ``fswmpc weld`` runs: against a virtual cell
in its own child process (default: :class:`~fswmpc.drivers.virtual.process.CellProcess`,
stopped on every way out, its robot's own safe stop if this process is killed) or against the
real cell a cell file describes. The drivers cannot tell the two apart. The procedure is:
prepare (plunge, tare, traverse), arm, weld, exit sequence, end row; the
operator's SIGINT / SIGTERM, and any other signal that would end the process
(SIGHUP, SIGQUIT, ...), become a stop request that the loop honours at its
next period (:func:`operator_signals`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from fswmpc.cellio import StopRequest
from fswmpc.controllers import make_controller
from fswmpc.drivers.config import CellConfig
from fswmpc.drivers.interfaces import DriverError
from fswmpc.recipe import Recipe
from fswmpc.runtime.control import plan_for
from fswmpc.runtime.log import WeldLogWriter
from fswmpc.runtime.manifest import finish_manifest, start_manifest
from fswmpc.runtime.result import WeldResult
from fswmpc.runtime.run import run_weld
from fswmpc.scenarios import Scenario

#: The operator's stops (rule S02): always caught, whatever the weld was started with.
OPERATOR_SIGNALS = ("SIGINT", "SIGTERM")
#: Every other signal whose default action ends the process and that a handler can catch:
#: each stops the weld as SIGTERM does, unless it would not have ended it (the weld was started
#: with it ignored, as ``nohup`` does for SIGHUP, or another handler of the program has it).
OTHER_ENDING_SIGNALS = (
    "SIGHUP",  # the terminal hung up (closed window, lost ssh session)
    "SIGQUIT",  # Ctrl-\ on the terminal (its default also dumps core)
    "SIGUSR1",
    "SIGUSR2",
    "SIGALRM",
    "SIGVTALRM",
    "SIGPROF",
    "SIGXCPU",  # the CPU-time limit (ulimit -t)
    "SIGIO",  # SIGPOLL on Linux
    "SIGPWR",
    "SIGSTKFLT",
    "SIGEMT",
    "SIGLOST",
)
# Not caught, on purpose: SIGKILL and SIGSTOP cannot be (the robot program's own watchdog stops the
# cell when the host's frames stop, docs/protocols/robot.md); SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGTRAP,
# SIGSYS and SIGABRT come from the process's own crash, after which no handler can run the exit safely
# (the robot's watchdog again); SIGPIPE and SIGXFSZ are ignored by Python from the start, so a closed
# output pipe or a file-size limit is an error of that write (EPIPE, EFBIG), handled where it is
# written; SIGCHLD, SIGURG, SIGWINCH, SIGCONT do not end a process, and SIGTSTP, SIGTTIN, SIGTTOU
# suspend it (a suspended host leaves the cell to the robot's watchdog as well).


def stop_signals() -> tuple[signal.Signals | int, ...]:
    """The signals :func:`operator_signals` may catch on this platform: ``OPERATOR_SIGNALS``, then
    ``OTHER_ENDING_SIGNALS`` and the real-time signals (their default ends the process too)."""
    out: list[signal.Signals | int] = [
        getattr(signal, n) for n in (*OPERATOR_SIGNALS, *OTHER_ENDING_SIGNALS) if hasattr(signal, n)
    ]
    if hasattr(signal, "SIGRTMIN") and hasattr(signal, "SIGRTMAX"):
        out.extend(range(int(signal.SIGRTMIN), int(signal.SIGRTMAX) + 1))
    return tuple(dict.fromkeys(out))


def signal_name(signum: int) -> str:
    """``SIGHUP``, ``SIGRTMIN+3``, ... (real-time signals have no name of their own)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        rt = getattr(signal, "SIGRTMIN", None)
        return f"SIGRTMIN+{signum - int(rt)}" if rt is not None and signum > rt else f"signal {signum}"


def _say(text: str) -> None:
    """To stderr from a signal handler: one unbuffered write (no reentrant buffered I/O), and a
    terminal that has hung up (SIGHUP) or a closed stderr is no reason to stop anything."""
    try:
        os.write(2, text.encode(errors="replace"))
    except OSError:
        pass


@contextlib.contextmanager
def operator_signals(stop: StopRequest) -> Iterator[StopRequest]:
    """Every catchable signal that would end the process requests a stop instead (rule S02): the
    loop honours it at its next period and the exit sequence runs. No exception is raised into the
    loop or the exit sequence.

    SIGINT and SIGTERM are always caught; every other signal of :func:`stop_signals` only if it
    still has its default action (one that would end the process), so ``nohup``'s ignored SIGHUP
    stays ignored and a profiler's SIGPROF stays the profiler's. A second signal while the exit
    sequence runs only says so: the safe stop is never cut short. Outside the main thread (where
    signals cannot be handled) nothing is installed: the caller handles signals.
    """
    operator = {getattr(signal, n) for n in OPERATOR_SIGNALS}

    def handler(signum, frame) -> None:
        name = signal_name(signum)
        if stop.requested:
            _say(f"{name}: the exit sequence is running; the cell is being stopped safely\n")
            return
        stop.request(f"operator stop ({name})")

    old = {}
    try:
        for s in stop_signals():
            try:
                if s not in operator and signal.getsignal(s) is not signal.SIG_DFL:
                    continue
                old[s] = signal.signal(s, handler)
            except OSError:  # not catchable on this system after all
                continue
    except ValueError:  # not the main thread: the caller handles signals
        pass
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


#: The virtual cell's plunge [s]. Its program starts when the cell starts, so this must cover
#: opening the drivers, the first robot frame and the 0.3 s tare; at 1 s a loaded 2-core machine
#: sometimes let the traverse begin during the tare (refused safely, rule S01).
VIRTUAL_PLUNGE_S = 2.0


class CellOpenError(RuntimeError):
    """The weld could not start: the cell's devices could not be opened, or its run manifest not
    written (the message names which); nothing moved."""


#: Disk space held beside the log for the weld's end (fswmpc.runtime.log): the exit sequence's rows,
#: the end row and the finished manifest (the recipe's and the cell file's text, a few kB each).
LOG_RESERVE_BYTES = 256 * 1024


@dataclass(frozen=True)
class WeldOutcome:
    result: WeldResult
    controller: str
    scenario: Scenario
    cell: str  # "virtual cell" or the cell file
    log_path: Path
    driver_errors: list[tuple[float, str]] = field(default_factory=list)
    driver_error_count: int = 0
    #: what of the weld's record could not be written (the log's end, the finished manifest, ...):
    #: the weld itself ended as ``result`` says
    record_errors: tuple[str, ...] = ()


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
    """One supervised weld; returns however it ended (the cell has been stopped safely).

    Once the loops have closed, nothing after the weld -- finishing the manifest on a full disk,
    closing the drivers, a terminal gone away under the live view -- can lose the result: such a
    failure is returned in :attr:`WeldOutcome.record_errors`.
    """
    from fswmpc.drivers.runner import DriverCell

    stop = stop or StopRequest()
    ctrl = make_controller(controller, recipe)
    # built before the cell starts: its robot program's plunge runs from then on, and an MPC takes
    # seconds to build on a loaded machine
    shadow_ctrl = make_controller(shadow, recipe) if shadow else None
    switch_ctrl = make_controller(switch_to, recipe) if switch_to else None
    # a weld shorter than the settling window keeps the scenario's window: it has no metrics
    sc = scenario.with_duration(duration_s) if duration_s > scenario.settle_s else scenario
    result: WeldResult | None = None
    record: list[str] = []
    errors: list[tuple[float, str]] = []
    count = 0
    where = "virtual cell" if config is None else config_name or "cell"
    try:
        with ExitStack() as stack:
            if config is None:  # in its own process, as a real cell is other hardware
                config = _start_virtual_cell(stack, recipe, sc, faults, approach_s, duration_s)
            log = stack.enter_context(WeldLogWriter(log_path, reserve_bytes=LOG_RESERVE_BYTES))
            started = {"controller": ctrl.name, "shadow": shadow, "switch_to": switch_to, "switch_at_s": switch_at_s}
            started |= {"scenario": scenario.name, "duration_s": duration_s, "feedback": feedback, "cell": where}
            started |= {"cell_file": config_name or None, "faults": [dataclasses.asdict(f) for f in faults]}
            manifest = _start_manifest(log, log_path, recipe, started)
            try:
                cell = stack.enter_context(DriverCell(config, feedback=feedback))
            except (DriverError, OSError) as exc:  # nothing has moved: the loops never closed
                with contextlib.suppress(OSError):
                    finish_manifest(log_path, manifest, "not started", f"{type(exc).__name__}: {exc}", 2)
                raise CellOpenError(f"cannot open the drivers of the {where}: {exc}") from exc
            view = None
            if live:
                title = f"fswmpc weld: {ctrl.name} on {scenario.name} ({where})" + (f", shadow {shadow}" * bool(shadow))
                view = stack.enter_context(_live_view(title, duration_s, recipe.control_period_s, record))
            handover = {"switch_to": switch_ctrl, "switch_at_s": switch_at_s if switch_to else None}
            on_period = view.update if view is not None else None
            plan = plan_for(sc, recipe, feedback)
            run = {"log": log, "stop": stop, "shadow": shadow_ctrl, "on_period": on_period, **handover}
            result = run_weld(recipe, ctrl, cell, plan, duration_s, **run)
            if result.log_error:
                record.append(f"not every row reached the log: {result.log_error}")
            errors, count = list(cell.errors), cell.error_count
            try:
                finish_manifest(log_path, manifest, result.status, result.reason, result.exit_code, result.log_error)
            except OSError as exc:
                record.append(f"the manifest was not finished: {_os_error(exc)}")
    except Exception as exc:  # after the weld (closing the drivers, ...): the result stands
        if result is None:
            raise
        record.append(f"after the weld: {type(exc).__name__}: {exc}")
    return WeldOutcome(result, ctrl.name, sc, where, Path(log_path), errors, count, tuple(record))


def _start_virtual_cell(stack: ExitStack, recipe: Recipe, sc: Scenario, faults, approach_s: float, duration_s: float):
    """The virtual cell in its own process (it stops when this one ends); its cell file."""
    from fswmpc.drivers.virtual.cell import VirtualOptions
    from fswmpc.drivers.virtual.process import CellProcess

    opts = VirtualOptions(approach_s=approach_s, traverse_s=duration_s + 1.0)
    try:
        virtual = stack.enter_context(CellProcess(recipe, sc, faults=list(faults), options=opts))
    except RuntimeError as exc:  # its Modbus server or its process did not come up
        raise CellOpenError(f"cannot start the virtual cell: {exc}") from exc
    return virtual.cell_config()


def _start_manifest(log: WeldLogWriter, log_path: Path, recipe: Recipe, started: dict):
    """The run manifest beside the log; a weld without its record does not start (e.g. a full disk)."""
    try:
        return start_manifest(log_path, recipe, **started)
    except OSError as exc:
        log.discard()
        raise CellOpenError(f"cannot write the run manifest: {_os_error(exc)}") from exc


def _os_error(exc: OSError) -> str:
    where = f"{exc.filename}: " if exc.filename is not None else ""
    return where + str(exc.strerror or exc)


@contextlib.contextmanager
def _live_view(title: str, duration_s: float, period_s: float, record: list[str]):
    """The operator's live view, which never stops the weld: a terminal that cannot be drawn on (it
    hung up, SIGHUP) is noted in ``record`` and the weld goes on without the view."""
    from fswmpc.runtime.live import LiveView

    view = LiveView(title, duration_s, period_s)
    try:
        view.__enter__()
    except Exception as exc:
        record.append(f"no live view: {type(exc).__name__}: {exc}")
        yield None
        return
    try:
        yield view
    finally:
        try:
            view.__exit__(None, None, None)
        except Exception as exc:
            record.append(f"the live view could not be closed: {type(exc).__name__}: {exc}")
