"""The live weld loop: prepare, arm, then once per control period measure, supervise, step, send, log.

The cell I/O and the clock are injected, so the same loop welds on the real
cell (drivers + wall clock), against the virtual cell, or in virtual time on
the simulated cell in tests. Every way out -- the weld's end, an abort, the
operator's stop, an exception anywhere, the watchdog -- goes through the one
:class:`~fswmpc.runtime.exit.ExitSequence`, and the log's last row says how
the weld ended. The watchdog's thread and the loop's period exclude each other
(both hold the exit sequence's lock where it matters, never across a call that
may stall): once the watchdog has taken over, the loop decides, sends and logs
nothing more, and the weld ends by the watchdog's rule; a period whose command
went out before is logged before the exit's rows.

Timing (safety rule C03): periods are scheduled on the clock at ``t0 + k Ts``;
after a period that ends late, the periods missed are skipped and the loop
resumes at the next instant of the grid: never caught up in a burst, never
two commands closer than a period. Times in the log and in the supervisor
are the clock's (monotonic), and every command is rate-limited against the
wall time since the previous command.
"""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
from dataclasses import dataclass, field

from fswmpc.controllers import Controller, Plan
from fswmpc.measurement import CellStatus, Measurement
from fswmpc.realtime import FrozenHeap
from fswmpc.recipe import Recipe
from fswmpc.runtime.cellio import (
    CellIO,
    CellNotReady,
    Clock,
    SimulatedIO,
    StopRequest,
    VirtualClock,
    WallClock,
)
from fswmpc.runtime.control import ControllerFailed, ControlLoop, Shadow
from fswmpc.runtime.exit import ExitSequence, ExitStep
from fswmpc.runtime.log import LogWriteError, WeldLogWriter
from fswmpc.runtime.safety import reason as rule_reason
from fswmpc.runtime.supervisor import Supervisor, Verdict
from fswmpc.runtime.watchdog import LoopWatchdog
from fswmpc.scenarios import Scenario
from fswmpc.trace import Trace

__all__ = [
    "CellIO",
    "Clock",
    "SimulatedIO",
    "StopRequest",
    "VirtualClock",
    "WallClock",
    "WeldResult",
    "run_weld",
]

#: The exit status of a weld (``fswmpc weld``'s, and the manifest's ``exit_code``) by how it ended ...
EXIT_STATUS = {"completed": 0, "aborted": 1, "interrupted": 130}
#: ... unless its exit sequence failed (a step not confirmed: the cell may not be in a safe state),
#: which overrides every other ending. 2 is the command line's code for bad input (no weld).
EXIT_SEQUENCE_FAILED = 4
_CONTINUE = Verdict("continue")


@dataclass(frozen=True)
class WeldResult:
    status: str  # completed | aborted | interrupted
    reason: str
    ticks: int  # control periods run
    hold_ticks: int
    degraded_ticks: int
    overruns: int  # periods that started late
    skipped: int  # periods skipped after a late one
    max_tick_ms: float
    rows: list[dict] = field(repr=False, default_factory=list)  # the control periods, as logged
    exit_steps: tuple[ExitStep, ...] = ()
    events: tuple[tuple[float, str, str], ...] = ()  # supervisor state changes (t, state, why)
    error: str = ""  # traceback of an unexpected exception (the weld was stopped safely)
    clock_t0: float = math.nan  # the clock's reading at loop time 0 (the first period)
    observed: tuple[tuple[float, str, str], ...] = ()  # supervise="observe": (t, action, why) it would have
    log_error: str = ""  # the first failure to write the log (rows after it may be missing from the file)

    @property
    def exit_ok(self) -> bool:
        return bool(self.exit_steps) and all(s.ok for s in self.exit_steps)

    @property
    def exit_code(self) -> int:
        """0 completed, 1 aborted, 130 interrupted; 4 (:data:`EXIT_SEQUENCE_FAILED`) whenever a step of
        the exit sequence failed, however the weld ended."""
        if self.exit_steps and not self.exit_ok:
            return EXIT_SEQUENCE_FAILED
        return EXIT_STATUS[self.status]

    def trace(self, scenario: Scenario | None = None, recipe: Recipe | None = None) -> Trace:
        """This weld's :class:`~fswmpc.trace.Trace` (the one record the metrics, plots and reports read)."""
        return Trace.from_rows(self.rows, scenario, recipe)

    def metrics(self, scenario: Scenario, recipe: Recipe):
        """The simulator's metrics (:mod:`fswmpc.metrics`) of this weld's trace; None if it ended
        before the scenario's settling window was over (nothing to measure)."""
        return self.trace(scenario, recipe).metrics()


