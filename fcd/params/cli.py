"""``fcd params-metadata [--out FILE]``: the parameter table for ground stations.

Writes every parameter as MAVLink shows it (ArduCopter's names and units where
the tools expect them) in ArduPilot's ``apm.pdef.json`` layout: range, units,
description and default.  ``gcs-tui --param-metadata FILE`` checks edits against
it and shows the differences from the defaults.  Exit status 0, or 2 with one
line when FILE cannot be written.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

__all__ = ["add_parser"]


def add_parser(subparsers: Any, help_text: str) -> argparse.ArgumentParser:
    """Register ``params-metadata``."""
    parser = subparsers.add_parser("params-metadata", help=help_text,
                                   description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("--out", metavar="FILE", help="where to write it (default: standard output)")
    parser.set_defaults(handler=_run)
    return parser


def _run(args: argparse.Namespace) -> int:
    from fcd.atomic_file import atomic_write_text
    from fcd.mavlink.params_protocol import ParamTable
    from fcd.params.registry import declared

    text = json.dumps(ParamTable(declared()).metadata(), indent=1, sort_keys=True) + "\n"
    if args.out is None:
        sys.stdout.write(text)
        return 0
    try:
        atomic_write_text(args.out, text)
    except OSError as e:
        print(f"fcd params-metadata: {args.out}: {e.strerror or e}", file=sys.stderr)
        return 2
    return 0
