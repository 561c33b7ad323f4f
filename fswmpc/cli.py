"""The ``fswmpc`` command line. Each subcommand lives in :mod:`fswmpc.commands`.

Errors a user can fix (bad recipe, unknown scenario, missing file, bad
argument) end with one line on stderr and exit status 2, never a traceback.
They are raised where the input is read -- :class:`~fswmpc.schema.ConfigError`
for TOML files (including binary, oversized or unreadable ones),
:class:`~fswmpc.commands.common.CLIError` for arguments and logs, OSError for output
files -- and only those are caught here: anything else is a bug and keeps
its traceback.
"""

from __future__ import annotations

import argparse
import sys

from fswmpc import __version__
from fswmpc.commands import COMMAND_MODULES
from fswmpc.commands.common import CLIError
from fswmpc.schema import ConfigError, one_line
from fswmpc.threads import one_blas_thread


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(2, f"{self.prog}: error: {one_line(message)}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fswmpc", description="Closed-loop control of robotic friction stir welding.")
    parser.add_argument("--version", action="version", version=f"fswmpc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for module in COMMAND_MODULES:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    one_blas_thread()
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # the reader of our output went away (e.g. `| head`): nothing to report
        sys.stderr.close()
        return 0
    except (ConfigError, CLIError) as exc:
        print(f"fswmpc: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. an output file that cannot be written
        where = f"{exc.filename}: " if exc.filename is not None else ""
        print(f"fswmpc: error: {one_line(where + str(exc.strerror or exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
