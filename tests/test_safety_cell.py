"""The rows of the safety table that need a real port, through the virtual cell: real pseudo-terminals,
a real Modbus server.

Each weld runs the real drivers, supervisor, exit sequence and log against a
virtual cell with one injected fault, on the wall clock; each virtual cell runs in its own process
(:class:`~fswmpc.drivers.virtual.process.CellProcess`), as a real cell is other hardware, with the
cell file's shipped staleness and link limits. The welds are short and run three at a time,
started 0.4 s apart (a module fixture), so the whole table takes about twenty seconds. Every
test asserts the response and its timing, that every
command stayed inside the limits and the rate limits per wall second, that
the exit sequence ran (tool retracted, then spindle stopped, as the emulated
robot saw it) and that the log shows the event and the end. The rows whose
response needs no port (an operator stop, an exception in the loop, a
failing, slow or late controller) are shown in virtual time in
``tests/test_runtime.py``, as the table says.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import pytest

from fswmpc.cellio import StopRequest
from fswmpc.controllers import make_controller
from fswmpc.controllers.base import Controller, StepResult
from fswmpc.drivers.config import load_cell_config
from fswmpc.drivers.runner import DriverCell
from fswmpc.drivers.virtual import VirtualOptions
from fswmpc.drivers.virtual.process import CellProcess
from fswmpc.limits import count_violations
from fswmpc.recipe import recipe_from_dict
from fswmpc.runtime.control import plan_for
from fswmpc.runtime.log import WeldLogWriter
from fswmpc.runtime.run import run_weld
from fswmpc.runtime.safety import RULES
from fswmpc.scenarios import get_scenario
from tests.cell_stalls import SCHEDULING_ALLOWANCE_S, monotonic_stalls, unexplained_holds

_CELLS_AT_ONCE = 3  # welds side by side: their loops and drivers share this process, each cell has its own
# cell starts at least this far apart: opening a cell and its drivers and the tare are the busiest
# 0.5 s of a weld, and on a loaded machine two of them at once starve the other cells' streams
STAGGER_S = 0.4
_last_start = [-math.inf]
_start_lock = threading.Lock()
APPROACH_S = 0.8  # PLUNGE before the traverse: time to open the drivers and tare
# the exit as fast as the recipe allows (10 mm out in 0.2 s, 2000 rpm to 0 in 0.1 s): the order
# and the confirmations are what the tests look at, not the ramps
FAST_EXIT = {"retract_rate_mm_s": 50.0, "spindle_stop_rate_rpm_s": 20000.0, "exit_margin_s": 1.0}


@dataclass
class Weld:
    """One faulted weld through the virtual cell and what came of it."""

    faults: str = ""  # fault SPEC, times from the start of the traverse
    cell_faults: str = ""  # fault SPEC, times from the start of the virtual cell
    traverse_s: float | None = None  # the robot program's traverse (default: 3 s longer than the weld)
    duration_s: float = 2.5
    scenario: str = "fig20"
    controller: object = "integral"
    supervisor: dict = field(default_factory=dict)
    during: object = None  # callable(vcell, drivers, stop, t_traverse0) run in a thread at the start
    # filled in by the run
    result: object = None
    rows: list = field(default_factory=list)
    robot: object = None
    recipe: object = None
    t0_cell: float = 0.0  # monotonic time of the traverse start (virtual-cell time APPROACH_S)
    stalls: list = field(default_factory=list)  # the cell's stalls: (monotonic start, length [s])


def _faults(w: Weld):
    """Fault times are given from the traverse start; the virtual cell counts from its own start."""
    from fswmpc.drivers.virtual.faults import parse_faults

    shifted = [dataclasses.replace(f, start_s=f.start_s + APPROACH_S) for f in parse_faults(w.faults)]
    return shifted + parse_faults(w.cell_faults)


def _run(w: Weld, recipe_data: dict, tmp: str) -> Weld:
    data = {**recipe_data, "supervisor": {**recipe_data.get("supervisor", {}), **FAST_EXIT, **w.supervisor}}
    recipe = recipe_from_dict(data, "<safety test>")
    w.recipe = recipe
    sc = get_scenario(w.scenario, recipe)
    sc = sc.with_duration(w.duration_s) if w.duration_s > sc.settle_s else sc
    cfg = load_cell_config()
    # the shipped stream limits (staleness, link timeouts): each emulated device runs in its cell's
    # own process, and the drivers drain what arrived at every read, stamped by the frame counters,
    # so a busy host is not a stale sensor. A Modbus reply may take more than the shipped 0.1 s when
    # three cells and their welds share two loaded cores (it is polled by a thread, D02 judges age).
    cfg = dataclasses.replace(cfg, spindle=dataclasses.replace(cfg.spindle, timeout_s=0.3))
    opts = VirtualOptions(
        approach_s=APPROACH_S,
        traverse_s=w.traverse_s or w.duration_s + 3.0,
        retract_rate_mm_s=FAST_EXIT["retract_rate_mm_s"],  # the robot program's own safe stop, as the host's
        spindle_stop_rate_rpm_s=FAST_EXIT["spindle_stop_rate_rpm_s"],
    )
    path = os.path.join(tmp, f"weld-{id(w)}.csv")
    stop = StopRequest()
    ctrl = make_controller(w.controller, recipe) if isinstance(w.controller, str) else w.controller(recipe)
    w.ctrl = ctrl
    with _start_lock:
        time.sleep(max(0.0, _last_start[0] + STAGGER_S - time.monotonic()))
        _last_start[0] = time.monotonic()
    with CellProcess(recipe, sc, cfg, faults=_faults(w), options=opts) as vcell:
        w.cell_t0 = vcell.t0
        w.t0_cell = vcell.t0 + APPROACH_S
        with WeldLogWriter(path) as log, DriverCell(vcell.cell_config(), settle_s=0.1) as drivers:
            if w.during is not None:
                threading.Thread(target=w.during, args=(vcell, drivers, stop, w), daemon=True).start()
            w.result = run_weld(recipe, ctrl, drivers, plan_for(sc, recipe), w.duration_s, log=log, stop=stop)
        vcell.stop(wait_safe_stop_s=3.0)  # let the robot finish its stop (its own, if the host could not)
        w.robot = vcell.robot
        w.stalls = monotonic_stalls(vcell)
        vcell.check()
    with open(path) as fh:
        w.rows = list(csv.DictReader(fh))
    return w


# ----------------------------------------------------------------------------- scripted controllers


class _Ramp(Controller):
    """From loop time 1 s, moves z* (or w*) steadily at 80 % of its rate limit: with the robot stalled
    the following error grows at that rate."""

    name = "ramp"
    axis = "z"

    def _start(self, t_s, meas):
        self.t_start = t_s

    def step(self, t_s, meas):
        L = self.recipe.limits
        if t_s - self.t_start < 1.0:
            return StepResult(self.rpm_last, self.z_last)
        if self.axis == "z":
            rpm, z, fl = self._limit(self.rpm_last, self.z_last + 0.8 * L.z_rate * self.Ts)
        else:
            rpm, z, fl = self._limit(self.rpm_last + 0.8 * L.rpm_rate * self.Ts, self.z_last)
        return StepResult(rpm, z, limit=fl)


class _RampRpm(_Ramp):
    axis = "rpm"


class _Scripted(Controller):
    """Holds the command; from 1 s into the weld it misbehaves every period (or ``once``)."""

    name = "scripted"
    once = False

    def _start(self, t_s, meas):
        self.t_start = t_s
        self.done = False

    def step(self, t_s, meas):
        if t_s - self.t_start > 1.0 and not (self.once and self.done):
            self.done = True
            self.misbehave()
        return StepResult(self.rpm_last, self.z_last)

    def misbehave(self) -> None:
        raise NotImplementedError


class _Stalling(_Scripted):
    name = "stalling"
    once = True

    def misbehave(self):
        self.stall_at = time.monotonic()
        time.sleep(1.5)  # the loop stops beating


def _wait_for(w: Weld, delay: float) -> None:
    """Until ``delay`` seconds into the traverse."""
    while time.monotonic() < w.t0_cell + delay:
        time.sleep(0.01)


def _hang_up_robot_after(delay):
    def during(vcell, drivers, stop, w):
        _wait_for(w, delay)
        vcell.hang_up("robot")

    return during


WELDS = {
    "S01": Weld(cell_faults="trip:spindle"),
    "S03": Weld(duration_s=2.0),
    "S05": Weld(duration_s=4.0, controller=_Stalling),
    "R01": Weld(duration_s=4.0, during=_hang_up_robot_after(1.2)),
    "R02": Weld(duration_s=4.0, faults="deaf:robot@1.2"),
    "R03": Weld(duration_s=4.0, traverse_s=1.2),
    "R04": Weld(duration_s=4.0, faults="delay:robot@1.2,delay=0.2"),
    "R05z": Weld(duration_s=4.0, controller=_Ramp, faults="stall:robot@0.9"),
    "R05rpm": Weld(duration_s=4.0, controller=_RampRpm, faults="stall:robot@0.9"),
    "D01": Weld(duration_s=4.0, faults="trip:spindle@1.2"),
    "D02": Weld(duration_s=4.0, faults="cut:spindle@1.2"),
    "D03": Weld(duration_s=4.0, faults="slip:spindle@1.2,value=600"),
    "D04": Weld(duration_s=4.0, faults="freeze:torque@1.2,value=60"),
    "P01": Weld(duration_s=4.0, faults="spike:force@1.2+1,value=30000"),
    "P02": Weld(duration_s=4.0, faults="spike:force@1.2+2,value=-3600"),
    "P03": Weld(duration_s=4.0, faults="freeze:probe@1.2,value=580"),  # the probe reads 580 degC
    "P04": Weld(duration_s=2.5, faults="freeze:probe@1.2+0.3,value=570"),  # 570 degC for 0.3 s
    "P05": Weld(duration_s=2.5, faults="spike:force@1.2+0.12,value=2000"),
    "P06": Weld(duration_s=4.0, faults="tc_open:probe@1.2"),
    "P07": Weld(duration_s=6.0, faults=";".join(f"drop:force@{1.0 + 0.6 * i:.1f}+0.4" for i in range(7))),
    # the probe stuck at 540 degC with its noise on it (a std of 1 degC per sample): no range, jump or
    # frozen check sees it; the shoulder, still following the tool, does (P09)
    "P09": Weld(duration_s=5.0, faults="freeze:probe@3.0,value=540,noise=1"),
}


@pytest.fixture(scope="module")
def welds(recipe_data, tmp_path_factory):
    tmp = str(tmp_path_factory.mktemp("safety"))
    with ThreadPoolExecutor(max_workers=_CELLS_AT_ONCE) as pool:
        futures = {k: pool.submit(_run, w, recipe_data, tmp) for k, w in WELDS.items()}
        return {k: f.result() for k, f in futures.items()}


# ----------------------------------------------------------------------------- common checks


def _periods(w: Weld) -> list[dict]:
    return [r for r in w.rows if r["action"] not in ("exit", "end")]


def _tt(w: Weld, t_loop: str | float) -> float:
    """Loop time (0 at the first period) -> traverse time (0 when the robot began the traverse)."""
    return float(t_loop) + w.result.clock_t0 - w.t0_cell


def _holds_after(w: Weld, t_fault: float) -> list[dict]:
    """Held periods from the fault's onset on (traverse time)."""
    return [r for r in _periods(w) if r["action"] == "hold" and _tt(w, r["t_s"]) >= t_fault - 0.06]