class _Recorder:
    """Rows for the log and the result; exit steps and the end row too.

    A period's row is built (:meth:`row`), then written (:meth:`commit`). A failed write of a period
    row is raised (the loop stops the weld, rule S04); one of an exit step or of the end row is only
    noted (:attr:`log_error`, the first failure), so the exit sequence goes on and the rows that can
    still be written are.
    """

    def __init__(self, log: WeldLogWriter | None, plan: Plan, extras, on_period=None):
        self.on_period = on_period
        self.log = log
        self.plan = plan
        self.extras = extras
        self.rows: list[dict] = []
        self.log_error = ""

    def _write(self, row: dict, sync: bool = True) -> None:
        if self.log is None:
            return
        try:
            self.log.write(row, sync=sync)
        except Exception as exc:
            self.log_error = self.log_error or _log_failure(exc)
            raise

    def _write_quietly(self, row: dict) -> None:
        try:
            self._write(row)
        except Exception:
            pass  # noted in log_error; the weld's end is still in the result and the manifest

    def sync(self) -> None:
        """The log's periodic sync to disk (called outside every lock)."""
        if self.log is not None:
            try:
                self.log.sync_due()
            except Exception as exc:
                self.log_error = self.log_error or _log_failure(exc)
                raise

    def row(self, t, t_cmd, meas: Measurement, st: CellStatus, rpm, z, status, action, event, state, **kw) -> dict:
        row = {
            "t_s": t,
            "rpm_cmd": rpm,
            "z_cmd_mm": z,
            "T_probe_degC": meas.T_probe_degC,
            "T_shoulder_degC": meas.T_shoulder_degC,
            "F_N": meas.F_N,
            "T_ref_degC": float(self.plan.T_ref.value(t)),
            "F_ref_N": float(self.plan.F_ref.value(t)),
            "rpm_applied": meas.rpm_applied,
            "z_applied_mm": meas.z_applied_mm,
            "T_degC": self.plan.temperature(meas),
            "t_cmd_s": t_cmd,
            "t_unix_s": time.time(),
            "ack_ms": st.ack_ms,
            "torque_Nm": st.torque_Nm,
            "drive_rpm": st.drive_speed_rpm,
            "phase": st.phase,
            "position_mm": st.position_mm,
            "tc_ok": meas.tc_ok,
            "force_ok": meas.force_ok,
            "state": state,
            "status": status,
            "action": action,
            "event": event,
            "step_ms": math.nan,
            "solve_ms": math.nan,
            "guard_acted": 0.0,
            "fallback": 0.0,
        }
        row.update(kw)
        if self.extras is not None:
            for k, v in self.extras().items():
                row.setdefault(k, v)
        return row

    def commit(self, row: dict) -> None:
        """A period's row into the result and the log (synced later, by :meth:`sync`)."""
        self.rows.append(row)
        self._write(row, sync=False)
        if self.on_period is not None:
            self.on_period(row)

    def exit_step(self, step: ExitStep) -> None:
        self._write_quietly(
            {
                "t_s": step.t_s,
                "t_unix_s": time.time(),
                "rpm_applied": step.rpm_applied,
                "z_applied_mm": step.z_applied_mm,
                "state": "exiting",
                "status": "ok" if step.ok else "failed",
                "action": "exit",
                "event": f"{step.name}: {step.detail}",
            }
        )

    def end(self, t: float, status: str, why: str, state: str, exit_ok: bool) -> None:
        event = status + (f": {why}" if why else "")
        self._write_quietly(
            {
                "t_s": t,
                "t_unix_s": time.time(),
                "state": state,
                "status": "exit ok" if exit_ok else "exit failed",
                "action": "end",
                "event": event,
            }
        )


#: A period whose loop woke up later than this is attributed "host late" in the log's ``cause`` [ms].
HOST_LATE_MS = 10.0


