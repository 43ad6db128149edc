"""`curio log check|repair`: what a robot log lost, and moving its bad chunks aside."""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `log` sub-command to `subparsers`."""
    logs = subparsers.add_parser(
        "log",
        help="check a robot log for what it lost, or move its bad chunks aside",
        description="check: report gaps, duplicate, foreign and damaged chunks by cycle range "
        "(exit 1 if any). repair: move the chunks a read skips into DIR/quarantine/.",
    )
    logs.add_argument("action", choices=("check", "repair"))
    logs.add_argument("dir", help="a log directory (`curio robot --out OUT` writes OUT/log)")
    logs.set_defaults(run=_run)
    return logs


def _run(args: argparse.Namespace) -> int:
    from curio import log

    try:
        if args.action == "repair":
            moved = log.repair(args.dir)
            print(f"curio log: moved {len(moved)} chunk(s) to {args.dir}/quarantine/")
            for name in moved:
                print(f"  {name}")
        report = log.check(args.dir)
    except ValueError as err:
        print(f"curio log: {err}", file=sys.stderr)
        return 2
    for line in report.lines():
        print(f"curio log: {line}")
    return 0 if report.ok or args.action == "repair" else 1
