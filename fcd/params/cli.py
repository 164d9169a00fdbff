"""``fcd params-metadata [--format {pdef,component}] [--out FILE]``: the parameter table for ground stations.

Writes every parameter as MAVLink shows it (ArduCopter's names and units where
the tools expect them): ``pdef`` (the default) in ArduPilot's ``apm.pdef.json``
layout (display name, description, user level, units, range or values, increment,
reboot and read-only flags; no defaults, as ArduPilot's), ``component`` as MAVLink's
component metadata of parameters, the file the vehicle serves over MAVLink FTP (the
same, with defaults); :mod:`fcd.mavlink.param_metadata`.  ``gcs-tui --param-metadata
FILE`` reads either, checks edits against it and, with defaults, shows the differences
from them.  Exit status 0, or 2 with one line when FILE cannot be written.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_parser"]


def add_parser(subparsers: Any, help_text: str) -> argparse.ArgumentParser:
    """Register ``params-metadata``."""
    parser = subparsers.add_parser("params-metadata", help=help_text,
                                   description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("--format", choices=("pdef", "component"), default="pdef",
                        help="apm.pdef.json (default) or MAVLink component metadata")
    parser.add_argument("--out", metavar="FILE", help="where to write it (default: standard output)")
    parser.set_defaults(handler=_run)
    return parser


def _run(args: argparse.Namespace) -> int:
    from fcd.atomic_file import atomic_write_text
    from fcd.mavlink.param_metadata import component_parameters, encoded, pdef_json
    from fcd.mavlink.params_protocol import ParamTable
    from fcd.parameter_table import vehicle_table

    layout = pdef_json if args.format == "pdef" else component_parameters
    text = encoded(layout(ParamTable(vehicle_table()))).decode()
    if args.out is None:
        sys.stdout.write(text)
        return 0
    try:
        atomic_write_text(args.out, text)
    except OSError as e:
        print(f"fcd params-metadata: {args.out}: {e.strerror or e}", file=sys.stderr)
        return 2
    return 0
