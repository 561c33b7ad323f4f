"""The columns of one run's record: the one list the loop writes, the log holds and every reader reads.

A run -- a simulation, a weld on the virtual cell, a weld on a real cell -- is one row per
control period. :data:`COLUMNS` says, for every column of that row, its name, its unit, what it
means, its kind (a number, a 0/1 flag or text) and where it exists: in ``"both"`` the simulated
cell and a cell (virtual or real), only in simulation (``"sim"``: the process's own outputs,
which only a model knows) or only on a cell (``"cell"``: e.g. the drive's torque). The weld
loop (:mod:`fswmpc.runtime.run`) builds its rows with these names, the log writer
(:mod:`fswmpc.runtime.log`) writes exactly these columns in this order and refuses any other
key, the log readers (:mod:`fswmpc.logformat`) check them, and :class:`fswmpc.trace.Trace`
holds every numeric one (:data:`NUMBER_COLUMNS`, NaN where a run has none), so a run read back
from its log is the run it was in memory.

The first six are the public log format (:data:`PUBLIC_COLUMNS`, what a log written outside
fswmpc needs to be identified or plotted). A row in memory may carry :data:`MEMORY_ONLY` keys
too (the controller's terms, a mapping): they are never logged.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "COLUMNS",
    "LOG_COLUMNS",
    "MEMORY_ONLY",
    "NUMBER_COLUMNS",
    "PUBLIC_COLUMNS",
    "SIGNALS",
    "TEXT_COLUMNS",
    "Column",
    "by_name",
    "unit",
]


@dataclass(frozen=True)
class Column:
    """One column of a run's record."""

    name: str
    unit: str  # "" for flags, counts and text
    meaning: str
    where: str = "both"  # both | sim | cell
    kind: str = "number"  # number | flag | text
    fmt: str = ".10g"  # how the log writes a float of it

    @property
    def numeric(self) -> bool:
        """A number or a flag: a :class:`~fswmpc.trace.Trace` column."""
        return self.kind != "text"


