"""The child's side of :class:`~fswmpc.drivers.virtual.process.CellProcess`: the cell itself.

:func:`main` is the child (``python -m fswmpc.drivers.virtual.process``): it starts the
:class:`~fswmpc.drivers.virtual.cell.VirtualCell` its parent describes, reports its endpoints,
serves the parent's requests and, once the parent is gone, lets the robot run its own safe stop
before the devices stop (the process module's docstring). What it reports at the end
(:class:`CellReport`) is defined here, in a module the parent imports, so that it unpickles there.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import pickle
import select
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, BinaryIO

from fswmpc.drivers.virtual.pipe import REQUEST_TIMEOUT_S, START_TIMEOUT_S, recv, send

if TYPE_CHECKING:
    from fswmpc.drivers.virtual.cell import VirtualCell
    from fswmpc.drivers.virtual.robot_program import VirtualRobot

#: After its parent is gone, the longest the child waits for the robot's own safe stop [s]
#: beyond the plunge that is left (the watchdog, then the retract and the spindle ramp).
SAFE_STOP_WAIT_S = 30.0


@dataclass(frozen=True)
class RobotRecord:
    """What the virtual robot recorded (virtual-cell time tau, as :class:`VirtualRobot` keeps it)."""

    received: tuple[tuple[float, float, float], ...] = ()
    exit_log: tuple = ()
    program_stop: tuple[float, str] | None = None
    retracted_at: float | None = None
    spindle_stopped_at: float | None = None
    commands: int = 0
    naks: int = 0


@dataclass(frozen=True)
class CellReport:
    """The child's last word: its robot's record, and why a device stopped (if one did)."""

    robot: RobotRecord = field(default_factory=RobotRecord)
    errors: tuple[str, ...] = ()
    #: (cell time [s], length [s]) of each stall of the emulated devices (``streams.STALL_S``)
    stalls: tuple[tuple[float, float], ...] = ()


def _record(robot: VirtualRobot | None) -> RobotRecord:
    if robot is None:
        return RobotRecord()
    return RobotRecord(
        tuple(robot.received),
        tuple(robot.exit_log),
        robot.program_stop,
        robot.retracted_at,
        robot.spindle_stopped_at,
        robot.commands,
        robot.naks,
    )


def _parent_death_signal(sig: int) -> None:
    """Linux: have the kernel send ``sig`` when the parent dies (no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, sig, 0, 0, 0)  # PR_SET_PDEATHSIG


def _say(text: str) -> None:
    with contextlib.suppress(OSError):
        os.write(2, f"virtual cell (pid {os.getpid()}): {text}\n".encode())


class _Flag:
    """Set once, read by the loop that polls it: safe to set from a signal handler (no lock)."""

    __slots__ = ("_set",)

    def __init__(self) -> None:
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set


def _on_signals() -> _Flag:
    """Leave Ctrl-C and hang-ups to the weld; the flag returned is set on SIGTERM (the parent is gone)."""
    for s in (signal.SIGINT, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)  # the weld's to handle; it stops the cell through the pipe
    # a plain flag, not a threading.Event: a handler that takes a lock deadlocks when the signal
    # lands while this thread holds it (in Event.set, or in the handler itself on a second SIGTERM)
    gone = _Flag()

    def on_term(signum, frame) -> None:  # the parent died (PR_SET_PDEATHSIG), or was told to stop us
        gone.set()

    signal.signal(signal.SIGTERM, on_term)
    return gone


def _start_cell(out: BinaryIO) -> VirtualCell | None:
    """The cell the parent's ``start`` request describes, started; None if there is none to serve.

    A cell that cannot start is said on ``out`` (``failed``), so the parent raises why.
    """
    from fswmpc.drivers.virtual.cell import VirtualCell

    try:
        _, args = recv(0, START_TIMEOUT_S)
    except (EOFError, TimeoutError, OSError, pickle.UnpicklingError):
        return None
    try:
        return VirtualCell(**args).start()
    except Exception as exc:
        with contextlib.suppress(OSError):
            send(out, ("failed", f"{type(exc).__name__}: {exc}"))
        return None