def attribute(verdict: Verdict, meas: Measurement, late_ms: float) -> str:
    """Why a period was not a plain one, for the log's ``cause`` column: ``host late N ms`` (the loop's
    own wake-up lateness), then what the drivers said of an unusable sensor (``force stale: newest
    sample 84 ms old``, ``force silent: ...``, ``probe open``), then, for a held, degraded or aborted
    period, the rules that decided it (out of range, lost acknowledgements, ...). Empty for a period
    on time with nothing to say."""
    parts = []
    if late_ms > HOST_LATE_MS:
        parts.append(f"host late {late_ms:.0f} ms")
    for why in (meas.tc_why, meas.force_why):
        if why and not (meas.tc_ok if why is meas.tc_why else meas.force_ok):
            parts.append(why)
    if verdict.action != "continue":
        parts.append(verdict.text)
    return "; ".join(p.replace("\n", " ") for p in parts)


def _log_failure(exc: BaseException) -> str:
    return str(exc) if isinstance(exc, LogWriteError) else f"weld log: {type(exc).__name__}: {exc}"


def run_weld(
    recipe: Recipe,
    controller: Controller,
    io: CellIO,
    plan: Plan,
    duration_s: float,
    *,
    clock: Clock | None = None,
    log: WeldLogWriter | None = None,
    supervisor: Supervisor | None = None,
    stop: StopRequest | None = None,
    watchdog: bool | None = None,
    shadow: Controller | None = None,
    switch_to: Controller | None = None,
    switch_at_s: float | None = None,
    on_period=None,
    supervise: str = "enforce",
) -> WeldResult:
    """Weld for ``duration_s`` of traverse, or until the supervisor, the operator or an error stops it.

    ``watchdog`` (default: on with the wall clock) starts the loop watchdog thread. ``shadow``
    sees every measurement and its commands are logged, never sent. ``switch_to`` takes over
    from the active controller at loop time ``switch_at_s`` (bumpless; during a hold, at the
    resume); if it is the shadow's kind, the shadow ends there. ``on_period(row)`` is called with
    every logged period (e.g. the operator's live view; it must only store the row).
    ``supervise="observe"`` (the simulator's way) records what the supervisor would have done
    (``WeldResult.observed``) but never holds, degrades or stops the run, and the controller
    has no step budget nor, inside it, a solver time budget (``Controller.wall_time_limits``), so a
    simulation is the same on any machine.
    """
    if supervise not in ("enforce", "observe"):
        raise ValueError(f"supervise must be 'enforce' or 'observe', not {supervise!r}")
    observing = supervise == "observe"
    clock = clock or WallClock()
    wall = bool(getattr(clock, "wall", False))  # a real weld's time: watchdog and collector freeze
    if watchdog is None:
        watchdog = wall
    sup = supervisor or Supervisor(recipe)
    stop = stop or StopRequest()
    p = recipe.supervisor
    Ts = recipe.control_period_s
    budget = None if observing else p.step_budget_s
    for c in (controller, shadow, switch_to):
        if c is not None and observing:
            c.wall_time_limits = False  # nor does the controller's own solver budget (machine-independent)
    loop = ControlLoop(controller, recipe, step_budget_s=budget, overrun_max=p.overrun_max)
    shadow_ = Shadow(shadow, p.step_budget_s, p.overrun_max) if shadow is not None else None
    if (switch_to is None) != (switch_at_s is None):
        raise ValueError("switch_to and switch_at_s go together")
    rec = _Recorder(log, plan, getattr(io, "extras", None), on_period)
    t0 = clock.now()  # re-set once the cell is prepared: loop time 0 is the first period

    def now() -> float:
        return clock.now() - t0

    exit_seq = ExitSequence(recipe, io, clock, t0, on_step=rec.exit_step)
    status, why, ramp_down = "aborted", "", False
    observed = []
    error = ""
    holds = degraded = overruns = skipped = 0
    max_ms = 0.0
    wd: LoopWatchdog | None = None
    watchdog_why: list[str] = []  # the watchdog's reason, once it has taken the weld over
    sent: list[dict] = []  # the row of a period whose command went out and that is not logged yet

    # a wall-clock weld keeps the collector off what is set up: no pause longer than the streams'
    # staleness limits (fswmpc.realtime); virtual time needs no such thing
    frozen = FrozenHeap() if wall else None

    def exiting() -> bool:
        """The exit sequence has started or the watchdog has taken over (call under exit_seq.lock)."""
        return exit_seq.started or bool(watchdog_why)

    def on_watchdog(silent: float) -> None:
        # Atomic against the loop's period (its decision and its send-and-log both hold the exit
        # sequence's lock): a period is either wholly before the exit, row logged, or has no row.
        text = rule_reason("S05", f"control loop stalled: no period completed for {silent:.2f} s")
        with exit_seq.lock:
            if exiting():  # the loop's own way out came first: its exit sequence runs
                return
            watchdog_why.append(text)
            if sent:  # its command went out before the exit: logged before the exit's rows
                try:
                    rec.commit(sent.pop())
                except Exception:  # noted in the log's error: nothing stops the safe stop
                    pass
            sup.begin_exit(now(), text)
        exit_seq.run(text)

    try:
        io.prepare(stop, clock)
        t0 = exit_seq.t0 = clock.now()
        t = now()
        meas, st = io.measure(t), io.status()
        verdict = sup.arm(t, meas, st)
        observed: list[tuple[float, str, str]] = []
        sup_live = verdict.action == "continue"
        last_seen: tuple = ("continue", ())
        if not sup_live:
            if not observing:
                raise CellNotReady(verdict.text)
            observed.append((t, "abort", verdict.text))
        loop.start(t, meas, plan)
        if watchdog:
            wd = LoopWatchdog(p.watchdog_s, on_watchdog).start()
        k_next = 0  # periods on the grid t0 + k Ts (exact multiples: no drift of the set-point times)
        next_t = t0
        last_cmd: float | None = None
        holding = False
        first = first_shadow = True
        while True:
            clock.sleep_until(next_t)
            late_ms = max(clock.now() - next_t, 0.0) * 1e3  # the host's scheduling delay of this period
            if stop.requested:
                status, why = "interrupted", rule_reason("S02", stop.reason)
                break
            with exit_seq.lock:
                if exiting():
                    break
            t = now()
            if t >= duration_s - 1e-9:
                status, why = "completed", rule_reason("S03", f"weld of {duration_s:g} s completed")
                break
            w0 = time.perf_counter()
            meas, st = io.measure(t), io.status()
            if math.isfinite(st.position_mm):  # the robot's report: where the feedforward is read
                meas = dataclasses.replace(meas, position_mm=st.position_mm)
            with exit_seq.lock:  # the supervisor decides only while the watchdog has not taken over
                if exiting():
                    break
                if observing:
                    if sup_live:
                        seen = sup.check(t, meas, st, loop.rpm_sent, loop.z_sent, loop.degraded)
                        key = (seen.action, seen.codes)
                        if key != last_seen and seen.action != "continue":  # each change of decision, once
                            observed.append((t, seen.action, seen.text))
                        last_seen = key
                        sup_live = seen.action != "abort"
                    verdict = _CONTINUE
                else:
                    verdict = sup.check(t, meas, st, loop.rpm_sent, loop.z_sent, loop.degraded)
                event = "start" if first else ""
                if verdict.action == "abort":
                    status, why, ramp_down = "aborted", verdict.text, verdict.ramp_down
                    rpm, z = loop.rpm_sent, loop.z_sent
                    try:
                        rec.commit(
                            rec.row(
                                t,
                                now(),
                                meas,
                                st,
                                rpm,
                                z,
                                "abort",
                                "abort",
                                why,
                                sup.state,
                                late_ms=late_ms,
                                cause=attribute(verdict, meas, late_ms),
                            )
                        )
                    except Exception:  # noted in the log's error; the abort's own reason stands
                        pass
                    break
            extra: dict[str, float] = {}
            if verdict.action == "hold":
                holds += 1
                if not holding:
                    event = verdict.text
                holding = True
                rpm, z, step_status = loop.rpm_sent, loop.z_sent, "hold"
                t_cmd = now()
            else:
                if holding:  # bumpless from what was sent last
                    loop.resume(t, meas)
                    event = "resume"
                    holding = False
                if verdict.action == "degrade":
                    degraded += 1
                    event = event or verdict.text
                if switch_to is not None and t >= switch_at_s - 1e-9:
                    event = loop.hand_over(switch_to, t, meas)
                    if shadow_ is not None and shadow_.name == switch_to.name:
                        shadow_ = None
                        event += f"; the shadow {switch_to.name} ends"
                    switch_to = None
                t_cmd = now()
                tick = loop.tick(t, meas, dt_s=None if last_cmd is None else t_cmd - last_cmd, rpm_cap=verdict.rpm_cap)
                rpm, z, step_status = tick.rpm_cmd, tick.z_cmd_mm, tick.result.status
                if tick.degraded and step_status != "fallback" and tick.degraded not in verdict.text:
                    event = event or tick.degraded
                extra = {
                    "rpm_ctrl": tick.result.rpm_cmd,
                    "z_ctrl_mm": tick.result.z_cmd_mm,
                    "terms": tick.result.terms,
                    "step_ms": tick.step_ms,
                    "solve_ms": math.nan if tick.result.solve_ms is None else tick.result.solve_ms,
                    "guard_acted": float(tick.guard_acted),
                    "fallback": float(step_status == "fallback" or bool(tick.degraded)),
                    "rpm_ff": tick.result.terms.get("rpm_ff", math.nan),
                    "z_ff_mm": tick.result.terms.get("z_ff_mm", math.nan),
                }
            extra["controller"] = loop.controller.name
            extra["late_ms"] = late_ms
            extra["cause"] = attribute(verdict, meas, late_ms)
            row = rec.row(t, t_cmd, meas, st, rpm, z, step_status, verdict.action, event, sup.state, **extra)
            with exit_seq.lock:  # nothing is sent once the exit has started, and what is sent is logged
                if exiting():
                    break
                io.send(t, rpm, z)
                sent.append(row)
            last_cmd = t_cmd
            first = False
            max_ms = max(max_ms, (time.perf_counter() - w0) * 1e3)
            shadowed: dict = {}
            if shadow_ is not None:  # after the command went out: the shadow never delays it
                if first_shadow:  # started on the first logged period, so a replay of the log matches
                    shadow_.start(t, meas, plan)
                    first_shadow = False
                was_on = not shadow_.off
                shadowed["rpm_shadow"], shadowed["z_shadow_mm"], shadowed["shadow_status"] = shadow_.step(
                    t, meas, (rpm, z)
                )
                if was_on and shadow_.off:
                    shadowed["event"] = f"{event}; {shadow_.off}" if event else shadow_.off
            with exit_seq.lock:
                if not sent:  # the watchdog took over meanwhile and logged the row as it was
                    break
                row.update(shadowed)
                rec.commit(sent.pop())
            rec.sync()
            if wd is not None:
                wd.beat()
            k_next += 1
            next_t = t0 + k_next * Ts
            late = clock.now() - next_t
            if late > 0:  # C03: skip the periods missed, resume on the grid (never closer than Ts)
                overruns += 1
                missed = int(late // Ts) + 1
                skipped += missed
                k_next += missed
                next_t = t0 + k_next * Ts
    except CellNotReady as exc:
        if stop.requested:
            status, why = "interrupted", rule_reason("S02", f"{stop.reason} before the loops closed")
        else:
            status, why = "aborted", str(exc) if str(exc).startswith("S01") else rule_reason("S01", str(exc))
    except ControllerFailed as exc:
        status, why = "aborted", rule_reason("C01", str(exc))
    except LogWriteError as exc:  # e.g. the disk is full: a weld that cannot be logged is stopped
        status, why = "aborted", rule_reason("S04", str(exc))
    except KeyboardInterrupt:
        status, why = "interrupted", rule_reason("S02", "interrupted (KeyboardInterrupt)")
    except BaseException as exc:  # S04: whatever it is, the cell is stopped safely first
        status, why = "aborted", rule_reason("S04", f"{type(exc).__name__}: {exc}")
        error = traceback.format_exc()
    finally:
        try:
            if wd is not None:
                wd.stop()
            with exit_seq.lock:
                if watchdog_why:  # the watchdog ran the exit sequence: the weld ended by its rule
                    status, why, ramp_down = "aborted", watchdog_why[0], False
            if sup.state != "exiting":
                sup.begin_exit(now(), why)
            steps = exit_seq.run(why, ramp_down)
            sup.end_exit(now(), fault=why if status == "aborted" else "")
            rec.end(now(), status, why, sup.state, exit_seq.ok)
            if log is not None:
                try:
                    log.close()
                except Exception as exc:
                    rec.log_error = rec.log_error or _log_failure(exc)
        finally:
            if frozen is not None:
                frozen.release()
    return WeldResult(
        status,
        why,
        len(rec.rows),
        holds,
        degraded,
        overruns,
        skipped,
        max_ms,
        rec.rows,
        tuple(steps),
        tuple(sup.events),
        error,
        t0,
        tuple(observed),
        rec.log_error,
    )
