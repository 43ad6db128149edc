"""`curio surprise`: seed A's surprise experiment in the simulated pen (Figures 2 and 3)."""

from __future__ import annotations

import argparse
import sys

from curio.cli.args import positive_int

__all__ = ["add_parser"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `surprise` sub-command to `subparsers`."""
    surprise = subparsers.add_parser(
        "surprise",
        help="seed A's surprise experiment in the simulated pen (Figures 2 and 3)",
        description="Non-reactive, then curious behaviour, then a payload; with a control run.",
    )
    surprise.add_argument(
        "--config", default="surprise_pen", help="a shipped config's name, or a TOML file"
    )
    surprise.add_argument("--seeds", type=positive_int, default=1, help="seeds run at once")
    surprise.add_argument("--out", default="runs/surprise", help="run directory")
    surprise.add_argument("--resume", action="store_true", help="continue from a checkpoint")
    surprise.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    surprise.set_defaults(run=_run)
    return surprise


def _run(args: argparse.Namespace) -> int:
    from curio.experiments import surprise, surprise_metrics

    try:
        config = surprise.load_config(args.config)
    except ValueError as err:
        print(f"curio surprise: {err}", file=sys.stderr)
        return 2
    rc = config.run
    print(
        f"Seed A's surprise experiment: {args.seeds} seed(s), {rc.total} steps of {rc.dt} s "
        f"({rc.total * rc.dt / 60:.1f} simulated minutes), payload at step {rc.payload_start}"
    )
    try:
        metrics = surprise.run(
            config,
            args.out,
            seeds=args.seeds,
            resume=args.resume,
            overwrite=args.overwrite,
            config_text=open(args.config).read(),
        )
    except ValueError as err:
        print(f"curio surprise: {err}", file=sys.stderr)
        return 2
    for line in surprise_metrics.report(metrics, args.out):
        print(line)
    return 0
