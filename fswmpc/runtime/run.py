"""The weld's run: prepare, arm, then once per control period measure, supervise, step, send, log.

The cell I/O and the clock are injected, so the same run welds on the real
cell (drivers + wall clock), against the virtual cell, or in virtual time on
the simulated cell (the simulator, :func:`fswmpc.loop.simulate`, with the
supervisor observing: :class:`~fswmpc.runtime.observe.ObservingSupervisor`).
Every way out -- the weld's end, an abort, the operator's stop, an exception
anywhere, the watchdog -- goes through the one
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

from fswmpc.cellio import CellIO, CellNotReady, Clock, StopRequest, WallClock
from fswmpc.controllers import Controller, Plan
from fswmpc.measurement import CellStatus, Measurement
from fswmpc.realtime import FrozenHeap
from fswmpc.recipe import Recipe
from fswmpc.runtime.control import ControlLoop, Shadow
from fswmpc.runtime.exit import ExitSequence
from fswmpc.runtime.log import WeldLogWriter
from fswmpc.runtime.observe import ObservingSupervisor
from fswmpc.runtime.recorder import HOST_LATE_MS, Recorder, attribute, log_failure
from fswmpc.runtime.result import EXIT_SEQUENCE_FAILED, EXIT_STATUS, WeldResult, ending
from fswmpc.runtime.safety import reason as rule_reason
from fswmpc.runtime.supervisor import Supervisor, Verdict
from fswmpc.runtime.watchdog import LoopWatchdog

__all__ = [
    "EXIT_SEQUENCE_FAILED",
    "EXIT_STATUS",
    "HOST_LATE_MS",
    "WeldResult",
    "WeldRun",
    "attribute",
    "period_count",
    "run_weld",
]


def period_count(duration_s: float, Ts: float) -> int:
    """Control periods of a run of ``duration_s``: at k Ts while k Ts < duration (the loop's grid)."""
    n = 0
    while n * Ts < duration_s - 1e-9:
        n += 1
    return n


class _Ended(Exception):
    """The loop's own end (the weld's duration, the operator, an abort, the watchdog): the status
    and reason are set; the exit sequence follows."""


class WeldRun:
    """One weld, phase by phase: :meth:`arm`, then :meth:`period` until the run ends, then
    :meth:`exit` (always), and the :meth:`result`. :meth:`run` does all of it.

    ``watchdog`` (default: on with the wall clock) starts the loop watchdog thread. ``shadow``
    sees every measurement and its commands are logged, never sent. ``switch_to`` takes over
    from the active controller at loop time ``switch_at_s`` (bumpless; during a hold, at the
    resume); if it is the shadow's kind, the shadow ends there. ``on_period(row)`` is called with
    every logged period (e.g. the operator's live view; it must only store the row).
    ``supervise="observe"`` (the simulator's way) records what the supervisor would have done
    (``WeldResult.observed``) but never holds, degrades or stops the run, and the controller
    has no step budget nor, inside it, a solver time budget (``Controller.wall_time_limits``), so a
    simulation is the same on any machine. The state a period leaves for the next (the grid, the
    last command's time, a hold) and the counters of the result live on the instance.
    """

    def __init__(
        self,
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
    ):
        if supervise not in ("enforce", "observe"):
            raise ValueError(f"supervise must be 'enforce' or 'observe', not {supervise!r}")
        if (switch_to is None) != (switch_at_s is None):
            raise ValueError("switch_to and switch_at_s go together")
        observing = supervise == "observe"
        self.recipe, self.io, self.plan, self.duration_s, self.log = recipe, io, plan, duration_s, log
        self.clock = clock or WallClock()
        self.wall = bool(getattr(self.clock, "wall", False))  # a real weld's time: watchdog and collector freeze
        self.watchdog = self.wall if watchdog is None else watchdog
        sup = supervisor or Supervisor(recipe)
        self.sup: Supervisor | ObservingSupervisor = ObservingSupervisor(sup) if observing else sup
        self.stop = stop or StopRequest()
        p = recipe.supervisor
        self.Ts = recipe.control_period_s
        self.n_periods = period_count(duration_s, self.Ts)  # the grid's instants before the weld's end
        if observing:  # nor does the controller's own solver budget bind (machine-independent)
            for c in (controller, shadow, switch_to):
                if c is not None:
                    c.wall_time_limits = False
        budget = None if observing else p.step_budget_s
        self.loop = ControlLoop(controller, recipe, step_budget_s=budget, overrun_max=p.overrun_max)
        self.shadow = Shadow(shadow, p.step_budget_s, p.overrun_max) if shadow is not None else None
        self.switch_to, self.switch_at_s = switch_to, switch_at_s
        self.rec = Recorder(log, plan, getattr(io, "extras", None), on_period)
        self.t0 = self.clock.now()  # re-set once the cell is prepared: loop time 0 is the first period
        self.exit_seq = ExitSequence(recipe, io, self.clock, self.t0, on_step=self.rec.exit_step)
        self.status, self.why, self.ramp_down, self.error = "aborted", "", False, ""
        self.steps: tuple = ()
        self.holds = self.degraded = self.overruns = self.skipped = 0
        self.max_ms = 0.0
        self.wd: LoopWatchdog | None = None
        self.watchdog_why: list[str] = []  # the watchdog's reason, once it has taken the weld over
        self.sent: list[dict] = []  # the row of a period whose command went out and that is not logged yet
        self.k_next = 0  # periods on the grid t0 + k Ts (exact multiples: no drift of the set-point times)
        self.next_t = self.t0
        self.last_cmd: float | None = None
        self.holding = False
        self.first = True

    # ------------------------------------------------------------------ the run
    def run(self) -> WeldResult:
        """Arm, weld period by period, and always end through the exit sequence."""
        # a wall-clock weld keeps the collector off what is set up: no pause longer than the streams'
        # staleness limits (fswmpc.realtime); virtual time needs no such thing
        frozen = FrozenHeap() if self.wall else None
        try:
            try:
                self.arm()
                while True:
                    self.period()
            except _Ended:
                pass
            except BaseException as exc:
                self.status, self.why, self.error = ending(exc, self.stop)
            finally:
                self.exit()
        finally:
            if frozen is not None:
                frozen.release()
        return self.result()

    def now(self) -> float:
        """Loop time [s]: 0 at the first period."""
        return self.clock.now() - self.t0

    def _end(self, status: str, why: str, ramp_down: bool = False) -> None:
        self.status, self.why, self.ramp_down = status, why, ramp_down
        raise _Ended

    def _exiting(self) -> bool:
        """The exit sequence has started or the watchdog has taken over (call under exit_seq.lock)."""
        return self.exit_seq.started or bool(self.watchdog_why)

    def _leave_if_exiting(self) -> None:
        with self.exit_seq.lock:
            if self._exiting():
                raise _Ended

    # ------------------------------------------------------------------ arm
    def arm(self) -> None:
        """Prepare the cell, start the clock at the first period, arm the supervisor (or raise
        :class:`CellNotReady`), start the controller and the watchdog."""
        self.io.prepare(self.stop, self.clock)
        self.t0 = self.exit_seq.t0 = self.next_t = self.clock.now()
        t = self.now()
        meas, st = self.io.measure(t), self.io.status()
        verdict = self.sup.arm(t, meas, st)
        if verdict.action != "continue":
            raise CellNotReady(verdict.text)
        self.loop.start(t, meas, self.plan)
        if self.watchdog:
            self.wd = LoopWatchdog(self.recipe.supervisor.watchdog_s, self._on_watchdog).start()

    def _on_watchdog(self, silent: float) -> None:
        # Atomic against the loop's period (its decision and its send-and-log both hold the exit
        # sequence's lock): a period is either wholly before the exit, row logged, or has no row.
        text = rule_reason("S05", f"control loop stalled: no period completed for {silent:.2f} s")
        with self.exit_seq.lock:
            if self._exiting():  # the loop's own way out came first: its exit sequence runs
                return
            self.watchdog_why.append(text)
            if self.sent:  # its command went out before the exit: logged before the exit's rows
                try:
                    self.rec.commit(self.sent.pop())
                except Exception:  # noted in the log's error: nothing stops the safe stop
                    pass
            self.sup.begin_exit(self.now(), text)
        self.exit_seq.run(text)

    # ------------------------------------------------------------------ one period
    def period(self) -> None:
        """One control period on the grid, or the end of the run (:class:`_Ended`)."""
        clock = self.clock
        clock.sleep_until(self.next_t)
        late_ms = max(clock.now() - self.next_t, 0.0) * 1e3  # the host's scheduling delay of this period
        if self.stop.requested:
            self._end("interrupted", rule_reason("S02", self.stop.reason))
        self._leave_if_exiting()
        t = self.now()
        if t >= self.duration_s - 1e-9:
            self._end("completed", rule_reason("S03", f"weld of {self.duration_s:g} s completed"))
        w0 = time.perf_counter()
        meas, st = self.io.measure(t), self.io.status()
        if math.isfinite(st.position_mm):  # the robot's report: where the feedforward is read
            meas = dataclasses.replace(meas, position_mm=st.position_mm)
        with self.exit_seq.lock:  # the supervisor decides only while the watchdog has not taken over
            if self._exiting():
                raise _Ended
            verdict = self.sup.check(t, meas, st, self.loop.rpm_sent, self.loop.z_sent, self.loop.degraded)
            event = "start" if self.first else ""
            if verdict.action == "abort":
                self._abort(t, meas, st, verdict, event, late_ms)
        rpm, z, t_cmd, step_status, event, extra = self._command(t, meas, verdict, event)
        extra["controller"] = self.loop.controller.name
        extra["late_ms"] = late_ms
        extra["cause"] = attribute(verdict, meas, late_ms)
        row = self.rec.row(t, t_cmd, meas, st, rpm, z, step_status, verdict.action, event, self.sup.state, **extra)
        with self.exit_seq.lock:  # nothing is sent once the exit has started, and what is sent is logged
            if self._exiting():
                raise _Ended
            self.io.send(t, rpm, z)
            self.sent.append(row)
        self.last_cmd = t_cmd
        self.first = False
        self.max_ms = max(self.max_ms, (time.perf_counter() - w0) * 1e3)
        # after the command went out: the shadow never delays it
        shadowed = {} if self.shadow is None else self.shadow.period(t, meas, self.plan, (rpm, z), event)
        with self.exit_seq.lock:
            if not self.sent:  # the watchdog took over meanwhile and logged the row as it was
                raise _Ended
            row.update(shadowed)
            self.rec.commit(self.sent.pop())
        self.rec.sync()
        if self.wd is not None:
            self.wd.beat()
        self._schedule_next()

    def _abort(self, t, meas: Measurement, st: CellStatus, verdict: Verdict, event: str, late_ms: float):
        """The supervisor's abort: the period is logged with the commands as sent, then the run ends."""
        rpm, z = self.loop.rpm_sent, self.loop.z_sent
        try:
            cause = attribute(verdict, meas, late_ms)
            row = self.rec.row(
                t,
                self.now(),
                meas,
                st,
                rpm,
                z,
                "abort",
                "abort",
                verdict.text,
                self.sup.state,
                late_ms=late_ms,
                cause=cause,
            )
            self.rec.commit(row)
        except Exception:  # noted in the log's error; the abort's own reason stands
            pass
        self._end("aborted", verdict.text, verdict.ramp_down)

    def _command(self, t: float, meas: Measurement, verdict: Verdict, event: str):
        """This period's command by the verdict: the last one sent while holding (bumpless resume
        after), else the controller's step (degraded by the verdict's cap, handed over on time).
        Returns (rpm, z, t_cmd, status, event, the row's controller columns)."""
        loop = self.loop
        if verdict.action == "hold":
            self.holds += 1
            if not self.holding:
                event = verdict.text
            self.holding = True
            return loop.rpm_sent, loop.z_sent, self.now(), "hold", event, {}
        if self.holding:  # bumpless from what was sent last
            loop.resume(t, meas)
            event = "resume"
            self.holding = False
        if verdict.action == "degrade":
            self.degraded += 1
            event = event or verdict.text
        if self.switch_to is not None and t >= self.switch_at_s - 1e-9:
            event = loop.hand_over(self.switch_to, t, meas)
            if self.shadow is not None and self.shadow.name == self.switch_to.name:
                self.shadow = None
                event += f"; the shadow {self.switch_to.name} ends"
            self.switch_to = None
        t_cmd = self.now()
        dt_s = None if self.last_cmd is None else t_cmd - self.last_cmd
        tick = loop.tick(t, meas, dt_s=dt_s, rpm_cap=verdict.rpm_cap)
        step_status = tick.result.status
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
        return tick.rpm_cmd, tick.z_cmd_mm, t_cmd, step_status, event, extra

    def _schedule_next(self) -> None:
        """The next instant of the grid; C03: after a late period, the periods missed are skipped
        (never two commands closer than a period)."""
        self.k_next += 1
        self.next_t = self.t0 + self.k_next * self.Ts
        late = self.clock.now() - self.next_t
        if late > 0:
            self.overruns += 1
            missed = int(late // self.Ts) + 1
            # only the weld's own periods count as skipped: none at or after its duration
            self.skipped += max(0, min(self.k_next + missed, self.n_periods) - self.k_next)
            self.k_next += missed
            self.next_t = self.t0 + self.k_next * self.Ts

    # ------------------------------------------------------------------ the way out
    def exit(self) -> None:
        """The one exit sequence, whatever ended the run; then the end row, and the log closed."""
        if self.wd is not None:
            self.wd.stop()
        with self.exit_seq.lock:
            if self.watchdog_why:  # the watchdog ran the exit sequence: the weld ended by its rule
                self.status, self.why, self.ramp_down = "aborted", self.watchdog_why[0], False
        sup = self.sup
        if sup.state != "exiting":
            sup.begin_exit(self.now(), self.why)
        self.steps = tuple(self.exit_seq.run(self.why, self.ramp_down))
        sup.end_exit(self.now(), fault=self.why if self.status == "aborted" else "")
        self.rec.end(self.now(), self.status, self.why, sup.state, self.exit_seq.ok)
        if self.log is not None:
            try:
                self.log.close()
            except Exception as exc:
                self.rec.log_error = self.rec.log_error or log_failure(exc)

    def result(self) -> WeldResult:
        rec = self.rec
        observed = self.sup.observed if isinstance(self.sup, ObservingSupervisor) else []
        return WeldResult(
            self.status,
            self.why,
            len(rec.rows),
            self.holds,
            self.degraded,
            self.overruns,
            self.skipped,
            self.max_ms,
            rec.rows,
            self.steps,
            tuple(self.sup.events),
            self.error,
            self.t0,
            tuple(observed),
            rec.log_error,
        )


def run_weld(
    recipe: Recipe, controller: Controller, io: CellIO, plan: Plan, duration_s: float, **options
) -> WeldResult:
    """Weld for ``duration_s`` of traverse, or until the supervisor, the operator or an error stops it:
    :class:`WeldRun`'s :meth:`~WeldRun.run`. ``options`` are its keywords (``clock``, ``log``,
    ``supervisor``, ``stop``, ``watchdog``, ``shadow``, ``switch_to``, ``switch_at_s``, ``on_period``,
    ``supervise``)."""
    return WeldRun(recipe, controller, io, plan, duration_s, **options).run()
