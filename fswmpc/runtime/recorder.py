"""A weld's record as it happens: each period's row (the columns of :mod:`fswmpc.record`) into the
result and the log, the exit's steps and the end row after them, and why a period was not a plain
one (:func:`attribute`, the log's ``cause``)."""

from __future__ import annotations

import math
import time

from fswmpc.controllers import Plan
from fswmpc.measurement import CellStatus, Measurement
from fswmpc.runtime.exit import ExitStep
from fswmpc.runtime.log import LogWriteError, WeldLogWriter
from fswmpc.runtime.supervisor import Verdict

__all__ = ["HOST_LATE_MS", "Recorder", "attribute", "log_failure"]


class Recorder:
    """Rows for the log and the result; exit steps and the end row too.

    A period's row is built (:meth:`row`), then written (:meth:`commit`). A failed write of a period
    row is raised (the loop stops the weld, rule S04); one of an exit step or of the end row is only
    noted (:attr:`log_error`, the first failure), so the exit sequence goes on and the rows that can
    still be written are.
    """

    def __init__(self, log: WeldLogWriter | None, plan: Plan, extras, on_period=None):
        self.on_period = on_period
        self.log = log
        self.plan = plan
        self.extras = extras
        self.rows: list[dict] = []
        self.log_error = ""

    def _write(self, row: dict, sync: bool = True) -> None:
        if self.log is None:
            return
        try:
            self.log.write(row, sync=sync)
        except Exception as exc:
            self.log_error = self.log_error or log_failure(exc)
            raise

    def _write_quietly(self, row: dict) -> None:
        try:
            self._write(row)
        except Exception:
            pass  # noted in log_error; the weld's end is still in the result and the manifest

    def sync(self) -> None:
        """The log's periodic sync to disk (called outside every lock)."""
        if self.log is not None:
            try:
                self.log.sync_due()
            except Exception as exc:
                self.log_error = self.log_error or log_failure(exc)
                raise

    def row(self, t, t_cmd, meas: Measurement, st: CellStatus, rpm, z, status, action, event, state, **kw) -> dict:
        row = {
            "t_s": t,
            "rpm_cmd": rpm,
            "z_cmd_mm": z,
            "T_probe_degC": meas.T_probe_degC,
            "T_shoulder_degC": meas.T_shoulder_degC,
            "F_N": meas.F_N,
            "T_ref_degC": float(self.plan.T_ref.value(t)),
            "F_ref_N": float(self.plan.F_ref.value(t)),
            "rpm_applied": meas.rpm_applied,
            "z_applied_mm": meas.z_applied_mm,
            "T_degC": self.plan.temperature(meas),
            "t_cmd_s": t_cmd,
            "t_unix_s": time.time(),
            "ack_ms": st.ack_ms,
            "torque_Nm": st.torque_Nm,
            "drive_rpm": st.drive_speed_rpm,
            "phase": st.phase,
            "position_mm": st.position_mm,
            "tc_ok": meas.tc_ok,
            "force_ok": meas.force_ok,
            "state": state,
            "status": status,
            "action": action,
            "event": event,
            "step_ms": math.nan,
            "solve_ms": math.nan,
            "guard_acted": 0.0,
            "fallback": 0.0,
        }
        row.update(kw)
        if self.extras is not None:
            for k, v in self.extras().items():
                row.setdefault(k, v)
        return row

    def commit(self, row: dict) -> None:
        """A period's row into the result and the log (synced later, by :meth:`sync`)."""
        self.rows.append(row)
        self._write(row, sync=False)
        if self.on_period is not None:
            self.on_period(row)

    def exit_step(self, step: ExitStep) -> None:
        self._write_quietly(
            {
                "t_s": step.t_s,
                "t_unix_s": time.time(),
                "rpm_applied": step.rpm_applied,
                "z_applied_mm": step.z_applied_mm,
                "state": "exiting",
                "status": "ok" if step.ok else "failed",
                "action": "exit",
                "event": f"{step.name}: {step.detail}",
            }
        )

    def end(self, t: float, status: str, why: str, state: str, exit_ok: bool) -> None:
        event = status + (f": {why}" if why else "")
        self._write_quietly(
            {
                "t_s": t,
                "t_unix_s": time.time(),
                "state": state,
                "status": "exit ok" if exit_ok else "exit failed",
                "action": "end",
                "event": event,
            }
        )


#: A period whose loop woke up later than this is attributed "host late" in the log's ``cause`` [ms].
HOST_LATE_MS = 10.0


def attribute(verdict: Verdict, meas: Measurement, late_ms: float) -> str:
    """Why a period was not a plain one, for the log's ``cause`` column: ``host late N ms`` (the loop's
    own wake-up lateness), then what the drivers said of an unusable sensor (``force stale: newest
    sample 84 ms old``, ``force silent: ...``, ``probe open``), then, for a held, degraded or aborted
    period, the rules that decided it (out of range, lost acknowledgements, ...). Empty for a period
    on time with nothing to say."""
    parts = []
    if late_ms > HOST_LATE_MS:
        parts.append(f"host late {late_ms:.0f} ms")
    for why in (meas.tc_why, meas.force_why):
        if why and not (meas.tc_ok if why is meas.tc_why else meas.force_ok):
            parts.append(why)
    if verdict.action != "continue":
        parts.append(verdict.text)
    return "; ".join(p.replace("\n", " ") for p in parts)


def log_failure(exc: BaseException) -> str:
    """The text of a failure to write the log, for ``WeldResult.log_error``."""
    return str(exc) if isinstance(exc, LogWriteError) else f"weld log: {type(exc).__name__}: {exc}"
