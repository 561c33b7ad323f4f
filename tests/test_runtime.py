"""The live weld loop in virtual time on the simulated cell: supervisor, exit sequence, timing, log."""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fswmpc.cellio import StopRequest, VirtualClock
from fswmpc.controllers import make_controller
from fswmpc.controllers.base import Controller, StepResult
from fswmpc.limits import count_violations
from fswmpc.measurement import CellStatus
from fswmpc.models.io import SimulatedIO
from fswmpc.models.simulated_cell import SimulatedCell
from fswmpc.runtime.control import plan_for
from fswmpc.runtime.log import LogExists, WeldLogWriter
from fswmpc.runtime.run import run_weld
from fswmpc.runtime.supervisor import Supervisor, SupervisorStateError
from fswmpc.scenarios import SCENARIOS

EXIT_ORDER = ["stop_loops", "hold_speed", "retract", "stop_spindle"]


class FaultyIO(SimulatedIO):
    """The simulated cell with scheduled faults: ``faults`` = [(kind, t0, t1, value), ...]."""

    def __init__(self, cell, clock, faults=()):
        super().__init__(cell, clock)
        self.faults = list(faults)
        self.fail_send_at: float | None = None

    def _on(self, kind, t):
        for k, t0, t1, v in self.faults:
            if k == kind and t0 <= t < t1:
                return v
        return None

    def measure(self, t_s):
        m = super().measure(t_s)
        if self._on("tc_open", t_s) is not None:
            m = dataclasses.replace(m, tc_ok=False, T_probe_degC=math.nan)
        if self._on("force_bad", t_s) is not None:
            m = dataclasses.replace(m, force_ok=False)
        for kind, field in (("force_offset", "F_N"), ("T_offset", "T_probe_degC")):
            v = self._on(kind, t_s)
            if v is not None:
                m = dataclasses.replace(m, **{field: getattr(m, field) + v})
        return m

    def status(self):
        s = super().status()
        t = self.clock.now()
        if self.in_exit:
            return s
        changes = {}
        if self._on("ack_lost", t) is not None:
            changes.update(acks_ok=0, ack_problems=("command 7 not acknowledged within 0.15 s",))
        if self._on("phase", t) is not None:
            changes["phase"] = "RETRACT"
        if self._on("trip", t) is not None:
            changes.update(drive_tripped=True, drive_ready=False, trip_code=4)
        if self._on("drive_stale", t) is not None:
            changes.update(drive_age_s=t - self._on("drive_stale", t), drive_error="DeviceTimeout: no reply")
        if self._on("stall", t) is not None:
            changes["z_applied_mm"] = s.z_applied_mm - self._on("stall", t)
        return dataclasses.replace(s, **changes)

    def send(self, t_s, rpm, z_mm):
        if self.fail_send_at is not None and t_s >= self.fail_send_at:
            raise OSError("serial port vanished")
        super().send(t_s, rpm, z_mm)


def _weld(recipe, sc, duration, faults=(), log=None, controller="integral", stop=None, io_hook=None, **run):
    """One weld in virtual time on the simulated cell with ``faults``; ``run``: more run_weld options."""
    clock = VirtualClock()
    io = FaultyIO(SimulatedCell(recipe, sc), clock, faults)
    if io_hook:
        io_hook(io)
    ctrl = make_controller(controller, recipe) if isinstance(controller, str) else controller
    res = run_weld(recipe, ctrl, io, plan_for(sc, recipe), duration, clock=clock, log=log, stop=stop, **run)
    return res, io


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _assert_safe_end(res, io, recipe, ramp_down=False):
    names = [s.name for s in res.exit_steps]
    assert names == (["stop_loops", "ramp_down", "retract", "stop_spindle"] if ramp_down else EXIT_ORDER)
    assert res.exit_ok, res.exit_steps
    kinds = [k for _, k, _, _ in io.exit_log]
    assert kinds[-2:] == ["RET", "SPN"] and io.exit_log[-1][2] == 0.0  # retract, then stop the spindle
    L = recipe.limits
    if io.sent:
        t, rpm, z = (np.array(c) for c in zip(*io.sent, strict=True))
        assert count_violations(rpm, z, L, recipe.control_period_s, t) == 0