def _story(w: Weld) -> str:
    """How the weld went, for a failing assertion: its end and every period that was not a plain
    'continue' (traverse time, action, event), so a rare failure shows its cause in the report."""
    res = w.result
    lines = [f"status {res.status}: {res.reason}"]
    lines += [
        f"  {_tt(w, r['t_s']):7.3f} s  {r['action']:<9} {r['event']}"
        for r in w.rows
        if r["action"] != "continue" or r["event"]
    ]
    return "\n".join(lines[:60])


def _assert_commands_safe(w: Weld) -> None:
    rows = [r for r in _periods(w) if r["rpm_cmd"]]
    if not rows:
        return
    L = w.recipe.limits
    rpm = np.array([float(r["rpm_cmd"]) for r in rows])
    z = np.array([float(r["z_cmd_mm"]) for r in rows])
    t = np.array([float(r["t_cmd_s"]) for r in rows])
    assert count_violations(rpm, z, L, w.recipe.control_period_s, t) == 0
    for _, rpm_r, z_r in w.robot.received:  # what reached the robot: inside the bounds
        assert L.rpm_min <= rpm_r <= L.rpm_max and L.z_min_mm <= z_r <= L.z_max_mm


def _assert_exit(w: Weld, host_confirms: bool = True, ramp_down: bool = False) -> None:
    res = w.result
    names = [s.name for s in res.exit_steps]
    assert names == ["stop_loops", "ramp_down" if ramp_down else "hold_speed", "retract", "stop_spindle"]
    if host_confirms:
        assert res.exit_ok, res.exit_steps
    robot = w.robot
    assert robot.retracted_at is not None and robot.spindle_stopped_at is not None, robot.exit_log
    assert robot.retracted_at <= robot.spindle_stopped_at  # tool out first, then the spindle stops
    exits = [r["event"].split(":")[0] for r in w.rows if r["action"] == "exit"]
    assert exits == names
    assert w.rows[-1]["action"] == "end" and w.rows[-1]["event"].startswith(res.status)


