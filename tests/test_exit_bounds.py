"""The exit sequence ends in bounded time: exit rates the robot can execute, frames that carry them
exactly, a deadline on every step, and one bound on the whole sequence for any accepted recipe.

In virtual time on the simulated cell, behind the real encoders and decoders of the robot's
safe-stop frames (``RET``, ``SPN``), and through ``fswmpc recipe check`` for the recipe's side.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fswmpc.cellio import VirtualClock
from fswmpc.cli import main
from fswmpc.drivers.robot_protocol import encode_retract, encode_spindle, parse_host_frame
from fswmpc.models.io import SimulatedIO
from fswmpc.models.simulated_cell import SimulatedCell
from fswmpc.recipe import Limits, SupervisorParams, recipe_from_dict
from fswmpc.runtime.control import plan_for
from fswmpc.runtime.exit import ExitSequence
from fswmpc.runtime.run import run_weld
from fswmpc.scenarios import SCENARIOS
from fswmpc.schema import check_bounds

#: The virtual robot program's own limits on a safe-stop request (fswmpc.drivers.virtual.VirtualOptions).
ROBOT_MAX_RETRACT_MM_S = 100.0
ROBOT_MAX_SPINDLE_RPM_S = 20000.0


class FramedIO(SimulatedIO):
    """The simulated cell with the robot program's side of the safe stop.

    Each request goes through the host's encoder and the robot's parser, as on the wire; the
    program refuses (``NAK RANGE``) a rate outside 0 < rate <= its maximum, and the host's
    driver resends a refused request until its timeout has passed. ``dead``: the robot
    acknowledges nothing and never moves. At ``own_stop_s`` the program runs its own safe stop
    (its end of the traverse), whatever the host asked.
    """

    def __init__(self, cell, clock, own_stop_s=math.inf, dead=False, z_reported=None):
        super().__init__(cell, clock)
        self.own_stop_s = own_stop_s
        self.dead = dead
        self.z_reported = z_reported  # a robot that reports this z* and never reaches the clearance
        self.timeouts: list[tuple[str, float]] = []  # (RET | SPN, timeout the host gave the request)
        self.refused: list[str] = []
        self.own_stop_at: float | None = None

    def _refuse(self, what: str, timeout_s: float) -> str:
        self.clock.sleep_until(self.clock.now() + timeout_s)  # resent until the timeout: refused each time
        self.refused.append(what)
        return "CommandRefused: robot refused command 41: RANGE"

    def retract(self, z_mm, rate_mm_s, timeout_s):
        self.timeouts.append(("RET", timeout_s))
        frame = parse_host_frame(encode_retract(41, z_mm, rate_mm_s))
        if self.dead:
            self.clock.sleep_until(self.clock.now() + timeout_s)
            return "DeviceTimeout: robot: no acknowledgement of command 41"
        if not 0.0 < frame.rate_mm_s <= ROBOT_MAX_RETRACT_MM_S:
            return self._refuse("RET", timeout_s)
        return super().retract(frame.z_mm, frame.rate_mm_s, timeout_s)

    def spindle(self, rpm, rate_rpm_s, timeout_s):
        self.timeouts.append(("SPN", timeout_s))
        frame = parse_host_frame(encode_spindle(42, rpm, rate_rpm_s))
        if self.dead:
            self.clock.sleep_until(self.clock.now() + timeout_s)
            return "DeviceTimeout: robot: no acknowledgement of command 42"
        if not 0.0 < frame.rate_rpm_s <= ROBOT_MAX_SPINDLE_RPM_S:
            return self._refuse("SPN", timeout_s)
        return super().spindle(frame.rpm, frame.rate_rpm_s, timeout_s)

    def status(self):
        if self.clock.now() >= self.own_stop_s and self.own_stop_at is None:  # the program's own safe stop
            self.own_stop_at = self.clock.now()
            super().retract(0.0, 5.0, 0.0)
            super().spindle(0.0, 1000.0, 0.0)
        st = super().status()
        if self.z_reported is not None:
            st = dataclasses.replace(st, z_applied_mm=self.z_reported)
        return st


def _exit(recipe, ramp_down=False, **io_options):
    """The exit sequence alone, from the operating point, on a virtual clock: (steps, io)."""
    clock = VirtualClock()
    io = FramedIO(SimulatedCell(recipe, SCENARIOS["fig25"]), clock, **io_options)
    steps = ExitSequence(recipe, io, clock, 0.0).run("test", ramp_down=ramp_down)
    return steps, io


def _unchecked(recipe, **supervisor):
    """``recipe`` with [supervisor] values set without validation (a recipe from before the bounds)."""
    return dataclasses.replace(recipe, supervisor=dataclasses.replace(recipe.supervisor, **supervisor))


def _step(steps, name):
    return next(s for s in steps if s.name == name)


# ----------------------------------------------------------------------------- the sequence


def test_a_retract_the_frame_cannot_carry_fails_at_its_deadline_not_when_the_robot_gives_up(recipe):
    """0.004 mm/s went out as "0.00": refused, and the host waited 2627 s for the tool to come out;
    the robot's own stop at 299 s was then logged as an ok retract "on its own"."""
    slow = _unchecked(recipe, retract_rate_mm_s=0.004)
    steps, io = _exit(slow, own_stop_s=299.0)
    retract = _step(steps, "retract")
    assert not retract.ok, retract
    assert "cannot be sent exactly" in retract.detail and "own" not in retract.detail
    # its deadline: the retract's expected time, capped at the recipe's 30 s, plus exit_margin_s
    assert retract.t_s <= 30.0 + slow.supervisor.exit_margin_s + 1e-9, retract
    assert retract.z_applied_mm == steps[0].z_applied_mm > 10.0  # the tool is still in the plate
    # the next step is taken anyway, long before the program's own stop
    stop = _step(steps, "stop_spindle")
    assert stop.ok and stop.t_s < 299.0, stop


