"""The robot program's phases in a weld: the one definition the runtime, the drivers and the cells read.

A weld on the robot goes IDLE -> PLUNGE (the tool goes down out of contact: the dynamometer is
tared here) -> DWELL -> TRAVERSE (the only phase in which the host's commands are taken: the
loops close here) -> RETRACT (the exit motions) -> IDLE. The wire protocol carries the names as
text (``docs/protocols/robot.md``); :class:`RobotPhase` is a ``StrEnum``, so a phase is equal to,
prints and logs as its text.
"""

from __future__ import annotations

import enum

__all__ = ["RobotPhase"]


class RobotPhase(enum.StrEnum):
    """A phase of the robot's weld program (its text is the wire protocol's)."""

    IDLE = "IDLE"
    PLUNGE = "PLUNGE"
    DWELL = "DWELL"
    TRAVERSE = "TRAVERSE"
    RETRACT = "RETRACT"