def _assert_aborted(w: Weld, code: str, within_s: tuple[float, float] | None = None) -> float:
    res = w.result
    assert res.status == "aborted" and res.reason.startswith(code), res.reason
    assert code in w.rows[-1]["event"]
    _assert_commands_safe(w)
    if not _periods(w):
        return float("nan")
    t_abort = _tt(w, _periods(w)[-1]["t_s"])
    if within_s is None:
        return t_abort
    lo, hi = within_s
    assert lo <= t_abort <= hi + SCHEDULING_ALLOWANCE_S, (t_abort, _story(w))
    return t_abort


# ----------------------------------------------------------------------------- one test per row


def test_every_rule_has_its_test_here():
    """Each row names a test here (through the virtual cell) or ``module::name`` (in virtual time)."""
    import importlib

    missing = []
    for r in RULES:
        module, _, name = r.test.rpartition("::")
        where = vars(importlib.import_module(module.removesuffix(".py"))) if module else globals()
        if not callable(where.get(name)):
            missing.append(r.code)
    assert not missing


def test_startup_check_keeps_the_cell_disarmed(welds):
    w = welds["S01"]
    assert w.result.status == "aborted" and w.result.reason.startswith("S01") and "tripped" in w.result.reason
    assert w.result.ticks == 0 and not w.robot.received  # the loops never closed: no CMD reached the robot
    _assert_exit(w)


