"""The virtual weld cell in its own process, as a real cell is other hardware.

:class:`CellProcess` takes the arguments of :class:`~fswmpc.drivers.virtual.cell.VirtualCell`
and runs that cell in a child process (``python -m fswmpc.drivers.virtual.process``): the
emulated devices keep their own time on their own interpreter, so a busy weld process (its
GIL, its garbage collector) does not starve the emulated sensors, and a busy host delays
both as it would delay a real cell's host, not its hardware. The child serves the same
pseudo-terminals and Modbus TCP server; it reports its endpoints on a pipe and takes a few
requests on it (inject a fault, hang up a port, stop), each answered on its stdout pipe.

The child lives no longer than its parent. It watches its end of the request pipe (EOF:
the parent is gone, however it ended, ``kill -9`` included) and, on Linux, asks the kernel
for a SIGTERM when the parent dies (``PR_SET_PDEATHSIG``). Either way the virtual robot then
runs its own safe stop as the real robot program would when its host falls silent
(docs/protocols/robot.md: after its watchdog, retract, then stop the spindle), and only then
does the child stop its devices and exit, saying so on stderr. It runs in its own session,
so an operator's Ctrl-C or a terminal hang-up reaches the weld (which runs the exit sequence
through the cell) and not the cell.

The in-process :class:`VirtualCell` stays for unit tests of the drivers.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

#: How long the parent waits for the child to report its endpoints [s] (imports on a loaded host).
START_TIMEOUT_S = 60.0
#: How long a request waits for its answer [s].
REQUEST_TIMEOUT_S = 10.0
#: After its parent is gone, the longest the child waits for the robot's own safe stop [s]
#: beyond the plunge that is left (the watchdog, then the retract and the spindle ramp).
SAFE_STOP_WAIT_S = 30.0

_HEADER = struct.Struct("!I")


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


def _record(robot) -> RobotRecord:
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


# ----------------------------------------------------------------------------- framing
def _send(fh, msg) -> None:
    data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    fh.write(_HEADER.pack(len(data)) + data)
    fh.flush()


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes:
    out = bytearray()
    while len(out) < n:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from the virtual cell process")
            r, _, _ = select.select([fd], [], [], left)
            if not r:
                continue
        chunk = os.read(fd, n - len(out))
        if not chunk:
            raise EOFError("the virtual cell process closed its pipe")
        out += chunk
    return bytes(out)


def _recv(fd: int, timeout_s: float | None = None):
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    (n,) = _HEADER.unpack(_read_exact(fd, _HEADER.size, deadline))
    return pickle.loads(_read_exact(fd, n, deadline))


# ----------------------------------------------------------------------------- the parent's side
class CellProcess:
    """A :class:`VirtualCell` in a child process (see module docstring); a context manager.

    After :meth:`start`: ``pid``, ``t0`` (the cell's start on this host's monotonic clock, which
    the child shares), ``endpoints``, :meth:`cell_config`. :meth:`inject` and :meth:`hang_up` act
    on the running cell; :meth:`stop` ends it and leaves its last word in ``report`` (``robot``:
    the :class:`RobotRecord`).
    """

    def __init__(self, recipe, scenario, config=None, **kwargs):
        from fswmpc.drivers.config import load_cell_config

        self._args = {
            "recipe": recipe,
            "scenario": scenario,
            "config": load_cell_config() if config is None else config,
            **kwargs,
        }
        self.proc: subprocess.Popen | None = None
        self.report: CellReport | None = None
        self._lock = threading.Lock()
        self._info: dict = {}
        self.t0 = math.nan

    # life cycle
    def start(self) -> CellProcess:
        if self.proc is not None:
            raise RuntimeError("virtual cell already started")
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "fswmpc.drivers.virtual.process", str(os.getpid())],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            start_new_session=True,  # the operator's Ctrl-C is the weld's to handle, not the cell's
            env=env,
        )
        try:
            _send(self.proc.stdin, ("start", self._args))
            kind, info = _recv(self.proc.stdout.fileno(), START_TIMEOUT_S)
            if kind != "ready":
                raise RuntimeError(f"cannot start the virtual cell: {info}")
        except BaseException as exc:
            self._kill()
            if isinstance(exc, TimeoutError | EOFError | OSError):
                raise RuntimeError(f"cannot start the virtual cell process: {exc}") from exc
            raise
        self._info = info
        self.t0 = info["t0"]
        return self

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None and self.report is None

    @property
    def endpoints(self) -> dict[str, str]:
        return dict(self._info["endpoints"])

    @property
    def robot(self) -> RobotRecord | None:
        """The robot's record once stopped (None before)."""
        return None if self.report is None else self.report.robot

    @property
    def stalls(self) -> tuple[tuple[float, float], ...]:
        """The emulated devices' stalls once stopped: (cell time [s], length [s]) of each pacing gap
        the host left them (``streams.STALL_S``); a sensor that fell silent then was silent for real."""
        return () if self.report is None else self.report.stalls

    def cell_config(self, rtu: bool = False):
        cfg = self._info["config_rtu" if rtu else "config"]
        if cfg is None:
            raise RuntimeError("this virtual cell was started without spindle_rtu=True")
        return cfg

    def _request(self, *msg, timeout_s: float = REQUEST_TIMEOUT_S):
        with self._lock:
            if not self.running:
                raise RuntimeError("the virtual cell process is not running")
            _send(self.proc.stdin, msg)
            kind, value = _recv(self.proc.stdout.fileno(), timeout_s)
        if kind == "error":
            raise RuntimeError(value)
        return value

    def inject(self, kind: str, target: str, **kw):
        """As :meth:`VirtualCell.inject`, in the child (times from now there)."""
        return self._request("inject", kind, target, kw)

    def hang_up(self, device: str) -> None:
        """Close a device's port in the child (``robot``, ``thermocouples`` or ``force``)."""
        self._request("hang_up", device)

    def stop(self, wait_safe_stop_s: float = 0.0) -> CellReport | None:
        """Stop the cell (idempotent). ``wait_safe_stop_s``: first wait up to that long for the robot's
        spindle to stop (its own safe stop or the host's), as a test does before reading the record."""
        if self.proc is None or self.report is not None:
            return self.report
        try:
            with self._lock:
                _send(self.proc.stdin, ("stop", wait_safe_stop_s))
                kind, report = _recv(self.proc.stdout.fileno(), wait_safe_stop_s + REQUEST_TIMEOUT_S)
            self.report = report if kind == "stopped" else CellReport(errors=(str(report),))
            self.proc.wait(timeout=REQUEST_TIMEOUT_S)
        except (
            OSError,
            EOFError,
            TimeoutError,
            subprocess.TimeoutExpired,
            pickle.UnpicklingError,
            AttributeError,
        ) as exc:
            self.report = CellReport(errors=(f"the virtual cell process did not stop cleanly: {exc}",))
        finally:
            self._kill()
        return self.report

    def _kill(self) -> None:
        p = self.proc
        if p is None:
            return
        for fh in (p.stdin, p.stdout):
            with contextlib.suppress(OSError):
                fh.close()
        if p.poll() is None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=REQUEST_TIMEOUT_S)  # EOF on its pipe: it runs the robot's safe stop
        if p.poll() is None:
            p.kill()
            p.wait()

    def check(self) -> None:
        """Raise if an emulated device failed (known once stopped)."""
        if self.report is not None and self.report.errors:
            raise RuntimeError(f"virtual cell device failed: {self.report.errors[0]}")

    def __enter__(self) -> CellProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# ----------------------------------------------------------------------------- the child's side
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


