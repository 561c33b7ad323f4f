"""The live weld loop in virtual time on the simulated cell: supervisor decisions and the log."""

from __future__ import annotations

import csv
import dataclasses

import pytest

from fswmpc.controllers import make_controller
from fswmpc.loop import plan_for
from fswmpc.models.cell import SimulatedCell
from fswmpc.runtime.log import LogExists, WeldLog
from fswmpc.runtime.loop import SimulatedIO, VirtualClock, run_weld
from fswmpc.scenarios import SCENARIOS


class FaultyIO(SimulatedIO):
    """Simulated cell whose thermocouple reads open during [t0, t1)."""

    def __init__(self, cell, t0, t1):
        super().__init__(cell)
        self.t0, self.t1 = t0, t1

    def measure(self, t_s):
        m = super().measure(t_s)
        return dataclasses.replace(m, tc_ok=not (self.t0 <= t_s < self.t1))


def _weld(recipe, io, sc, duration, log=None):
    ctrl = make_controller("integral", recipe)
    return run_weld(recipe, ctrl, io, plan_for(sc, recipe), duration, clock=VirtualClock(), log=log)


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_clean_weld_completes_and_logs_every_period(recipe, tmp_path):
    sc = SCENARIOS["fig25"]
    path = tmp_path / "weld.csv"
    res = _weld(recipe, SimulatedIO(SimulatedCell(recipe, sc)), sc, 10.0, WeldLog(path))
    assert res.status == "completed" and res.hold_ticks == 0
    rows = _rows(path)
    assert len(rows) == 200
    assert rows[0]["event"] == "start"
    assert float(rows[-1]["t_s"]) == pytest.approx(9.95)
    assert {r["action"] for r in rows} == {"continue"}


def test_short_sensor_fault_holds_then_resumes(recipe, tmp_path):
    sc = SCENARIOS["fig25"]
    path = tmp_path / "weld.csv"
    res = _weld(recipe, FaultyIO(SimulatedCell(recipe, sc), 3.0, 3.3), sc, 6.0, WeldLog(path))
    assert res.status == "completed"
    assert res.hold_ticks == 6
    rows = _rows(path)
    held = [r for r in rows if r["action"] == "hold"]
    assert len(held) == 6 and "thermocouple" in held[0]["event"]
    assert len({(r["rpm_cmd"], r["z_cmd_mm"]) for r in held}) == 1  # commands frozen while holding
    assert any(r["event"] == "resume" for r in rows)


def test_lasting_sensor_fault_aborts(recipe, tmp_path):
    sc = SCENARIOS["fig25"]
    path = tmp_path / "weld.csv"
    res = _weld(recipe, FaultyIO(SimulatedCell(recipe, sc), 2.0, 99.0), sc, 6.0, WeldLog(path))
    assert res.status == "aborted" and "unusable for 0.5 s" in res.reason
    rows = _rows(path)
    assert rows[-1]["action"] == "abort"
    assert float(rows[-1]["t_s"]) == pytest.approx(2.5)


def test_overheating_aborts(make_recipe):
    r = make_recipe(supervisor={"T_max_degC": 555.0})
    sc = SCENARIOS["fig25"]  # T* steps to 560 degC at 25 s
    res = _weld(r, SimulatedIO(SimulatedCell(r, sc)), sc, 40.0)
    assert res.status == "aborted" and "above 555 degC" in res.reason


def test_log_is_never_overwritten(tmp_path):
    path = tmp_path / "weld.csv"
    WeldLog(path).close()
    with pytest.raises(LogExists, match="never overwritten"):
        WeldLog(path)


def test_log_rows_survive_without_close(tmp_path):
    path = tmp_path / "weld.csv"
    log = WeldLog(path)
    for k in range(5):
        log.write({"t_s": k * 0.05, "rpm_cmd": 2000.0})
    assert len(_rows(path)) == 5  # flushed row by row, before any close
    log.close()


def test_weld_command_against_the_virtual_cell(tmp_path):
    """`fswmpc weld` (the main job): drivers, supervisor and log against a virtual cell, a fault held through."""
    import json
    import subprocess
    import sys

    log = tmp_path / "w.csv"
    cmd = [sys.executable, "-m", "fswmpc", "weld", "--duration", "6", "--log", str(log), "--json"]
    proc = subprocess.run([*cmd, "--faults", "tc_open:probe@3+0.25"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "completed" and out["cell"] == "virtual cell"
    assert 3 <= out["hold_ticks"] <= 8
    assert out["metrics"]["limit_violations"] == 0
    rows = _rows(log)
    assert len(rows) == out["ticks"] == 120
    assert all(r["ack_ms"] for r in rows)  # every command acknowledged by the (virtual) robot
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and "never overwritten" in again.stderr