def test_completed_weld_retracts_then_stops_the_spindle(welds):
    w = welds["S03"]
    assert w.result.status == "completed" and w.result.exit_code == 0, _story(w)
    assert not unexplained_holds(_periods(w), w.result.clock_t0, w.stalls, w.recipe.control_period_s), (
        _story(w),
        w.stalls,
    )
    # every period logged; a period the loaded machine made late is skipped and counted (C03), never lost
    assert len(_periods(w)) == w.result.ticks and w.result.ticks + w.result.skipped >= 38
    _assert_commands_safe(w)
    _assert_exit(w)
    ret = [e for e in w.robot.exit_log if e[1] == "RET"][0]
    assert ret[2][0] == pytest.approx(w.recipe.supervisor.z_clear_mm)


def test_stalled_loop_is_stopped_by_the_watchdog(welds):
    w = welds["S05"]
    assert w.result.status == "aborted" and w.result.reason.startswith("S05"), w.result.reason
    ret_tau = [e[0] for e in w.robot.exit_log if e[1] == "RET"][0]
    silence = w.cell_t0 + ret_tau - w.ctrl.stall_at  # stall start -> the retract request reached the robot
    wd = w.recipe.supervisor.watchdog_s
    assert wd - 0.05 <= silence <= wd + 0.35, silence  # the watchdog thread, not the stuck loop, retracted
    _assert_commands_safe(w)
    _assert_exit(w)


