"""The weld procedure's table: each step's code exists, and its phases follow the robot program."""

from __future__ import annotations

import importlib

import pytest

from fswmpc.phases import WELD_PROCEDURE, RobotPhase, procedure_step

PROGRAM_ORDER = [RobotPhase.IDLE, RobotPhase.PLUNGE, RobotPhase.DWELL, RobotPhase.TRAVERSE, RobotPhase.RETRACT]


def test_every_step_names_code_that_exists():
    missing = []
    for step in WELD_PROCEDURE:
        module, _, qualname = step.where.partition(":")
        obj = importlib.import_module(module)
        for part in qualname.split("."):
            obj = getattr(obj, part, None)
        if not callable(obj):
            missing.append(step.where)
    assert not missing


def test_the_steps_follow_the_robot_programs_phases_in_order():
    ranks = [PROGRAM_ORDER.index(s.phase) for s in WELD_PROCEDURE]
    assert ranks == sorted(ranks)
    assert [s.name for s in WELD_PROCEDURE] == ["plunge", "tare", "dwell", "arm", "traverse", "exit"]
    assert procedure_step("tare").phase == "PLUNGE" and procedure_step("traverse").phase == RobotPhase.TRAVERSE
    with pytest.raises(KeyError, match="no weld procedure step 'weld': one of plunge, tare"):
        procedure_step("weld")