def test_clean_weld_completes_logs_every_period_and_ends_safely(recipe, tmp_path):
    sc = SCENARIOS["fig25"]
    path = tmp_path / "weld.csv"
    res, io = _weld(recipe, sc, 10.0, log=WeldLogWriter(path))
    assert res.status == "completed" and res.hold_ticks == 0 and res.reason.startswith("S03")
    _assert_safe_end(res, io, recipe)
    rows = _rows(path)
    periods = [r for r in rows if r["action"] not in ("exit", "end")]
    assert len(periods) == 200 == res.ticks
    assert periods[0]["event"] == "start" and periods[0]["state"] == "welding"
    assert [r["event"].split(":")[0] for r in rows if r["action"] == "exit"] == EXIT_ORDER
    assert rows[-1]["action"] == "end" and rows[-1]["event"].startswith("completed")
    assert rows[-1]["state"] == "disarmed" and rows[-1]["status"] == "exit ok"
    assert res.metrics(sc, recipe).limit_violations == 0


def test_short_sensor_fault_holds_then_resumes_bumplessly(recipe):
    sc = SCENARIOS["fig25"]
    res, io = _weld(recipe, sc, 6.0, [("tc_open", 3.0, 3.3, 1)])
    assert res.status == "completed" and res.hold_ticks == 6
    held = [r for r in res.rows if r["action"] == "hold"]
    assert "P06" in held[0]["event"] and len({(r["rpm_cmd"], r["z_cmd_mm"]) for r in held}) == 1
    assert any(r["event"] == "resume" for r in res.rows)
    _assert_safe_end(res, io, recipe)


def test_lasting_sensor_fault_aborts_after_the_hold_timeout_and_latches(recipe):
    sc = SCENARIOS["fig25"]
    sup = Supervisor(recipe)
    clock = VirtualClock()
    io = FaultyIO(SimulatedCell(recipe, sc), clock, [("tc_open", 2.0, 99.0, 1)])
    res = run_weld(
        recipe, make_controller("integral", recipe), io, plan_for(sc, recipe), 6.0, clock=clock, supervisor=sup
    )
    assert res.status == "aborted" and "P06" in res.reason
    assert res.rows[-1]["action"] == "abort" and res.rows[-1]["t_s"] == pytest.approx(2.5)
    _assert_safe_end(res, io, recipe)
    assert sup.state == "faulted"  # latched: a weld cannot start again without a reset
    with pytest.raises(SupervisorStateError, match="reset"):
        sup.arm(0.0, io.measure(0.0), io.status())
    sup.reset()
    assert sup.state == "disarmed"


def test_flapping_force_signal_aborts_on_the_count_in_the_window(recipe):
    sc = SCENARIOS["fig25"]
    flaps = [("force_bad", 1.0 + 0.6 * i, 1.4 + 0.6 * i, 1) for i in range(14)]  # 0.4 s bad, 0.2 s good
    res, io = _weld(recipe, sc, 10.0, flaps)
    assert res.status == "aborted" and "P07" in res.reason
    assert res.rows[-1]["t_s"] < 2.5  # the second drop within 2 s exceeds 12 periods
    _assert_safe_end(res, io, recipe)


def test_over_temperature_ramps_the_spindle_down_before_retracting(recipe):
    sc = SCENARIOS["fig25"]
    res, io = _weld(recipe, sc, 6.0, [("T_offset", 2.0, 99.0, 30.0)])
    assert res.status == "aborted" and "P03" in res.reason
    _assert_safe_end(res, io, recipe, ramp_down=True)
    assert io.exit_log[0][1:3] == ("SPN", recipe.limits.rpm_min)


def test_force_jump_is_held_not_followed(recipe):
    sc = SCENARIOS["fig25"]
    res, io = _weld(recipe, sc, 6.0, [("force_offset", 3.0, 3.2, 2000.0)])
    assert res.status == "completed"
    held = [r for r in res.rows if r["action"] == "hold"]
    assert held and "P05" in held[0]["event"]
    before = [r for r in res.rows if r["t_s"] < 3.0][-1]
    assert abs(held[-1]["z_cmd_mm"] - before["z_cmd_mm"]) < 1e-9  # z* did not follow the jump


