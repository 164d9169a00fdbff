"""The ``fcd`` command line: one entry point, a sub-command per tool.

Each sub-command lives beside the code it drives and registers itself through an
``add_parser(subparsers)`` function; this module only assembles them.  Exit
status: 0 success, 1 a run that failed its own checks, 2 bad usage or input
(with one line on stderr naming the problem), 141 (128 + SIGPIPE, what a shell
reports for a C tool) when the reader of standard output went away early, as in
``fcd design --json | head -1``: quietly, without a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

from fcd import __version__

__all__ = ["main", "build_parser", "BROKEN_PIPE_STATUS"]

#: The exit status when standard output's reader closed the pipe early (128 + SIGPIPE).
BROKEN_PIPE_STATUS = 141


def build_parser() -> argparse.ArgumentParser:
    """The ``fcd`` parser with every sub-command registered."""
    from bench import cli as bench_cli
    from fcd.control import cli as design_cli
    from fcd.daemon import cli as run_cli
    from fcd.identify import cli as identify_cli
    from fcd.params import cli as params_cli
    from sitl import cli as sim_cli
    from sitl.campaign import cli as campaign_cli
    from sitl import comparison as compare_cli

    parser = argparse.ArgumentParser(prog="fcd", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("--version", action="version", version=f"fcd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in (run_cli, sim_cli, campaign_cli, design_cli, compare_cli, identify_cli, params_cli, bench_cli):
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``fcd`` with ``argv`` (default: the process's arguments); return the exit status."""
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(argv)
            status = int(args.handler(args) or 0)
        finally:  # --help's exit too: a closed pipe is met here, not in the interpreter's flush at exit
            sys.stdout.flush()
    except BrokenPipeError:
        # Python's recipe (the signal module's "Note on SIGPIPE"): what is still buffered goes to
        # /dev/null, so that the interpreter's own flush at exit does not raise a second time.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return BROKEN_PIPE_STATUS
    return status


if __name__ == "__main__":
    sys.exit(main())
