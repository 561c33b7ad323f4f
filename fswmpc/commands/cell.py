"""``fswmpc cell``: run the virtual weld cell until interrupted.

Prints one line per device -- ``robot: /dev/pts/N``, ``spindle: 127.0.0.1:PORT``,
``thermocouples: /dev/pts/N``, ``force: /dev/pts/N`` (and ``spindle_rtu:
/dev/pts/N`` with ``--rtu``) -- flushes, and serves until SIGINT or SIGTERM,
then stops every device and exits 0.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

from fswmpc.commands.common import (
    MAX_DURATION_S,
    CLIError,
    check_duration,
    check_seed,
    load_recipe_arg,
    resolve_scenario,
)


def register(sub) -> None:
    from fswmpc.drivers.virtual.faults import describe_faults
    from fswmpc.scenarios import scenario_names

    p = sub.add_parser(
        "cell",
        help="run the virtual weld cell (devices on pseudo-terminals and Modbus TCP)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "fault SPEC: FAULT[;FAULT...], FAULT = KIND:TARGET[@START_S][+DURATION_S][,n=N]"
            "[,value=V][,code=C][,delay=S]\n(times from the start of the cell; default: "
            "from 0, forever)\nexample: drop:force@2+0.5;tc_open:probe@3+1;"
            "modbus_exception:spindle@1,n=3,code=6\nkinds:\n" + describe_faults()
        ),
    )
    p.add_argument("--recipe", help="recipe TOML file (default: the paper's)")
    p.add_argument(
        "--scenario",
        default="recipe",
        help=f"one of: {', '.join(scenario_names())} (default: recipe)",
    )
    p.add_argument("--faults", metavar="SPEC", help="faults to inject (grammar below)")
    p.add_argument("--config", metavar="CELL.toml", help="cell configuration (default: shipped)")
    p.add_argument("--seed", type=int, help="sensor noise seed (default: the recipe's)")
    p.add_argument("--approach", type=float, default=1.0, help="plunge phase before the traverse [s]")
    p.add_argument("--traverse", type=float, help="traverse duration [s] (default: the scenario's)")
    p.add_argument("--spindle-port", type=int, default=0, help="Modbus TCP port (default: a free one)")
    p.add_argument("--rtu", action="store_true", help="also serve the spindle drive as RTU on a pty")
    p.set_defaults(func=run)


def run(args) -> int:
    from fswmpc.drivers.virtual.faults import parse_faults

    try:  # first: a typo in the fault SPEC is reported before anything heavy loads
        faults = parse_faults(args.faults)
    except ValueError as exc:
        raise CLIError(f"--faults: {exc}") from None
    from fswmpc.drivers.config import load_cell_config
    from fswmpc.drivers.virtual.cell import VirtualCell, VirtualOptions

    recipe = load_recipe_arg(args.recipe)
    scenario = resolve_scenario(args.scenario, recipe)
    config = load_cell_config(args.config)
    check_seed(args.seed)
    approach = 0.0 if args.approach == 0 else check_duration(args.approach, "--approach", 600.0)
    traverse = None if args.traverse is None else check_duration(args.traverse, "--traverse", MAX_DURATION_S)
    try:
        options = VirtualOptions(approach_s=approach, traverse_s=traverse)
    except ValueError as exc:
        raise CLIError(f"--approach/--traverse: {exc}") from None
    if not 0 <= args.spindle_port <= 65535:
        raise CLIError(f"--spindle-port {args.spindle_port}: must be 0..65535 (0: a free port)")
    from fswmpc.cellio import StopRequest

    stop = StopRequest()  # a plain flag: a signal handler must not take a lock (threading.Event does)

    def on_signal(signum, frame) -> None:
        stop.request(signal.Signals(signum).name)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        cell = VirtualCell(
            recipe,
            scenario,
            config,
            seed=args.seed,
            faults=faults,
            options=options,
            spindle_port=args.spindle_port,
            spindle_rtu=args.rtu,
        )
        try:
            cell.start()
        except RuntimeError as exc:
            raise CLIError(str(exc)) from None
        try:
            for name, where in cell.endpoints.items():
                print(f"{name}: {where}")
            sys.stdout.flush()
            while not stop.requested and cell.running:
                time.sleep(0.05)
        finally:
            cell.stop()
        if cell._errors:
            raise CLIError(f"virtual cell stopped: {cell._errors[0]!r}")
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    return 0
