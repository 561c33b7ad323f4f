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

The child's side is :mod:`fswmpc.drivers.virtual.child` (it defines what the child reports:
:class:`CellReport`, :class:`RobotRecord`); the messages on the pipes are
:mod:`fswmpc.drivers.virtual.pipe`. The in-process :class:`VirtualCell` stays for unit tests of
the drivers.
"""

from __future__ import annotations

import contextlib
import math
import os
import pickle
import subprocess
import sys
import threading

from fswmpc.drivers.virtual.child import SAFE_STOP_WAIT_S, CellReport, RobotRecord
from fswmpc.drivers.virtual.pipe import REQUEST_TIMEOUT_S, START_TIMEOUT_S, recv, send

__all__ = ["CellProcess", "CellReport", "RobotRecord", "START_TIMEOUT_S", "REQUEST_TIMEOUT_S", "SAFE_STOP_WAIT_S"]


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
            send(self.proc.stdin, ("start", self._args))
            kind, info = recv(self.proc.stdout.fileno(), START_TIMEOUT_S)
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
            send(self.proc.stdin, msg)
            kind, value = recv(self.proc.stdout.fileno(), timeout_s)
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
                send(self.proc.stdin, ("stop", wait_safe_stop_s))
                kind, report = recv(self.proc.stdout.fileno(), wait_safe_stop_s + REQUEST_TIMEOUT_S)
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


if __name__ == "__main__":  # the child (CellProcess.start); what it pickles unpickles in the parent
    from fswmpc.drivers.virtual.child import main

    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else os.getppid()))