@pytest.mark.parametrize(
    ("fault", "code"),
    [
        (("phase", 2.0, 99.0, 1), "R03"),
        (("trip", 2.0, 99.0, 1), "D01"),
        (("stall", 2.0, 99.0, 1.5), "R05"),
        (("drive_stale", 2.0, 99.0, 2.0), "D02"),
        (("ack_lost", 2.0, 99.0, 1), "R04"),
        (("force_offset", 2.0, 99.0, 6000.0), "P01"),
        (("force_offset", 2.0, 99.0, -3500.0), "P02"),
    ],
)
def test_each_fault_aborts_with_its_rule_and_ends_safely(recipe, fault, code):
    res, io = _weld(recipe, SCENARIOS["fig25"], 5.0, [fault])
    assert res.status == "aborted" and res.reason.startswith(code), res.reason
    _assert_safe_end(res, io, recipe)


def test_lost_acknowledgements_hold_first_then_abort_after_ack_abort_s(recipe):
    res, _ = _weld(recipe, SCENARIOS["fig25"], 5.0, [("ack_lost", 2.0, 99.0, 1)])
    held = [r for r in res.rows if r["action"] == "hold"]
    assert held[0]["t_s"] == pytest.approx(2.0) and "R04" in held[0]["event"]
    assert res.rows[-1]["t_s"] == pytest.approx(2.0 + recipe.supervisor.ack_abort_s)


def test_hot_weld_degrades_with_a_speed_cap(make_recipe):
    # the recipe's own [weld] must stay below the degrade threshold (a recipe cross-check); fig25 brings the heat
    r = make_recipe(supervisor={"T_degrade_degC": 552.0, "T_max_degC": 575.0}, weld={"T_ref_degC": [[0.0, 550.0]]})
    sc = SCENARIOS["fig25"]  # T* steps 550 -> 560 degC at 25 s
    res, io = _weld(r, sc, 30.0)
    degraded = [row for row in res.rows if row["action"] == "degrade"]
    assert degraded and "P04" in degraded[0]["event"]
    cap = degraded[0]["rpm_cmd"]
    assert max(row["rpm_cmd"] for row in degraded) <= cap + 1e-9  # the speed never rose while degraded
    assert res.status == "completed"


class _Scripted(Controller):
    name = "scripted"

    def __init__(self, recipe, fail_at=None, how="raise", sleep_s=0.0):
        super().__init__(recipe)
        self.fail_at, self.how, self.sleep_s = fail_at, how, sleep_s

    def _start(self, t_s, meas):
        pass

    def step(self, t_s, meas):
        if self.fail_at is not None and t_s >= self.fail_at:
            if self.how == "raise":
                raise ZeroDivisionError("scripted failure")
            if self.how == "nan":
                return StepResult(math.nan, self.z_last)
            time.sleep(self.sleep_s)
        rpm, z, flags = self._limit(self.rpm_last + 10.0, self.z_last)
        return StepResult(rpm, z, limit=flags)


@pytest.mark.parametrize("how", ["raise", "nan", "slow"])
def test_failing_controller_degrades_to_the_paper_controller_bumplessly(recipe, how):
    ctrl = _Scripted(recipe, fail_at=1.0, how=how, sleep_s=recipe.supervisor.step_budget_s * 1.3)
    res, io = _weld(recipe, SCENARIOS["fig25"], 3.0, controller=ctrl)
    assert res.status == "completed"
    taken = [r for r in res.rows if r["fallback"] == 1.0]
    assert taken, "the paper's controller never took over"
    assert ("C02" if how == "slow" else "C01") in taken[0]["event"] + next(
        r["event"] for r in res.rows if r["event"].startswith(("C01", "C02")) or "C0" in r["event"]
    )
    _assert_safe_end(res, io, recipe)


