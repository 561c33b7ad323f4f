"""An exit request whose value the robot's frame cannot carry: refused by the host at once, never rounded
and sent (a rate of 0.004 mm/s went out as "0.00" and was refused, then resent, for the whole timeout)."""

from __future__ import annotations

import time

from fswmpc.drivers.runner import DriverCell


def test_an_exit_request_the_frame_cannot_carry_fails_at_once_and_sends_nothing(make_cell):
    cell = make_cell()
    with DriverCell(cell.cell_config()) as drivers:
        for request in (lambda: drivers.retract(0.0, 0.004, 1.0), lambda: drivers.spindle(0.0, 0.01, 1.0)):
            t0 = time.monotonic()
            err = request()
            assert "cannot be sent exactly" in err and "would go out as 0.0" in err, err
            assert time.monotonic() - t0 < 0.5  # not resent until the timeout
        assert drivers.robot.stats.sent == 0 and drivers.robot.stats.refused == 0
        assert cell.robot.exit_log == []
        # what the frames carry goes out and is applied
        assert drivers.retract(0.0, 5.0, 1.0) == ""
        assert [e[1:] for e in cell.robot.exit_log] == [("RET", (0.0, 5.0))]
