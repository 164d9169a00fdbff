"""``fcd campaign SPEC.toml`` runs a robustness campaign; ``fcd campaign report DIR`` reports on one."""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction, help_text: str) -> None:
    """Register ``fcd campaign``."""
    p = subparsers.add_parser(
        "campaign", help=help_text,
        description="fcd campaign SPEC.toml|NAME [--scheduler tcp://HOST:PORT] [--workers N] [--out DIR]  |  "
                    "fcd campaign report DIR")
    p.add_argument("target", help="a campaign spec (TOML), the name of one fcd ships (default, realistic, "
                                   "small), or the word 'report'")
    p.add_argument("folder", nargs="?", help="with 'report': the campaign's output folder")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, metavar="N", help="local cluster workers (default: one per core)")
    p.add_argument("--out", metavar="DIR", default="out/campaign", help="folder of the results table (default out/campaign)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Run or report; exit 0 when done, 1 if some runs failed, 2 on a bad spec or folder."""
    from fcd.extras import MissingExtra, require
    from sitl.campaign.spec import SpecError, load_spec
    from sitl.campaign.store import StoreMismatch

    if args.target == "report":
        from sitl.campaign.report import write_report

        if not args.folder:
            print("fcd campaign report: the campaign's folder is required", file=sys.stderr)
            return 2
        try:
            path = write_report(args.folder)
        except (OSError, ValueError) as exc:
            print(f"fcd campaign report: {exc}", file=sys.stderr)
            return 2
        print(f"report written to {path}")
        return 0
    if args.folder:
        print(f"fcd campaign: unexpected argument {args.folder!r}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(f"fcd campaign: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.target)
    except SpecError as exc:
        print(f"fcd campaign: {exc}", file=sys.stderr)
        return 2
    try:
        require("campaign", "fcd campaign")
    except MissingExtra as exc:
        print(f"fcd campaign: {exc}", file=sys.stderr)
        return 2
    from sitl.campaign.engine import run_campaign

    try:
        outcome = run_campaign(spec, args.out, scheduler=args.scheduler, workers=args.workers)
    except StoreMismatch as exc:
        print(f"fcd campaign: {exc}", file=sys.stderr)
        return 2
    print(f"{outcome.total_runs} runs in {outcome.table_path}: {outcome.already_done} already done, "
          f"{outcome.ran} run now, {outcome.failed} failed")
    return 1 if outcome.failed else 0
