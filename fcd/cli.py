"""The ``fcd`` command line: one entry point, a sub-command per tool.

Each sub-command lives beside the code it drives and registers itself through an
``add_parser(subparsers, help)`` function; this module only names them.  Only the
sub-command that runs is imported (its module may pull in numba, scipy, the
plant), so ``fcd --help`` and ``fcd run`` load nothing they do not use.  Exit
status: 0 success, 1 a run that failed its own checks, 2 bad usage or input
(with one line on stderr naming the problem), 141 (128 + SIGPIPE, what a shell
reports for a C tool) when the reader of standard output went away early, as in
``fcd design --json | head -1``: quietly, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Sequence

from fcd import __version__

__all__ = ["COMMANDS", "main", "build_parser", "BROKEN_PIPE_STATUS"]

#: Every sub-command: the module whose ``add_parser`` registers it, and its one-line help.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("fcd.daemon.cli", "run the flight controller daemon"),
    "sim": ("sitl.cli", "run a closed-loop SITL scenario"),
    "campaign": ("sitl.campaign.cli", "run a robustness campaign on Dask, or report on one"),
    "design": ("fcd.control.cli", "design a controller and print its figures"),
    "compare": ("sitl.scenarios.comparison", "regenerate the thesis comparison page"),
    "identify": ("fcd.identify.cli", "identify inertia (bifilar pendulum) and the motor thrust curve"),
    "params-metadata": ("fcd.params.cli", "write the parameter metadata for ground stations"),
    "bench": ("bench.cli", "run benchmarks and print their figures"),
}

#: The exit status when standard output's reader closed the pipe early (128 + SIGPIPE).
BROKEN_PIPE_STATUS = 141


def _command_in(argv: Sequence[str]) -> str | None:
    """The sub-command ``argv`` names (its first word that is not an option), if any."""
    return next((word for word in argv if not word.startswith("-")), None)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``fcd`` parser: ``command`` (default: every one) with its options, the others by name and help."""
    parser = argparse.ArgumentParser(prog="fcd", description="fcd, a quadrotor flight controller: one command, "
                                                              "a sub-command per tool.")
    parser.add_argument("--version", action="version", version=f"fcd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_text) in COMMANDS.items():
        if command is None or name == command:
            importlib.import_module(module).add_parser(sub, help_text)
        else:
            sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``fcd`` with ``argv`` (default: the process's arguments); return the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command_in(argv)
    parser = build_parser(command if command in COMMANDS else "")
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
