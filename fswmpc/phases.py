"""The robot program's phases and the weld procedure: the one definition the runtime, the drivers
and the cells read.

A weld on the robot goes IDLE -> PLUNGE (the tool goes down out of contact: the dynamometer is
tared here) -> DWELL -> TRAVERSE (the only phase in which the host's commands are taken: the
loops close here) -> RETRACT (the exit motions) -> IDLE. The wire protocol carries the names as
text (``docs/protocols/robot.md``); :class:`RobotPhase` is a ``StrEnum``, so a phase is equal to,
prints and logs as its text.

:data:`WELD_PROCEDURE` is the host's side of the same weld, step by step: in which robot phase each
step happens, what the host does, and the code that does it (a test checks each one exists).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["WELD_PROCEDURE", "ProcedureStep", "RobotPhase", "procedure_step"]


class RobotPhase(enum.StrEnum):
    """A phase of the robot's weld program (its text is the wire protocol's)."""

    IDLE = "IDLE"
    PLUNGE = "PLUNGE"
    DWELL = "DWELL"
    TRAVERSE = "TRAVERSE"
    RETRACT = "RETRACT"


@dataclass(frozen=True)
class ProcedureStep:
    """One step of a weld as the host runs it."""

    name: str
    phase: RobotPhase  # the robot's phase while the step runs (the step waits for it)
    host: str  # what the host does
    where: str  # ``module:qualified.name`` of the code that does it


#: The weld procedure, in order. Every way out of the traverse, the weld's end included, is the exit.
WELD_PROCEDURE: tuple[ProcedureStep, ...] = (
    ProcedureStep(
        "plunge",
        RobotPhase.PLUNGE,
        "opens the drivers, waits for the robot's first frame in PLUNGE (tool going down out of contact)",
        "fswmpc.drivers.runner:DriverCell.prepare",
    ),
    ProcedureStep(
        "tare",
        RobotPhase.PLUNGE,
        "tares the dynamometer for tare_s; a robot that leaves PLUNGE meanwhile refuses the weld (S01)",
        "fswmpc.drivers.runner:DriverCell.prepare",
    ),
    ProcedureStep(
        "dwell",
        RobotPhase.DWELL,
        "waits for TRAVERSE (the robot holds the tool in the plate)",
        "fswmpc.drivers.runner:DriverCell.prepare",
    ),
    ProcedureStep(
        "arm",
        RobotPhase.TRAVERSE,
        "the start-up check (S01) arms the supervisor; the controller starts from the first measurement",
        "fswmpc.runtime.run:WeldRun.arm",
    ),
    ProcedureStep(
        "traverse",
        RobotPhase.TRAVERSE,
        "once per control period: measure, supervise, step, send, log; the only phase that takes commands",
        "fswmpc.runtime.run:WeldRun.period",
    ),
    ProcedureStep(
        "exit",
        RobotPhase.RETRACT,
        "stops the loops, holds or ramps the speed, retracts, stops the spindle, each confirmed",
        "fswmpc.runtime.exit:ExitSequence.run",
    ),
)


def procedure_step(name: str) -> ProcedureStep:
    """The step of :data:`WELD_PROCEDURE` called ``name``."""
    for step in WELD_PROCEDURE:
        if step.name == name:
            return step
    raise KeyError(f"no weld procedure step {name!r}: one of {', '.join(s.name for s in WELD_PROCEDURE)}")
