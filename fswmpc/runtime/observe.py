"""The supervisor in the simulator's mode: it judges every period and records what it would
have done, and never holds, degrades or stops the run.

A simulation is the weld's own run (:class:`~fswmpc.runtime.run.WeldRun`) with this in place
of the :class:`~fswmpc.runtime.supervisor.Supervisor`: the run has no branch for it. Each change
of decision is recorded once (``observed``: time, action, why); after a decision to abort, the
supervisor is no longer asked (its state stays where the abort left it, as on a cell).
"""

from __future__ import annotations

from fswmpc.measurement import CellStatus, Measurement
from fswmpc.runtime.supervisor import Supervisor, Verdict

__all__ = ["ObservingSupervisor"]

_CONTINUE = Verdict("continue")


class ObservingSupervisor:
    """Wraps a :class:`Supervisor`: the same interface, every verdict ``continue``."""

    def __init__(self, supervisor: Supervisor):
        self.inner = supervisor
        self.observed: list[tuple[float, str, str]] = []  # (t, action, why) at each change of decision
        self._live = True  # asked until it decides to abort
        self._last: tuple = ("continue", ())

    @property
    def state(self) -> str:
        return self.inner.state

    @property
    def events(self) -> list[tuple[float, str, str]]:
        return self.inner.events

    def arm(self, t: float, meas: Measurement, status: CellStatus) -> Verdict:
        v = self.inner.arm(t, meas, status)
        if v.action != "continue":  # the start-up check would have kept the cell disarmed
            self.observed.append((t, "abort", v.text))
            self._live = False
        return _CONTINUE

    def check(
        self,
        t: float,
        meas: Measurement,
        status: CellStatus,
        rpm_sent: float,
        z_sent: float,
        controller_degraded: str = "",
    ) -> Verdict:
        if self._live:
            seen = self.inner.check(t, meas, status, rpm_sent, z_sent, controller_degraded)
            key = (seen.action, seen.codes)
            if key != self._last and seen.action != "continue":  # each change of decision, once
                self.observed.append((t, seen.action, seen.text))
            self._last = key
            self._live = seen.action != "abort"
        return _CONTINUE

    def begin_exit(self, t: float, why: str) -> None:
        self.inner.begin_exit(t, why)

    def end_exit(self, t: float, fault: str = "") -> None:
        self.inner.end_exit(t, fault)