def _report_ready(out: BinaryIO, cell: VirtualCell) -> None:
    """Tell the parent where the cell's devices are and when the cell started."""
    cfg_rtu = cell.cell_config(rtu=True) if cell.spindle.rtu_path else None
    info = {"endpoints": cell.endpoints, "t0": cell.t0, "config": cell.cell_config(), "config_rtu": cfg_rtu}
    send(out, ("ready", info))


def _next_request(requests: BinaryIO, gone: _Flag) -> tuple | None:
    """The parent's next request, None if none came within 0.1 s; a broken pipe sets ``gone``."""
    try:
        r, _, _ = select.select([requests], [], [], 0.1)
    except InterruptedError:
        return None
    if not r:
        return None
    try:
        return recv(0, REQUEST_TIMEOUT_S)
    except (EOFError, TimeoutError, OSError, pickle.UnpicklingError):
        gone.set()
        return None


def _serve(cell: VirtualCell, msg: tuple, out: BinaryIO, gone: _Flag) -> bool:
    """Answer one request on ``out``; True once ``stop`` has stopped the cell and sent its report.

    A request that fails is answered ``error``; an answer that cannot be written sets ``gone``.
    """
    what = msg[0]
    try:
        if what == "stop":
            _wait_exit(cell, msg[1])
            cell.stop()
            errors = tuple(repr(e) for e in cell._errors)
            stalls = tuple(getattr(getattr(cell, "streams", None), "stalls", ()))
            send(out, ("stopped", CellReport(_record(cell.robot), errors, stalls)))
            return True
        if what == "inject":
            send(out, ("ok", cell.inject(msg[1], msg[2], **msg[3])))
        elif what == "hang_up":
            port = {"robot": cell.robot_port, "thermocouples": cell.tc_port, "force": cell.force_port}
            port[msg[1]].close()
            send(out, ("ok", None))
        else:
            send(out, ("error", f"unknown request {what!r}"))
    except (OSError, BrokenPipeError):
        gone.set()
    except Exception as exc:
        with contextlib.suppress(OSError):
            send(out, ("error", f"{type(exc).__name__}: {exc}"))
    return False


def _wait_exit(cell: VirtualCell, wait_s: float) -> None:
    """Up to ``wait_s`` for the robot's spindle to stop (its own safe stop or the host's)."""
    robot, deadline = cell.robot, time.monotonic() + wait_s
    while robot is not None and robot.spindle_stopped_at is None and time.monotonic() < deadline and cell.running:
        time.sleep(0.02)


def _safe_stop_after_host(cell: VirtualCell, wait_s: float) -> None:
    """Let the robot program's own safe stop run to its end (it is the host that fell silent)."""
    robot = cell.robot
    if robot is None:
        return
    with cell.lock:
        robot.host_heard = True  # its watchdog also covers a host that never spoke
    deadline = time.monotonic() + wait_s
    while robot.spindle_stopped_at is None and time.monotonic() < deadline and cell.running:
        time.sleep(0.02)


def _outlive_host(cell: VirtualCell) -> None:
    """The host is gone: the robot's own safe stop, said on stderr (the devices stop after it)."""
    plunge_left = max(cell.options.approach_s - cell.now_s(), 0.0)
    _say("its host is gone; the robot runs its own safe stop")
    _safe_stop_after_host(cell, plunge_left + SAFE_STOP_WAIT_S)
    r = cell.robot
    if r is not None and r.spindle_stopped_at is not None:
        _say(
            f"robot safe stop done ({r.program_stop[1] if r.program_stop else 'host'}): retracted at "
            f"{r.retracted_at:.3f} s, spindle stopped at {r.spindle_stopped_at:.3f} s; devices stopped"
        )
    else:
        _say("the robot's safe stop did not finish; devices stopped")


def main(parent_pid: int) -> int:
    """The child: serve the cell until the parent stops it, or outlive the parent by the robot's safe stop."""
    _parent_death_signal(signal.SIGTERM)
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # nothing printed by the cell can break the answers on the pipe
    requests = os.fdopen(0, "rb", buffering=0)
    gone = _on_signals()
    cell = _start_cell(out)
    if cell is None:
        return 1
    try:
        _report_ready(out, cell)
        if os.getppid() != parent_pid:  # died before the death signal was armed
            gone.set()
        while not gone.is_set():
            msg = _next_request(requests, gone)
            if msg is not None and _serve(cell, msg, out, gone):
                return 0
        _outlive_host(cell)
        return 0
    finally:
        cell.stop()