def _safe_stop_after_host(cell, wait_s: float) -> None:
    """Let the robot program's own safe stop run to its end (it is the host that fell silent)."""
    robot = cell.robot
    if robot is None:
        return
    with cell.lock:
        robot.host_heard = True  # its watchdog also covers a host that never spoke
    deadline = time.monotonic() + wait_s
    while robot.spindle_stopped_at is None and time.monotonic() < deadline and cell.running:
        time.sleep(0.02)


class _Flag:
    """Set once, read by the loop that polls it: safe to set from a signal handler (no lock)."""

    __slots__ = ("_set",)

    def __init__(self) -> None:
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set


def _child(parent_pid: int) -> int:
    from fswmpc.drivers.virtual.cell import VirtualCell

    _parent_death_signal(signal.SIGTERM)
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # nothing printed by the cell can break the answers on the pipe
    requests = os.fdopen(0, "rb", buffering=0)
    for s in (signal.SIGINT, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)  # the weld's to handle; it stops the cell through the pipe
    # a plain flag, not a threading.Event: a handler that takes a lock deadlocks when the signal
    # lands while this thread holds it (in Event.set, or in the handler itself on a second SIGTERM)
    gone = _Flag()

    def on_term(signum, frame) -> None:  # the parent died (PR_SET_PDEATHSIG), or was told to stop us
        gone.set()

    signal.signal(signal.SIGTERM, on_term)
    try:
        kind, args = _recv(0, START_TIMEOUT_S)
    except (EOFError, TimeoutError, OSError, pickle.UnpicklingError):
        return 1
    try:
        cell = VirtualCell(**args).start()
    except Exception as exc:
        with contextlib.suppress(OSError):
            _send(out, ("failed", f"{type(exc).__name__}: {exc}"))
        return 1
    try:
        cfg_rtu = cell.cell_config(rtu=True) if cell.spindle.rtu_path else None
        _send(
            out,
            (
                "ready",
                {"endpoints": cell.endpoints, "t0": cell.t0, "config": cell.cell_config(), "config_rtu": cfg_rtu},
            ),
        )
        if os.getppid() != parent_pid:  # died before the death signal was armed
            gone.set()
        while not gone.is_set():
            try:
                r, _, _ = select.select([requests], [], [], 0.1)
            except InterruptedError:
                continue
            if not r:
                continue
            try:
                msg = _recv(0, REQUEST_TIMEOUT_S)
            except (EOFError, TimeoutError, OSError, pickle.UnpicklingError):
                gone.set()
                break
            what = msg[0]
            try:
                if what == "stop":
                    _wait_exit(cell, msg[1])
                    cell.stop()
                    errors = tuple(repr(e) for e in cell._errors)
                    stalls = tuple(getattr(getattr(cell, "streams", None), "stalls", ()))
                    _send(out, ("stopped", CellReport(_record(cell.robot), errors, stalls)))
                    return 0
                if what == "inject":
                    _send(out, ("ok", cell.inject(msg[1], msg[2], **msg[3])))
                elif what == "hang_up":
                    port = {"robot": cell.robot_port, "thermocouples": cell.tc_port, "force": cell.force_port}
                    port[msg[1]].close()
                    _send(out, ("ok", None))
                else:
                    _send(out, ("error", f"unknown request {what!r}"))
            except (OSError, BrokenPipeError):
                gone.set()
            except Exception as exc:
                with contextlib.suppress(OSError):
                    _send(out, ("error", f"{type(exc).__name__}: {exc}"))
        # the host is gone: the robot program's own safe stop, then the devices stop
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
        return 0
    finally:
        cell.stop()


def _wait_exit(cell, wait_s: float) -> None:
    """Up to ``wait_s`` for the robot's spindle to stop (its own safe stop or the host's)."""
    robot, deadline = cell.robot, time.monotonic() + wait_s
    while robot is not None and robot.spindle_stopped_at is None and time.monotonic() < deadline and cell.running:
        time.sleep(0.02)


if __name__ == "__main__":  # run as the module itself, so what it pickles unpickles in the parent
    from fswmpc.drivers.virtual import process

    sys.exit(process._child(int(sys.argv[1]) if len(sys.argv) > 1 else os.getppid()))