_C = Column
COLUMNS: tuple[Column, ...] = (
    # ---- the public log format
    _C("t_s", "s", "loop time of the period's measurement, from the first period", fmt=".6f"),
    _C("rpm_cmd", "rpm", "spindle speed command w* sent after the measurement (limited, absolute)", fmt=".4f"),
    _C("z_cmd_mm", "mm", "vertical tool position command z* sent after the measurement (limited, absolute)", fmt=".6f"),
    _C("T_probe_degC", "degC", "probe thermocouple, revolution average (NaN: no valid reading)"),
    _C("T_shoulder_degC", "degC", "shoulder thermocouple, revolution average (optional in a public log)"),
    _C("F_N", "N", "axial force, revolution average (NaN: no valid reading)"),
    # ---- set-points, applied commands, the controller's timing
    _C("T_ref_degC", "degC", "temperature set-point of the period"),
    _C("F_ref_N", "N", "force set-point of the period"),
    _C("rpm_applied", "rpm", "spindle speed the cell applies at the measurement"),
    _C("z_applied_mm", "mm", "tool position the cell applies at the measurement"),
    _C("step_ms", "ms", "wall time of the controller's step (empty in a hold)"),
    _C("solve_ms", "ms", "wall time of the controller's solver inside the step (an MPC's; else empty)"),
    # ---- the runtime's own
    _C("T_degC", "degC", "the regulated temperature: the probe's or the shoulder's (--feedback)"),
    _C("T_true_degC", "degC", "the process's own interface temperature, without sensor noise or ripple", "sim"),
    _C("F_true_N", "N", "the process's own axial force, without sensor noise or ripple", "sim"),
    _C("t_cmd_s", "s", "loop time when the command was computed and sent", fmt=".6f"),
    _C("t_unix_s", "s", "wall-clock time of the period, seconds since the epoch (UTC)", fmt=".6f"),
    _C("ack_ms", "ms", "latency of the robot's acknowledgement of the last command (0 in simulation)"),
    _C("torque_Nm", "N m", "spindle torque the drive reports", "cell"),
    _C("drive_rpm", "rpm", "spindle speed the drive reports"),
    _C("phase", "", "the robot program's phase (fswmpc.phases.RobotPhase)", kind="text"),
    _C("position_mm", "mm", "position along the seam, as the robot reports it"),
    _C("rpm_ff", "rpm", "the feedforward inside rpm_cmd ([feedforward] at position_mm)"),
    _C("z_ff_mm", "mm", "the feedforward inside z_cmd_mm"),
    _C("rpm_ctrl", "rpm", "the controller's spindle speed before the limiter and the guard (empty in a hold)"),
    _C("z_ctrl_mm", "mm", "the controller's tool position before the limiter and the guard (empty in a hold)"),
    _C("tc_ok", "", "the thermocouple reading was valid", kind="flag"),
    _C("force_ok", "", "the force reading was valid", kind="flag"),
    _C("controller", "", "the active controller this period", kind="text"),
    _C("rpm_shadow", "rpm", "shadow mode: what the shadow controller would have sent (never sent)"),
    _C("z_shadow_mm", "mm", "shadow mode: the shadow controller's tool position (never sent)"),
    _C("shadow_status", "", "shadow mode: the shadow controller's step status", kind="text"),
    _C("guard_acted", "", "the loop's guard corrected the controller's command", kind="flag"),
    _C("fallback", "", "the controller used its safe fallback (or the loop degraded it)", kind="flag"),
    _C("late_ms", "ms", "how late the loop woke up for this period (its own scheduling lateness)"),
    _C("cause", "", "why a period was held, degraded, aborted or late (one line)", kind="text"),
    _C("state", "", "the supervisor's state", kind="text"),
    _C("status", "", "the controller's step status (ok, hold, fallback, ...; exit rows: ok / failed)", kind="text"),
    _C("action", "", "the supervisor's decision: continue, hold, degrade, abort; exit / end rows", kind="text"),
    _C("event", "", "what happened this period: start, resume, a hand-over, a rule's reason", kind="text"),
)
del _C

#: Every column, in the log's order (its header).
LOG_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS)
#: The public log format (:func:`fswmpc.logformat.read_log`, :func:`~fswmpc.logformat.write_log`).
PUBLIC_COLUMNS: tuple[str, ...] = LOG_COLUMNS[:6]
#: The numbers and flags: the columns of a :class:`~fswmpc.trace.Trace`.
NUMBER_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS if c.numeric)
TEXT_COLUMNS: tuple[str, ...] = tuple(c.name for c in COLUMNS if not c.numeric)
#: The signals a batched simulation records for every draw (:mod:`fswmpc.batch`): what its
#: metrics, verdict and figures read.
SIGNALS: tuple[str, ...] = (
    *("t_s", "T_ref_degC", "F_ref_N", "T_degC", "T_probe_degC", "T_shoulder_degC", "F_N"),
    *("rpm_cmd", "z_cmd_mm", "rpm_ctrl", "z_ctrl_mm", "rpm_applied", "z_applied_mm"),
    *("T_true_degC", "F_true_N", "step_ms", "solve_ms", "guard_acted", "fallback"),
    *("position_mm", "rpm_ff", "z_ff_mm"),
)
#: Keys a row in memory may hold that are no column (never logged): name -> meaning.
MEMORY_ONLY: dict[str, str] = {"terms": "the controller's terms of the period (a mapping of name to number)"}

_BY_NAME = {c.name: c for c in COLUMNS}


def by_name(name: str) -> Column:
    """The column ``name`` (KeyError for a name that is no column of a run)."""
    return _BY_NAME[name]


def unit(name: str) -> str:
    """The unit of the column ``name`` ("" for flags, text and a name that is no column)."""
    c = _BY_NAME.get(name)
    return c.unit if c is not None else ""