def test_late_period_is_skipped_not_burst(recipe):
    class Stalling(_Scripted):
        def step(self, t_s, meas):
            out = super().step(t_s, meas)
            if abs(t_s - 1.0) < 1e-6:
                clock.advance(0.33)  # this period's work took 0.33 s of (virtual) wall time
            return out

    clock = VirtualClock()
    io = FaultyIO(SimulatedCell(recipe, SCENARIOS["fig25"]), clock)
    res = run_weld(recipe, Stalling(recipe), io, plan_for(SCENARIOS["fig25"], recipe), 3.0, clock=clock)
    assert res.overruns == 1 and res.skipped == 6
    t = np.array([r["t_cmd_s"] for r in res.rows])
    assert np.min(np.diff(t)) >= recipe.control_period_s - 1e-9  # no catch-up burst
    rpm = np.array([r["rpm_cmd"] for r in res.rows])
    z = np.array([r["z_cmd_mm"] for r in res.rows])
    assert count_violations(rpm, z, recipe.limits, recipe.control_period_s, t) == 0


def test_a_late_last_period_skips_none_past_the_end(recipe):
    """Every period of the weld is run or skipped, once: a period late past the weld's end skips none."""

    class StallingLate(_Scripted):
        def step(self, t_s, meas):
            out = super().step(t_s, meas)
            if abs(t_s - 2.9) < 1e-6:
                clock.advance(0.33)  # the weld's last period (3 s, 0.05 s each) runs 0.33 s long
            return out

    clock = VirtualClock()
    io = FaultyIO(SimulatedCell(recipe, SCENARIOS["fig25"]), clock)
    res = run_weld(recipe, StallingLate(recipe), io, plan_for(SCENARIOS["fig25"], recipe), 3.0, clock=clock)
    assert res.status == "completed" and res.overruns == 1
    assert res.ticks + res.skipped == 60 and res.skipped == 1


def test_operator_stop_runs_the_exit_sequence(recipe):
    stop = StopRequest()

    class Stopper(_Scripted):
        def step(self, t_s, meas):
            if t_s >= 1.0:
                stop.request("operator stop (SIGTERM)")
            return super().step(t_s, meas)

    res, io = _weld(recipe, SCENARIOS["fig25"], 5.0, controller=Stopper(recipe), stop=stop)
    assert res.status == "interrupted" and res.exit_code == 130 and "S02" in res.reason
    _assert_safe_end(res, io, recipe)


def test_exception_in_a_driver_aborts_with_the_exit_sequence(recipe):
    def hook(io):
        io.fail_send_at = 1.0

    res, io = _weld(recipe, SCENARIOS["fig25"], 5.0, io_hook=hook)
    assert res.status == "aborted" and res.reason.startswith("S04") and "serial port vanished" in res.reason
    assert "Traceback" in res.error
    _assert_safe_end(res, io, recipe)


def test_startup_check_failure_never_closes_the_loops(recipe):
    res, io = _weld(recipe, SCENARIOS["fig25"], 5.0, [("trip", 0.0, 99.0, 1)])
    assert res.status == "aborted" and res.reason.startswith("S01") and "tripped" in res.reason
    assert res.ticks == 0 and io.sent == []
    _assert_safe_end(res, io, recipe)


def test_supervisor_starts_disarmed_and_refuses_to_check_before_arming(recipe):
    sup = Supervisor(recipe)
    assert sup.state == "disarmed"
    cell = SimulatedCell(recipe, SCENARIOS["fig25"])
    v = sup.check(0.0, cell.measure(0.0), CellStatus(), 2000.0, 10.5)
    assert v.action == "abort" and "not armed" in v.text
    v = sup.arm(0.0, cell.measure(0.0), CellStatus())  # no drive reading: the default status
    assert v.action == "abort" and "drive" in v.text and sup.state == "disarmed"


def test_log_is_never_overwritten(tmp_path):
    path = tmp_path / "weld.csv"
    WeldLogWriter(path).close()
    with pytest.raises(LogExists, match="never overwritten"):
        WeldLogWriter(path)


