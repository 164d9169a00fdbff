"""gcs_tui: the Textual terminal ground control station (talks only MAVLink)."""

from __future__ import annotations

import importlib.util
import sys

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """The ``gcs-tui`` command: exit status 2 with one line when fcd's ``gcs`` extra is not installed."""
    missing = [name for name in ("textual", "textual_plotext") if importlib.util.find_spec(name) is None]
    if missing:
        print(f"gcs-tui: needs fcd's 'gcs' extra ({', '.join(missing)} is not installed): pip install 'fcd[gcs]'",
              file=sys.stderr)
        return 2
    from gcs_tui.app import main as run

    return run(argv)
