"""The example frames in the protocol documents are valid frames."""

from __future__ import annotations

import re
from pathlib import Path

from fswmpc.drivers.force_protocol import decode_force_frame
from fswmpc.drivers.robot_protocol import (
    HostRetract,
    HostSpindle,
    RobotNak,
    RobotState,
    parse_host_frame,
    parse_robot_frame,
)
from fswmpc.drivers.thermocouple_protocol import decode_tc_frame

DOCS = Path(__file__).resolve().parents[2] / "docs" / "protocols"


def test_robot_protocol_examples_parse():
    text = (DOCS / "robot.md").read_text()
    examples = re.findall(r"(host  ->|robot <-) (\$\S+)\\r\\n", text)
    assert len(examples) >= 6
    parsed = []
    for direction, frame in examples:
        parse = parse_host_frame if direction.startswith("host") else parse_robot_frame
        parsed.append(parse((frame + "\r\n").encode()))
    # every frame type has an example with a correct CRC, the safe stop's included
    kinds = {type(f).__name__ for f in parsed}
    assert kinds >= {"HostCommand", "HostHeartbeat", "HostRetract", "HostSpindle", "RobotState", "RobotNak"}
    assert {f.code for f in parsed if isinstance(f, RobotNak)} >= {"RANGE", "PHASE"}
    assert {f.phase for f in parsed if isinstance(f, RobotState)} >= {"TRAVERSE", "RETRACT", "IDLE"}
    # the safe stop example: retract to the clearance, then spindle to 0, then IDLE
    ret = next(f for f in parsed if isinstance(f, HostRetract))
    spn = next(f for f in parsed if isinstance(f, HostSpindle))
    assert ret.seq < spn.seq and spn.rpm == 0.0
    assert parsed[-1] == RobotNak(parsed[-2].seq, "RANGE") and parsed[-2].z_mm > ret.z_mm


def test_sensor_frame_examples_parse():
    text = (DOCS / "sensors.md").read_text()
    tc = re.findall(r"`((?:[0-9a-f]{2} ){11}[0-9a-f]{2})`", text)
    force = re.findall(r"`((?:[0-9a-f]{2} ){12}[0-9a-f]{2})`", text)
    assert len(tc) == 2 and len(force) == 1
    assert decode_tc_frame(bytes.fromhex(tc[0])).probe_raw == 5513
    assert decode_tc_frame(bytes.fromhex(tc[1])).probe_open
    assert decode_force_frame(bytes.fromhex(force[0])).counts == (983, 197, 6554)
