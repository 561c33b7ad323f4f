"""``fswmpc weld``: a live closed-loop weld through the cell drivers, supervised and logged.

Without ``--config`` the weld runs against a virtual cell started in this
process (the drivers cannot tell it from the real one); with ``--config`` it
runs against the real cell whose ports the file names. The procedure, the
supervisor and the exit sequence live in :mod:`fswmpc.runtime`; this module
only parses the arguments and prints how the weld ended.

Exit status (:data:`EXIT_CODES`), kept whatever happens to the output (a
closed pipe, a full disk, a terminal that hung up): the summary is written
where it still can be, the status is the weld's.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from fswmpc.commands.common import (
    CLIError,
    check_duration,
    controller_for,
    json_text,
    load_recipe_arg,
    resolve_scenario,
)

#: Longest traverse `fswmpc weld` accepts [s].
MAX_WELD_S = 3600.0

#: ``fswmpc weld``'s exit status (fswmpc.runtime.run.WeldResult.exit_code; the manifest's ``exit_code``).
EXIT_CODES = (
    (0, "completed: the weld ran its duration and the exit sequence was confirmed"),
    (1, "aborted: a safety rule stopped the weld (the reason names it); the exit sequence was confirmed"),
    (2, "bad input: a bad argument, recipe, cell file or log path, or a cell that could not be opened; no weld"),
    (4, "exit sequence failed: a step was not confirmed, whatever ended the weld; the cell may not be safe"),
    (
        130,
        "interrupted: an operator stop (SIGINT, SIGTERM or another signal that would end the process); "
        "the exit sequence was confirmed",
    ),
)


def exit_codes_text() -> str:
    return "exit status:\n" + "\n".join(f"  {code:<4} {text}" for code, text in EXIT_CODES)


def register(sub) -> None:
    from fswmpc.controllers import controller_names
    from fswmpc.scenarios import scenario_names

    p = sub.add_parser(
        "weld",
        help="weld in closed loop through the drivers (default: against a virtual cell)",
        description="Weld in closed loop through the drivers, supervised and logged: against a virtual cell "
        "(default) or, with --config, against a real cell.",
        epilog=exit_codes_text(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--recipe", help="recipe TOML file (default: the paper's)")
    p.add_argument(
        "--controller",
        help=f"one of: {', '.join(controller_names())} (default: the recipe's [weld] controller, else integral)",
    )
    p.add_argument(
        "--scenario",
        default="recipe",
        help=f"set-points and disturbances: {', '.join(scenario_names())}, a [scenario.NAME] of the recipe,"
        " or FILE.toml:NAME",
    )
    p.add_argument("--config", metavar="CELL.toml", help="weld on the real cell this file describes")
    p.add_argument("--faults", metavar="SPEC", help="faults for the virtual cell (see `fswmpc cell --help`)")
    p.add_argument("--duration", help=f"traverse time to weld [s], at most {MAX_WELD_S:g} (default: the scenario's)")
    p.add_argument("--feedback", choices=("probe", "shoulder"), default="probe", help="thermocouple to regulate")
    p.add_argument("--log", metavar="CSV", help="weld log (default: fswmpc-weld-<time>.csv; never overwritten)")
    p.add_argument("--shadow", metavar="NAME", help="also run this controller in shadow mode (logged, never sent)")
    p.add_argument("--switch-to", metavar="NAME", help="hand over to this controller during the traverse (bumpless)")
    p.add_argument("--switch-at", metavar="S", help="when to hand over [s from the first period]")
    p.add_argument(
        "--part-offset",
        metavar="MM",
        type=float,
        help="registration: the part sits MM further along the seam than programmed (measured, e.g. by touch "
        "sensing); the recipe's [feedforward] is read by part position",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON (no live view)")
    p.add_argument("--quiet", action="store_true", help="no live view while welding (it is off when not on a terminal)")
    p.set_defaults(func=run)


def run(args) -> int:
    from fswmpc.cellio import StopRequest
    from fswmpc.runtime.procedure import operator_signals

    stop = StopRequest()
    with operator_signals(stop):  # from the start: a signal during the set-up stops the weld cleanly too
        return _run(args, stop)


def _run(args, stop) -> int:
    from fswmpc.commands.simulate import check_controller
    from fswmpc.drivers.config import load_cell_config
    from fswmpc.drivers.virtual.faults import parse_faults
    from fswmpc.runtime.procedure import CellOpenError, weld_on_cell

    recipe = load_recipe_arg(args.recipe)
    sc = resolve_scenario(args.scenario, recipe)
    args.controller = controller_for(args.controller, recipe)
    check_controller(args.controller)
    if args.part_offset is not None:
        from fswmpc.commands.simulate import _check_mm
        from fswmpc.learning.repeat import registered

        _check_mm(args.part_offset, "--part-offset")
        recipe = registered(recipe, args.part_offset)
    if args.config and args.faults:
        raise CLIError("--faults injects faults into the virtual cell; it cannot be used with --config")
    try:
        faults = parse_faults(args.faults)
    except ValueError as exc:
        raise CLIError(f"--faults: {exc}") from None
    duration = sc.duration_s if args.duration is None else check_duration(args.duration, "--duration", MAX_WELD_S)
    out = _Output()
    if duration <= sc.settle_s:
        out.line(f"note: --duration {duration:g} s ends within the settling window ({sc.settle_s:g} s): no metrics")
    for option, name in (("--shadow", args.shadow), ("--switch-to", args.switch_to)):
        if name is not None:
            try:
                check_controller(name)
            except CLIError as exc:
                raise CLIError(f"{option}: {exc}") from None
    if (args.switch_to is None) != (args.switch_at is None):
        raise CLIError("--switch-to and --switch-at go together (e.g. --switch-to mpc --switch-at 15)")
    switch_at = None
    if args.switch_at is not None:
        switch_at = check_duration(args.switch_at, "--switch-at", MAX_WELD_S)
        if switch_at >= duration:
            raise CLIError(f"--switch-at {switch_at:g}: must be within the weld's {duration:g} s")
    config = load_cell_config(args.config) if args.config else None
    log_path = Path(args.log or time.strftime("fswmpc-weld-%Y%m%d-%H%M%S.csv"))
    try:
        res_out = weld_on_cell(
            recipe,
            args.controller,
            sc,
            duration,
            log_path,
            config=config,
            config_name=args.config or "",
            faults=faults,
            feedback=args.feedback,
            stop=stop,
            shadow=args.shadow,
            switch_to=args.switch_to,
            switch_at_s=switch_at,
            live=not (args.quiet or args.json) and _is_terminal(sys.stderr),
        )
    except CellOpenError as exc:  # nothing moved: the loops never closed
        raise CLIError(f"weld not started: {exc}") from None
    # from here on the weld has happened: its exit status is kept, whatever the output does
    res = res_out.result
    try:
        _report(args, res_out, recipe, out)
    except Exception as exc:  # a bug in the summary must not hide how the weld ended
        out.error(f"fswmpc weld: the summary failed ({type(exc).__name__}: {exc})")
        out.error(f"weld {res.status}: {res.reason}" + ("" if res.exit_ok or not res.exit_steps else "; EXIT FAILED"))
    out.flush()
    if out.lost:
        out.error(f"fswmpc weld: the summary could not be written to stdout ({out.lost}); see the log")
    out.close()
    return res.exit_code


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (OSError, ValueError, AttributeError):
        return False


class _Output:
    """Standard output and error that cannot fail: a closed pipe (EPIPE), a full disk (ENOSPC), a
    terminal that hung up (EIO) or no stdout at all is noted once (:attr:`lost`) and the rest of the
    output dropped."""

    def __init__(self) -> None:
        self.lost = ""  # why stdout failed
        self.err_lost = False

    def line(self, text: str = "") -> None:
        self._out(text + "\n")

    def _out(self, text: str) -> None:
        if self.lost:
            return
        try:
            sys.stdout.write(text)
        except (OSError, ValueError, AttributeError) as exc:
            self._drop(exc)

    def flush(self) -> None:
        if self.lost:
            return
        try:
            sys.stdout.flush()
        except (OSError, ValueError, AttributeError) as exc:
            self._drop(exc)

    def _drop(self, exc: BaseException) -> None:
        self.lost = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        _to_nowhere(1)

    def error(self, text: str) -> None:
        if self.err_lost:
            return
        try:
            sys.stderr.write(text + "\n")
            sys.stderr.flush()
        except (OSError, ValueError, AttributeError):
            self.err_lost = True
            _to_nowhere(2)

    def close(self) -> None:
        """Flush both streams now (a thread's traceback may still be buffered for a terminal that
        hung up), so that nothing is left to fail when the interpreter exits."""
        self.flush()
        try:
            sys.stderr.flush()
        except (OSError, ValueError, AttributeError):
            self.err_lost = True
            _to_nowhere(2)


def _to_nowhere(fd: int) -> None:
    """What is still buffered for ``fd`` would fail again when the interpreter exits, and change the
    exit status (to 120): from here on the stream's writes go to the null device."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
    except OSError:
        pass


