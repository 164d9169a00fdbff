"""``fcd bench``: list and run benchmarks; a table for people, one JSON object for tools."""

from __future__ import annotations

import argparse
import json
import sys

from bench.registry import registry

__all__ = ["add_parser"]


def add_parser(subparsers: argparse._SubParsersAction, help_text: str) -> None:
    """Register ``fcd bench``."""
    p = subparsers.add_parser("bench", help=help_text,
                              description="Run benchmarks. Figures carry their unit in their key.")
    p.add_argument("names", nargs="*", metavar="NAME", help="benchmarks to run (see --list)")
    p.add_argument("--list", action="store_true", help="name every benchmark and exit")
    p.add_argument("--all", action="store_true", help="run every benchmark")
    p.add_argument("--json", action="store_true", help="print one JSON object keyed by benchmark name")
    p.add_argument("--seconds", type=float, default=None,
                   help="shorten or lengthen benchmarks that run for a duration")
    p.set_defaults(handler=run)


def _format_table(results: dict[str, dict]) -> str:
    lines = []
    for name, figures in results.items():
        lines.append(name)
        width = max(len(k) for k in figures) if figures else 0
        for key, value in figures.items():
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
            lines.append(f"  {key:<{width}}  {shown}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """List or run benchmarks; exit 2 on an unknown name or bad option."""
    benches = registry()
    if args.list:
        width = max(len(n) for n in benches)
        for b in benches.values():
            print(f"{b.name:<{width}}  {b.description}")
        return 0
    names = list(benches) if args.all else args.names
    if not names:
        print("fcd bench: name at least one benchmark, or --all, or --list", file=sys.stderr)
        return 2
    unknown = [n for n in names if n not in benches]
    if unknown:
        print(f"fcd bench: unknown benchmark {', '.join(unknown)}; valid: {', '.join(benches)}", file=sys.stderr)
        return 2
    if args.seconds is not None and not args.seconds > 0:
        print("fcd bench: --seconds must be > 0", file=sys.stderr)
        return 2
    results = {n: benches[n].run(seconds=args.seconds) for n in names}
    print(json.dumps(results, indent=2) if args.json else _format_table(results))
    return 0