def test_log_rows_survive_without_close(tmp_path):
    path = tmp_path / "weld.csv"
    log = WeldLogWriter(path)
    for k in range(5):
        log.write({"t_s": k * 0.05, "rpm_cmd": 2000.0})
    assert len(_rows(path)) == 5  # flushed row by row, before any close
    log.close()


def test_a_failed_log_write_leaves_no_cut_row_and_stops_the_weld(tmp_path):
    """A real short write: the file-size limit cuts the file; the writer rolls back to the last whole row."""
    path = tmp_path / "weld.csv"
    script = f"""
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (3000, 3000))
from fswmpc.runtime.log import WeldLogWriter
log = WeldLogWriter({str(path)!r})
try:
    for k in range(1000):
        log.write({{"t_s": k * 0.05, "rpm_cmd": 2000.0 + k, "event": "x" * 7}})
except OSError as exc:
    print("failed", log.rows, exc.errno)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.stdout.startswith("failed"), out.stderr
    text = path.read_text()
    assert text.endswith("\n")
    rows = _rows(path)
    assert len(rows) == int(out.stdout.split()[1]) and all(r["event"] == "x" * 7 for r in rows)


def test_log_failure_mid_weld_aborts_with_the_exit_sequence(recipe, tmp_path):
    log = WeldLogWriter(tmp_path / "w.csv")

    class Breaker(_Scripted):
        def step(self, t_s, meas):
            if t_s >= 1.0 and not log.closed:
                os.close(log._fd)  # the disk went away: every later write fails
                log._fd = os.open(os.devnull, os.O_RDONLY)
            return super().step(t_s, meas)

    res, io = _weld(recipe, SCENARIOS["fig25"], 5.0, controller=Breaker(recipe), log=log)
    assert res.status == "aborted" and res.reason.startswith("S04")
    _assert_safe_end(res, io, recipe)


FAULT_KINDS = ("tc_open", "force_bad", "force_offset", "T_offset", "ack_lost", "phase", "trip", "drive_stale", "stall")
_VALUES = {
    "force_offset": (-4000.0, 6000.0),
    "T_offset": (-20.0, 40.0),
    "stall": (-3.0, 3.0),
    "drive_stale": (0.0, 1.0),
}


@st.composite
def fault_schedules(draw):
    n = draw(st.integers(0, 4))
    out = []
    for _ in range(n):
        kind = draw(st.sampled_from(FAULT_KINDS))
        t0 = draw(st.floats(0.0, 3.5))
        dt = draw(st.floats(0.05, 2.0))
        lo, hi = _VALUES.get(kind, (1.0, 1.0))
        v = draw(st.floats(lo, hi))
        if kind == "drive_stale":
            v = t0 - v
        out.append((kind, t0, t0 + dt, v))
    return out


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    scenario=st.sampled_from(["fig20", "fig21", "fig22", "fig25", "fig29", "corner"]),
    faults=fault_schedules(),
    controller=st.sampled_from(["integral", "smith"]),
)
def test_random_faults_never_send_outside_the_limits_and_always_end_safely(recipe, scenario, faults, controller):
    res, io = _weld(recipe, SCENARIOS[scenario], 4.0, faults, controller=controller)
    assert res.status in ("completed", "aborted")
    _assert_safe_end(res, io, recipe, ramp_down=bool(res.exit_steps) and res.exit_steps[1].name == "ramp_down")
    L = recipe.limits
    for _, rpm, z in io.sent:
        assert L.rpm_min <= rpm <= L.rpm_max and L.z_min_mm <= z <= L.z_max_mm


def test_safety_doc_table_is_the_code_table():
    from pathlib import Path

    from fswmpc.runtime.safety import markdown_table, supervisor_keys_markdown

    doc = (Path(__file__).resolve().parents[1] / "docs" / "safety.md").read_text()
    assert markdown_table() in doc and supervisor_keys_markdown() in doc


def test_a_live_weld_log_reads_back_as_a_weld_log(recipe, tmp_path):
    """identify / plot read a live log: the exit-sequence and end rows are not control periods."""
    from fswmpc.logformat import read_log

    path = tmp_path / "weld.csv"
    res, _ = _weld(recipe, SCENARIOS["fig25"], 3.0, log=WeldLogWriter(path))
    log = read_log(path)
    assert len(log.t_s) == res.ticks == 60
    assert np.allclose(log.z_cmd_mm, [r["z_cmd_mm"] for r in res.rows])


def test_hand_over_at_15_s_on_fig29_is_bumpless(recipe):
    sc = SCENARIOS["fig29"]
    res, _ = _weld(recipe, sc, 25.0, switch_to=make_controller("mpc", recipe), switch_at_s=15.0)
    assert res.status == "completed", res.reason
    k = next(i for i, r in enumerate(res.rows) if "hand-over" in r["event"])
    assert res.rows[k]["t_s"] == pytest.approx(15.0) and "integral -> mpc" in res.rows[k]["event"]
    assert {r["controller"] for r in res.rows[:k]} == {"integral"} and {r["controller"] for r in res.rows[k:]} == {
        "mpc"
    }
    L, Ts = recipe.limits, recipe.control_period_s
    for a, b in ((k - 1, k), (k, k + 1)):  # across the switch: within one period's rate limit
        assert abs(res.rows[b]["rpm_cmd"] - res.rows[a]["rpm_cmd"]) <= L.rpm_rate * Ts + 1e-9
        assert abs(res.rows[b]["z_cmd_mm"] - res.rows[a]["z_cmd_mm"]) <= L.z_rate * Ts + 1e-9
    assert res.metrics(sc, recipe).limit_violations == 0


def test_shadow_is_logged_never_sent_and_replays_offline(recipe, tmp_path):
    from fswmpc.runtime.replay import read_runtime_rows, replay

    sc = SCENARIOS["fig29"]
    path = tmp_path / "w.csv"
    shadowed, _ = _weld(recipe, sc, 12.0, log=WeldLogWriter(path), shadow=make_controller("mpc", recipe))
    plain, _ = _weld(recipe, sc, 12.0)
    # the shadow changed nothing that was sent
    assert [r["rpm_cmd"] for r in shadowed.rows] == [r["rpm_cmd"] for r in plain.rows]
    rows = read_runtime_rows(path)
    rpm_s = np.array([float(r["rpm_shadow"]) for r in rows])
    assert np.max(np.abs(rpm_s - np.array([float(r["rpm_cmd"]) for r in rows]))) > 1.0  # it would differ
    again = replay(make_controller("mpc", recipe), rows, plan_for(sc, recipe))
    ok = [i for i, r in enumerate(rows) if r["shadow_status"] != "fallback" and again.status[i] != "fallback"]
    assert len(ok) > 0.95 * len(rows)
    assert np.max(np.abs(again.rpm_cmd[ok] - rpm_s[ok])) < 0.5  # rpm, solver tolerance
    z_s = np.array([float(r["z_shadow_mm"]) for r in rows])
    assert np.max(np.abs(again.z_cmd_mm[ok] - z_s[ok])) < 1e-3  # mm


def test_a_failing_shadow_never_touches_the_weld(recipe):
    class Broken(_Scripted):
        name = "broken"

    sc = SCENARIOS["fig25"]
    res, _ = _weld(recipe, sc, 3.0)
    shadowed, _ = _weld(recipe, sc, 3.0, shadow=Broken(recipe, fail_at=1.0, how="raise"))
    assert shadowed.status == "completed"
    assert [r["rpm_cmd"] for r in shadowed.rows] == [r["rpm_cmd"] for r in res.rows]
    off = [r for r in shadowed.rows if "shadow broken switched off" in r["event"]]
    assert len(off) == 1 and off[0]["t_s"] == pytest.approx(1.0)


def test_simulation_runs_the_live_loop_and_shows_what_the_supervisor_would_do(recipe):
    from fswmpc.loop import simulate

    sc = SCENARIOS["corner"].with_loops("force")  # the plunge runaway of Fig. 3
    sim = simulate(recipe, sc, "integral")
    clock = VirtualClock()
    live = run_weld(
        recipe,
        make_controller("integral", recipe),
        SimulatedIO(SimulatedCell(recipe, sc), clock),
        plan_for(sc, recipe),
        sc.duration_s,
        clock=clock,
        supervise="observe",
    )
    # the same loop: the simulator's trace is the live loop's, command for command
    assert np.array_equal(sim.trace["rpm_cmd"], [r["rpm_cmd"] for r in live.rows])
    assert np.array_equal(sim.trace["z_cmd_mm"], [r["z_cmd_mm"] for r in live.rows])
    # observed, not enforced: the run went on, and says where a cell would have degraded, then aborted
    actions = [(a, why.split()[0]) for _, a, why in sim.observed]
    assert ("degrade", "P04") in actions and actions[-1] == ("abort", "P03")
    assert len(sim.trace["t_s"]) == round(sc.duration_s / recipe.control_period_s)


class _WallLikeClock(VirtualClock):
    """Virtual time that the loop takes for the wall clock (what it does for a real weld)."""

    wall = True


@pytest.mark.parametrize("fail_send_at", [None, 1.0])
def test_a_wall_clock_weld_keeps_the_collector_off_its_setup_and_gives_it_back(recipe, fail_send_at):
    """While a wall-clock weld runs, what existed at its start is frozen out of the collector's scans
    (no pause longer than the streams' staleness limits); whichever way the weld ends, it is given
    back. A weld in virtual time leaves the collector alone."""
    import gc

    assert gc.get_freeze_count() == 0
    for clock, frozen_during in ((_WallLikeClock(), True), (VirtualClock(), False)):
        io = FaultyIO(SimulatedCell(recipe, SCENARIOS["fig25"]), clock, ())
        io.fail_send_at = fail_send_at
        counts: list[int] = []
        res = run_weld(
            recipe,
            make_controller("integral", recipe),
            io,
            plan_for(SCENARIOS["fig25"], recipe),
            2.0,
            clock=clock,
            watchdog=False,
            on_period=lambda row, counts=counts: counts.append(gc.get_freeze_count()),
        )
        assert res.status == ("completed" if fail_send_at is None else "aborted"), res.reason
        assert counts and all((n > 0) == frozen_during for n in counts)
        assert gc.get_freeze_count() == 0


def test_frozen_heap_lasts_until_the_last_weld_in_the_process_releases_it():
    import gc

    from fswmpc.realtime import FrozenHeap

    assert gc.get_freeze_count() == 0
    a = FrozenHeap()
    b = FrozenHeap()  # a second weld at once in this process
    a.release()
    a.release()  # idempotent: it does not release b's hold
    assert gc.get_freeze_count() > 0
    b.release()
    assert gc.get_freeze_count() == 0


class _StallOnce:
    """Holds the loop at one period until the watchdog has begun the exit sequence (its retract went
    out): the watchdog fires exactly inside that period, whatever the machine's speed."""

    def __init__(self, t_s: float):
        self.t_s = t_s
        self.exit_begun = threading.Event()
        self.stalled = False

    def here(self, t_s: float) -> None:
        if not self.stalled and abs(t_s - self.t_s) < 1e-6:
            self.stalled = True
            assert self.exit_begun.wait(30.0), "the watchdog never fired"


@pytest.mark.parametrize("where", ["measure", "shadow"])
def test_a_watchdog_trip_inside_a_period_ends_the_weld_by_its_rule_and_no_period_row_follows(
    make_recipe, tmp_path, where
):
    """The watchdog's exit and the loop's period are atomic to each other: stalled before the
    supervisor's decision (measure), the period is dropped (nothing sent, no row); stalled after its
    command went out (the shadow controller), its row is logged before the exit's rows. Either way the
    weld ends by S05, never by the supervisor's "S01 supervisor is exiting", with no abort row."""
    recipe = make_recipe(supervisor={"watchdog_s": 1.0})  # no spurious trip on a loaded machine
    sc = SCENARIOS["fig27"]
    stall = _StallOnce(8.05)

    class StallingIO(FaultyIO):
        def measure(self, t_s):
            m = super().measure(t_s)
            if where == "measure":
                stall.here(t_s)
            return m

        def retract(self, z_mm, rate_mm_s, timeout_s):
            out = super().retract(z_mm, rate_mm_s, timeout_s)
            stall.exit_begun.set()
            return out

    class StallingShadow(_Scripted):
        name = "stalling"

        def step(self, t_s, meas):
            if where == "shadow":
                stall.here(t_s)
            return super().step(t_s, meas)

    clock = VirtualClock()
    io = StallingIO(SimulatedCell(recipe, sc), clock)
    path = tmp_path / "w.csv"
    res = run_weld(
        recipe,
        make_controller("smith", recipe),
        io,
        plan_for(sc, recipe),
        10.0,
        clock=clock,
        log=WeldLogWriter(path),
        watchdog=True,
        shadow=StallingShadow(recipe),
    )
    assert stall.stalled
    assert res.status == "aborted" and res.reason.startswith("S05 control loop stalled"), res.reason
    rows = _rows(path)
    first_exit = next(i for i, r in enumerate(rows) if r["action"] == "exit")
    assert [r["action"] for r in rows[first_exit:]] == ["exit"] * (len(rows) - first_exit - 1) + ["end"]
    assert rows[first_exit]["event"].startswith("stop_loops: loops opened: S05")
    assert rows[-1]["event"].startswith("aborted: S05") and rows[-1]["state"] == "faulted"
    periods = rows[:first_exit]
    assert "abort" not in {r["action"] for r in periods}
    last = 8.05 if where == "shadow" else 8.0  # the stalled period: logged if its command went out
    assert float(periods[-1]["t_s"]) == pytest.approx(last) and len(periods) == res.ticks
    assert [t for t, _, _ in io.sent] == pytest.approx([float(r["t_s"]) for r in periods])  # sent = logged
    assert [(s, why[:3]) for _, s, why in res.events][-2:] == [("exiting", "S05"), ("faulted", "S05")]
    _assert_safe_end(res, io, recipe)


def test_a_full_disk_mid_weld_aborts_by_S04_naming_the_log_and_keeps_the_result(recipe, tmp_path):
    """The log's writes fail with ENOSPC from 1 s on (its descriptor becomes /dev/full's): the weld
    is stopped through the exit sequence, its reason names the log and the disk (a known failure, not
    a bug's traceback), and the result keeps every period; the log keeps its whole rows."""
    path = tmp_path / "w.csv"
    log = WeldLogWriter(path)

    class Filler(_Scripted):
        def step(self, t_s, meas):
            if t_s >= 1.0 and not log.closed:
                full = os.open("/dev/full", os.O_WRONLY)
                os.dup2(full, log._fd)  # the disk is full from here on
                os.close(full)
            return super().step(t_s, meas)

    res, io = _weld(recipe, SCENARIOS["fig25"], 5.0, controller=Filler(recipe), log=log)
    assert res.status == "aborted" and res.exit_code == 1
    assert res.reason == f"S04 weld log {path}: No space left on device", res.reason
    assert res.error == "" and res.log_error == f"weld log {path}: No space left on device"
    assert res.ticks == 21 and res.rows[-1]["t_s"] == pytest.approx(1.0)  # the period whose row failed
    rows = _rows(path)
    assert len(rows) == 20 and path.read_text().endswith("\n")  # every whole row before the disk filled
    _assert_safe_end(res, io, recipe)


def test_a_weld_whose_exit_sequence_failed_has_its_own_exit_code(recipe):
    """The robot never retracts (the request goes unanswered): the weld completed, but its exit did not
    end safely, and the exit code says so (4), above completed (0) and aborted (1)."""

    def hook(io):
        io.retract = lambda z_mm, rate_mm_s, timeout_s: "no acknowledgement within 1 s"

    res, _ = _weld(recipe, SCENARIOS["fig25"], 2.0, io_hook=hook)
    assert res.status == "completed" and not res.exit_ok
    assert [s.name for s in res.exit_steps if not s.ok] == ["retract"]
    assert res.exit_code == 4
    res, _ = _weld(recipe, SCENARIOS["fig25"], 2.0)
    assert res.exit_ok and res.exit_code == 0