def _report(args, out_, recipe, out: _Output) -> None:
    from fswmpc.runtime.report import shadow_summary

    res = out_.result
    metrics = res.metrics(out_.scenario, recipe)
    shadow = shadow_summary(res.trace())
    if args.json:
        summary = {
            "status": res.status,
            "reason": res.reason,
            "exit_code": res.exit_code,
            "controller": out_.controller,
            "scenario": out_.scenario.name,
            "cell": out_.cell,
            "log": str(out_.log_path),
            "ticks": res.ticks,
            "hold_ticks": res.hold_ticks,
            "degraded_ticks": res.degraded_ticks,
            "overruns": res.overruns,
            "skipped": res.skipped,
            "max_tick_ms": res.max_tick_ms,
            "exit_sequence": [{"step": s.name, "ok": s.ok, "detail": s.detail, "t_s": s.t_s} for s in res.exit_steps],
            "exit_ok": res.exit_ok,
            "driver_errors": out_.driver_error_count,
            "shadow": {"controller": args.shadow, **shadow} if shadow else None,
            "metrics": metrics.as_dict() if metrics is not None else None,
            "record_errors": list(out_.record_errors),
        }
        out.line(json_text(summary))
    else:
        out.line(
            f"weld {res.status} on the {out_.cell}: {res.ticks} periods, {res.hold_ticks} held, "
            f"{res.degraded_ticks} degraded, {res.overruns} late"
        )
        if res.reason:
            out.line(f"  reason: {res.reason}")
        for s in res.exit_steps:
            out.line(f"  exit {'ok    ' if s.ok else 'FAILED'} {s.name}: {s.detail}")
        if res.exit_steps and not res.exit_ok:
            out.line("  THE EXIT SEQUENCE FAILED: check the cell (tool out, spindle stopped) before anything else")
        for _t, text in out_.driver_errors[:5]:
            out.line(f"  driver error: {text}")
        if out_.driver_error_count > 5:
            out.line(f"  ... {out_.driver_error_count - 5} more driver errors (see the log)")
        if shadow:
            out.line(
                f"  shadow {args.shadow}: |w* - shadow| mean {shadow['rpm_diff_mean']:.1f} max "
                f"{shadow['rpm_diff_max']:.1f} rpm, |z* - shadow| mean {shadow['z_diff_mean_mm']:.3f} max "
                f"{shadow['z_diff_max_mm']:.3f} mm over {shadow['periods']} periods"
            )
        if metrics is None:
            out.line(f"  no metrics: the weld ended before the settling window ({out_.scenario.settle_s:g} s) was over")
        else:
            m = metrics.as_dict()
            for key in ("iae_T", "iae_F", "max_abs_err_T", "max_abs_err_F", "limit_violations"):
                out.line(f"  {key:<18} {'n/a' if m[key] is None else format(m[key], '.4g')}")
        for text in out_.record_errors:
            out.line(f"  not recorded: {text}")
        out.line(f"log: {out_.log_path}")
    for text in out_.record_errors:  # on stderr too: the record of the weld is not whole
        out.error(f"fswmpc weld: {text}")
    if res.error:
        out.error(f"the weld was stopped safely after an unexpected error:\n{res.error.rstrip()}")