def test_robot_link_cut_aborts(welds):
    w = welds["R01"]
    t = _assert_aborted(w, "R01", (1.15, 1.35))
    # the host cannot reach the robot any more: its exit steps say so, the robot's own watchdog stops the cell
    assert not w.result.exit_ok and "retract" in [s.name for s in w.result.exit_steps if not s.ok]
    _assert_exit(w, host_confirms=False)
    assert t == t


def test_robot_not_hearing_the_host_aborts(welds):
    w = welds["R02"]
    # the host's frames stop reaching the robot: its acknowledgements stop first (R04); the host's exit
    # requests are not heard either, and the robot's own watchdog (link = 0) stops the cell after 1 s
    _assert_aborted(w, "R04", (1.2 + 0.15, 1.2 + 0.15 + 0.3 + 0.15))
    retract = next(s for s in w.result.exit_steps if s.name == "retract")
    assert "not acknowledged" in retract.detail  # said, not hidden, even though the tool came out
    assert w.robot.program_stop is not None and w.robot.program_stop[1] == "watchdog"
    _assert_exit(w, host_confirms=False)


def test_robot_leaving_traverse_aborts(welds):
    w = welds["R03"]
    _assert_aborted(w, "R03", (1.2, 1.2 + 0.3))
    _assert_exit(w)


def test_lost_acknowledgements_hold_then_abort(welds):
    w = welds["R04"]
    held = _holds_after(w, 1.2)
    assert held and "R04" in held[0]["event"], _story(w)
    t_hold = _tt(w, held[0]["t_s"])
    t_abort = _assert_aborted(w, "R04", (1.2 + 0.15, 1.2 + 0.15 + 0.3 + 0.2))
    assert t_abort - t_hold == pytest.approx(w.recipe.supervisor.ack_abort_s, abs=0.06 + SCHEDULING_ALLOWANCE_S)
    assert len({(r["rpm_cmd"], r["z_cmd_mm"]) for r in held}) == 1  # held: commands did not move
    _assert_exit(w)


@pytest.mark.parametrize("axis", ["z", "rpm"])
def test_following_error_aborts(welds, axis):
    w = welds["R05z" if axis == "z" else "R05rpm"]
    _assert_aborted(w, "R05")
    rows = _periods(w)
    t = float(rows[-1]["t_s"])  # loop time: the ramp began at loop time 1.0, the robot stalled before
    p, L = w.recipe.supervisor, w.recipe.limits
    sent, applied, limit = (
        ("z_cmd_mm", "z_applied_mm", p.z_follow_mm) if axis == "z" else ("rpm_cmd", "rpm_applied", p.rpm_follow)
    )
    # the period whose check first saw |sent - applied| over the limit (the command sent the period before)
    t_over = next(
        float(b["t_s"]) for a, b in itertools.pairwise(rows) if abs(float(a[sent]) - float(b[applied])) > limit
    )
    assert p.follow_s - 0.06 <= t - t_over <= p.follow_s + SCHEDULING_ALLOWANCE_S + 0.06, (t - t_over, _story(w))
    # the ramp moves once per period it steps: with none held or skipped, the error crosses the limit
    # where 80 % of the rate limit puts it; a loaded host's held or skipped periods only delay it
    grow = p.z_follow_mm / (0.8 * L.z_rate) if axis == "z" else p.rpm_follow / (0.8 * L.rpm_rate)
    assert t_over >= 1.0 + grow - 0.06, (t_over, _story(w))
    ramp = [r for r in rows if 1.0 - 1e-9 <= float(r["t_s"]) <= t_over]
    if w.result.skipped == 0 and all(r["action"] != "hold" for r in ramp):
        assert t_over <= 1.0 + grow + 0.1, (t_over, _story(w))
    _assert_exit(w)