def test_a_spindle_stop_the_frame_cannot_carry_fails_at_its_deadline(recipe):
    """0.01 rpm/s went out as "0.0": the spindle still turned 38 s after the retract."""
    slow = _unchecked(recipe, spindle_stop_rate_rpm_s=0.01)
    steps, io = _exit(slow, own_stop_s=299.0)
    assert _step(steps, "retract").ok
    stop = _step(steps, "stop_spindle")
    assert not stop.ok and "cannot be sent exactly" in stop.detail and "own" not in stop.detail, stop
    took = stop.t_s - _step(steps, "retract").t_s
    assert took <= 30.0 + slow.supervisor.exit_margin_s + 1e-9, stop


def test_a_refused_request_is_failed_even_when_the_robot_moves_after_the_deadline(recipe):
    """A request the robot refuses (150 mm/s, above its 100 mm/s): the step fails at its deadline;
    the program's own stop later does not make it an ok step."""
    refused = _unchecked(recipe, retract_rate_mm_s=150.0)
    steps, io = _exit(refused, own_stop_s=10.0)
    retract = _step(steps, "retract")
    assert io.refused == ["RET"] and not retract.ok, retract
    z0 = steps[0].z_applied_mm
    assert retract.t_s == pytest.approx(z0 / 150.0 + refused.supervisor.exit_margin_s)
    assert "refused" in retract.detail and "own" not in retract.detail


def test_a_slow_retract_the_robot_accepts_is_failed_at_the_capped_deadline(recipe):
    """0.01 mm/s goes out exactly and the robot starts crawling: 1050 s for 10.5 mm. The step's
    deadline is capped at 30 s + exit_margin_s; the program's stop at 31 s lifts the tool only after it."""
    crawl = _unchecked(recipe, retract_rate_mm_s=0.01)
    steps, io = _exit(crawl, own_stop_s=31.0)
    retract = _step(steps, "retract")
    assert io.refused == [] and not retract.ok, retract
    assert retract.t_s == pytest.approx(30.0 + crawl.supervisor.exit_margin_s)


def test_a_robot_that_reports_a_far_position_is_failed_within_the_recipes_deadline(recipe):
    """The deadline is the recipe's, not the robot's report's: a robot that says 900 mm deep and
    never reaches the clearance fails within (z_max_mm - z_clear_mm) / retract_rate + exit_margin_s."""
    steps, io = _exit(recipe, z_reported=900.0)
    retract = _step(steps, "retract")
    p, L = recipe.supervisor, recipe.limits
    deadline = (L.z_max_mm - p.z_clear_mm) / p.retract_rate_mm_s + p.exit_margin_s  # 5.6 s
    assert not retract.ok and retract.t_s == pytest.approx(deadline), retract
    from fswmpc.runtime.exit import exit_bound_s

    assert steps[-1].t_s <= exit_bound_s(recipe)


@pytest.mark.parametrize("ramp_down", [False, True])
def test_a_dead_robot_fails_every_step_by_its_deadline_and_the_sequence_ends_within_its_bound(recipe, ramp_down):
    from fswmpc.runtime.exit import ACK_TIMEOUT_S, exit_bound_s, retract_deadline_s, spindle_stop_deadline_s

    steps, io = _exit(recipe, ramp_down=ramp_down, dead=True)
    assert [s.ok for s in steps] == [True, not ramp_down, False, False], steps
    retract, stop = _step(steps, "retract"), _step(steps, "stop_spindle")
    begun = steps[1].t_s  # the retract's request went out when the hold or ramp-down step ended
    z0, rpm0 = steps[0].z_applied_mm, steps[0].rpm_applied
    assert retract.t_s - begun == pytest.approx(retract_deadline_s(recipe, z0))
    assert stop.t_s - retract.t_s == pytest.approx(spindle_stop_deadline_s(recipe, rpm0))
    assert steps[-1].t_s - steps[0].t_s <= exit_bound_s(recipe)
    # every request's acknowledgement wait fits in its step's deadline
    assert all(t <= ACK_TIMEOUT_S for _, t in io.timeouts)


