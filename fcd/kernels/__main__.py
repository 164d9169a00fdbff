"""``python -m fcd.kernels build [--into DIR]``: build the ahead-of-time kernels (:mod:`fcd.kernels.build`).

Prints the module's path and the seconds the build took; exit status 2 with one
line naming the reason when it cannot be built here.  Where numba is not
installed, pip fetches it into a temporary folder for the build
(:func:`fcd.kernels.build.fetch_numba`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring); returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m fcd.kernels",
                                     description="Build the kernels ahead of time (numba.pycc).")
    commands = parser.add_subparsers(dest="command", required=True)
    build_parser = commands.add_parser("build", help="compile every entry point into one extension module")
    build_parser.add_argument("--into", type=Path, metavar="DIR",
                              help="kernels folder (default: the first writable one fcd searches)")
    args = parser.parse_args(argv)
    from fcd.kernels import numba_installed
    from fcd.kernels.build import BuildError, build

    if not numba_installed():
        print("fcd.kernels build: numba is not installed here: pip fetches it for this build alone", file=sys.stderr)
    started = time.monotonic()
    try:
        path = build(args.into)
    except BuildError as error:
        print(f"fcd.kernels build: {error}", file=sys.stderr)
        return 2
    print(f"{path} ({time.monotonic() - started:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