def test_drive_trip_aborts(welds):
    w = welds["D01"]
    _assert_aborted(w, "D01", (1.2, 1.2 + 0.2 + 0.3 + 0.1))  # next 5 Hz poll (0.3 s Modbus timeout)
    _assert_exit(w)


def test_drive_link_cut_degrades_then_aborts(welds):
    w = welds["D02"]
    degraded = [r for r in _periods(w) if r["action"] == "degrade"]
    # degraded from the first failed poll (a 0.3 s Modbus timeout after the cut; on a loaded machine
    # the polls before the cut may already have been slow, so the abort can come first)
    # (each degraded period's cause names its rules; its event may say "resume" after a hold)
    assert all("D02" in r["cause"] for r in degraded), _story(w)
    assert degraded or "no reply" in w.result.reason
    stale = w.recipe.supervisor.drive_stale_s
    _assert_aborted(w, "D02", (1.2 + stale - 0.25, 1.2 + stale + 0.3))
    _assert_exit(w)  # the spindle stop is confirmed by the robot; the drive is unreadable (said in the step)
    assert "drive not readable" in w.result.exit_steps[-1].detail
    assert w.result.max_tick_ms < 150  # the 0.3 s Modbus timeouts never stalled a control period


def test_drive_speed_mismatch_aborts(welds):
    w = welds["D03"]
    p = w.recipe.supervisor
    _assert_aborted(w, "D03", (1.2 + p.follow_s - 0.05, 1.2 + p.follow_s + 0.5))
    assert "drive turns" in w.result.reason
    _assert_exit(w)  # the robot confirms the stop; the slipping drive reads 500 rpm below it (at 0: 0)


def test_torque_over_limit_aborts(welds):
    w = welds["D04"]
    _assert_aborted(w, "D04", (1.2, 1.2 + 0.55))
    _assert_exit(w)


def test_force_over_ceiling_aborts_at_once(welds):
    w = welds["P01"]
    _assert_aborted(w, "P01", (1.2, 1.2 + 0.11))
    # at most the one period whose revolution average straddles the onset (saturated, below the
    # ceiling) is held; never 0.5 s at the same z
    assert len(_holds_after(w, 1.2)) <= 1, _story(w)
    _assert_exit(w)


def test_loss_of_contact_aborts(welds):
    w = welds["P02"]
    _assert_aborted(w, "P02", (1.2, 1.2 + 0.1))
    _assert_exit(w)


def test_over_temperature_ramps_down_and_aborts(welds):
    w = welds["P03"]
    _assert_aborted(w, "P03")
    _assert_exit(w, ramp_down=True)
    spn = [e for e in w.robot.exit_log if e[1] == "SPN"]
    assert spn[0][2][0] == pytest.approx(w.recipe.limits.rpm_min)  # first down to rpm_min ...
    assert spn[-1][2][0] == 0.0  # ... and stopped after the retract


def test_hot_weld_degrades_with_a_speed_cap(welds):
    w = welds["P04"]
    degraded = [r for r in _periods(w) if r["action"] == "degrade"]
    assert degraded and "P04" in degraded[0]["event"]
    cap = float(degraded[0]["rpm_cmd"])
    assert max(float(r["rpm_cmd"]) for r in degraded) <= cap + 1e-6
    assert w.result.status == "completed"
    _assert_commands_safe(w)
    _assert_exit(w)