def test_the_paper_recipes_exit_bound(recipe):
    from fswmpc.runtime.exit import exit_bound_s

    # 1 s ramp-down request + (18 mm / 5 mm/s + 2 s) + (2900 rpm / 1000 rpm/s + 2 s) + 3 x 0.1 s
    assert exit_bound_s(recipe) == pytest.approx(11.8)


def test_a_weld_whose_retract_never_got_through_ends_with_a_failed_exit(recipe):
    """Through the weld loop: the end row says the exit failed, within the bound."""
    from fswmpc.runtime.exit import exit_bound_s

    slow = _unchecked(recipe, retract_rate_mm_s=0.004)
    clock = VirtualClock()
    sc = SCENARIOS["fig25"]
    io = FramedIO(SimulatedCell(slow, sc), clock, own_stop_s=299.0)
    from fswmpc.controllers import make_controller

    res = run_weld(slow, make_controller("integral", slow), io, plan_for(sc, slow), 2.0, clock=clock)
    assert res.status == "completed" and not res.exit_ok
    assert not _step(res.exit_steps, "retract").ok
    assert res.exit_steps[-1].t_s - res.exit_steps[0].t_s <= exit_bound_s(slow)


# ----------------------------------------------------------------------------- any accepted recipe


def _grid(meta, lo, hi):
    """Values on the field's step grid within [lo, hi]."""
    step = meta["step"]
    return st.integers(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)).map(lambda k: round(k * step, 10))


def _meta(cls, name):
    return next(f.metadata for f in dataclasses.fields(cls) if f.name == name)


@st.composite
def exit_settings(draw):
    """[supervisor] exit values and [limits] ends anywhere the recipe accepts them (the tool's
    11.5 mm at the start of fig25 stays inside the limits)."""
    z_max = draw(st.floats(11.5, 60.0).map(lambda v: round(v, 3)))
    z_clear = draw(_grid(_meta(SupervisorParams, "z_clear_mm"), -40.0, 6.999))
    rpm_max = draw(st.floats(2100.0, 30000.0).map(lambda v: round(v, 1)))
    slowest_retract = max(0.5, (z_max - z_clear) / 30.0)
    slowest_stop = max(100.0, rpm_max / 30.0)
    return {
        "limits": {"z_max_mm": z_max, "rpm_max": rpm_max},
        "supervisor": {
            "z_clear_mm": z_clear,
            "retract_rate_mm_s": draw(_grid(_meta(SupervisorParams, "retract_rate_mm_s"), slowest_retract, 50.0)),
            "spindle_stop_rate_rpm_s": draw(
                _grid(_meta(SupervisorParams, "spindle_stop_rate_rpm_s"), slowest_stop, 20000.0)
            ),
            "exit_margin_s": draw(st.floats(0.21, 10.0)),  # 2 robot ticks + the link latency
        },
        "ramp_down": draw(st.booleans()),
        "dead": draw(st.booleans()),
    }


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=exit_settings())
def test_no_exit_sequence_lasts_longer_than_its_bound_for_any_accepted_recipe(recipe_data, case):
    from fswmpc.runtime.exit import exit_bound_s

    data = copy.deepcopy(recipe_data)
    data["limits"].update(case["limits"])
    data["supervisor"].update(case["supervisor"])
    r = recipe_from_dict(data, "drawn.toml")
    steps, io = _exit(r, ramp_down=case["ramp_down"], dead=case["dead"])
    assert all(s.ok for s in steps) != case["dead"], steps  # a healthy robot confirms every step in time
    assert steps[-1].t_s - steps[0].t_s <= exit_bound_s(r) <= 81.3 + 1e-9


@pytest.mark.parametrize(
    ("cls", "name"),
    [
        (SupervisorParams, "z_clear_mm"),
        (SupervisorParams, "retract_rate_mm_s"),
        (SupervisorParams, "spindle_stop_rate_rpm_s"),
        (Limits, "rpm_min"),
        (Limits, "rpm_rate"),
    ],
)
@settings(max_examples=200, deadline=None)
@given(u=st.floats(0.0, 1.0))
def test_every_value_the_recipe_accepts_goes_out_in_its_frame_exactly(cls, name, u):
    """What the exit sends (z_clear_mm, the rates, the ramp-down's rpm_min and rpm_rate) is
    carried by RET and SPN without rounding; what they cannot carry the recipe refuses."""
    meta = _meta(cls, name)
    lo = meta["ge"] if meta.get("ge") is not None else meta["gt"] + meta["step"]
    hi = meta["le"]
    value = round(round((lo + u * (hi - lo)) / meta["step"]) * meta["step"], 10)
    value = min(max(value, lo), hi)
    check_bounds(value, meta, "x.toml", name)  # accepted
    if name == "z_clear_mm":
        sent = parse_host_frame(encode_retract(1, value, 5.0)).z_mm
    elif name == "retract_rate_mm_s":
        sent = parse_host_frame(encode_retract(1, 0.0, value)).rate_mm_s
    elif name == "rpm_min":
        sent = parse_host_frame(encode_spindle(1, value, 1000.0)).rpm
    else:
        sent = parse_host_frame(encode_spindle(1, 0.0, value)).rate_rpm_s
    assert sent == pytest.approx(value, rel=0, abs=1e-9)


# ----------------------------------------------------------------------------- recipe check


def _check(tmp_path, capsys, recipe_data, **sections):
    data = copy.deepcopy(recipe_data)
    for section, table in sections.items():
        data.setdefault(section, {}).update(table)
    path = tmp_path / "exit.toml"
    path.write_text(tomli_w.dumps(data))
    code = main(["recipe", "check", str(path)])
    out, err = capsys.readouterr()
    return code, out + err


@pytest.mark.parametrize(
    ("sections", "words"),
    [
        (
            {"supervisor": {"retract_rate_mm_s": 0.004}},
            ["[supervisor] retract_rate_mm_s", "0.004 is out of range", "allowed: >= 0.5 and <= 50 mm/s"],
        ),
        (
            {"supervisor": {"spindle_stop_rate_rpm_s": 0.01}},
            ["[supervisor] spindle_stop_rate_rpm_s", "allowed: >= 100 and <= 20000 rpm/s"],
        ),
        ({"supervisor": {"retract_rate_mm_s": 5.005}}, ["[supervisor] retract_rate_mm_s", "in steps of 0.01"]),
        ({"supervisor": {"spindle_stop_rate_rpm_s": 999.95}}, ["spindle_stop_rate_rpm_s", "in steps of 0.1"]),
        ({"supervisor": {"z_clear_mm": 0.0005}}, ["[supervisor] z_clear_mm", "in steps of 0.001"]),
        ({"limits": {"rpm_rate": 0.04}}, ["[limits] rpm_rate", "in steps of 0.1"]),
        (
            {"supervisor": {"retract_rate_mm_s": 0.5}},  # 18 mm at 0.5 mm/s: 36 s
            ["[supervisor] retract_rate_mm_s", "takes 36 s", "longer than 30 s", "allowed: 0.6 <="],
        ),
        (
            {"supervisor": {"spindle_stop_rate_rpm_s": 0.09}},
            ["[supervisor] spindle_stop_rate_rpm_s", ">= 100"],
        ),
        (
            {"limits": {"rpm_max": 29000.0}, "supervisor": {"spindle_stop_rate_rpm_s": 900.0}},
            ["[supervisor] spindle_stop_rate_rpm_s", "longer than 30 s", "allowed: 966.7 <="],
        ),
        ({"supervisor": {"exit_margin_s": 1e9}}, ["[supervisor] exit_margin_s", "<= 10 s"]),
        ({"supervisor": {"exit_margin_s": 0.15}}, ["[supervisor] exit_margin_s", "2 robot update ticks", "0.21 <="]),
    ],
)
def test_recipe_check_refuses_an_exit_that_cannot_end_in_bounded_time(tmp_path, capsys, recipe_data, sections, words):
    code, text = _check(tmp_path, capsys, recipe_data, **sections)
    assert code == 2, text
    lines = text.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in text, text
    for w in words:
        assert w in text, text


def test_recipe_check_accepts_the_slowest_exit_the_bounds_allow(tmp_path, capsys, recipe_data):
    from fswmpc.recipe import load_recipe
    from fswmpc.runtime.exit import exit_bound_s

    changes = {"retract_rate_mm_s": 0.6, "spindle_stop_rate_rpm_s": 100.0, "exit_margin_s": 10.0}
    code, text = _check(tmp_path, capsys, recipe_data, supervisor=changes)
    assert code == 0, text
    r = load_recipe(tmp_path / "exit.toml")
    assert exit_bound_s(r) == pytest.approx(1.0 + (30.0 + 10.0) + (29.0 + 10.0) + 0.3)