def test_implausible_force_jump_is_held(welds):
    w = welds["P05"]
    held = _holds_after(w, 1.2)
    assert held and "P05" in held[0]["event"], _story(w)
    assert len({r["z_cmd_mm"] for r in held}) == 1  # z* did not follow the jump
    assert w.result.status == "completed"
    _assert_commands_safe(w)
    _assert_exit(w)


def test_lasting_sensor_fault_holds_then_aborts(welds):
    w = welds["P06"]
    held = _holds_after(w, 1.2)
    assert held and "P06" in held[0]["event"], _story(w)
    t_hold = _tt(w, held[0]["t_s"])
    t = _assert_aborted(w, "P06", (1.2, 1.2 + 0.5 + 0.2))
    assert t - t_hold == pytest.approx(w.recipe.supervisor.hold_timeout_s, abs=0.06 + SCHEDULING_ALLOWANCE_S)
    _assert_exit(w)


def test_a_probe_stuck_with_noise_is_caught_by_the_shoulder_through_the_virtual_cell(welds):
    w = welds["P09"]
    _assert_aborted(w, "P09", (3.0, 3.0 + w.recipe.supervisor.residual_hold_s + 0.3))
    _assert_exit(w, ramp_down=True)


def test_flapping_force_signal_aborts(welds):
    w = welds["P07"]
    _assert_aborted(w, "P07", (1.6, 2.9))
    _assert_exit(w)


# ----------------------------------------------------------------------------- property: random faults

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_KINDS = (
    "drop:robot",
    "delay:robot",
    "cut:robot",
    "corrupt:robot",
    "deaf:robot",
    "stall:robot",
    "cut:spindle",
    "modbus_timeout:spindle",
    "modbus_exception:spindle",
    "trip:spindle",
    "slip:spindle",
    "tc_open:probe",
    "freeze:force",
    "drop:force",
    "spike:force",
)


@st.composite
def _fault_spec(draw) -> str:
    parts = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(_KINDS))
        start = draw(st.floats(0.3, 2.5))
        dur = draw(st.floats(0.05, 1.5))
        extra = ""
        if kind == "spike:force":
            extra = f",value={draw(st.sampled_from([-3000.0, 2500.0, 12000.0]))}"
        elif kind == "slip:spindle":
            extra = ",value=500"
        parts.append(f"{kind}@{start:.2f}+{dur:.2f}{extra}")
    return ";".join(parts)


@st.composite
def _random_weld(draw) -> Weld:
    scenario = draw(st.sampled_from(["fig20", "fig22", "fig25", "recipe"]))
    controller = draw(st.sampled_from(["integral", "smith"]))
    return Weld(faults=draw(_fault_spec()), duration_s=3.0, scenario=scenario, controller=controller)


# each example is three differently faulted welds side by side (as the table's welds run): 3 examples,
# 9 welds, each with 1-3 of the 15 fault kinds, drawn over 4 scenarios and 2 controllers
@settings(max_examples=3, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(welds=st.lists(_random_weld(), min_size=_CELLS_AT_ONCE, max_size=_CELLS_AT_ONCE, unique_by=lambda w: w.faults))
def test_random_faults_through_the_virtual_cell_stay_in_limits_and_end_safely(recipe_data, tmp_path_factory, welds):
    tmp = str(tmp_path_factory.mktemp("prop"))
    with ThreadPoolExecutor(max_workers=_CELLS_AT_ONCE) as pool:
        done = list(pool.map(lambda w: _run(w, recipe_data, tmp), welds))
    for w in done:
        assert w.result.status in ("completed", "aborted"), (w.faults, w.result.reason)
        _assert_commands_safe(w)
        # the tool came out before the spindle stopped -- by the host's exit sequence or the robot's own stop
        _assert_exit(w, host_confirms=False, ramp_down=w.result.exit_steps[1].name == "ramp_down")
