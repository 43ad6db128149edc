"""`curio known-answers`: GTD(λ) and TD(λ) on problems with known answers."""

from __future__ import annotations

import argparse

from curio.cli.args import positive_int

__all__ = ["add_parser"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `known-answers` sub-command to `subparsers`."""
    demo = subparsers.add_parser(
        "known-answers",
        help="known answers: Baird's counterexample and an off-policy random walk",
        description="Run GTD(λ) and TD(λ) on problems with known answers and print a table.",
    )
    demo.add_argument(
        "--out", default="runs/known_answers", help="directory for metrics and the figure"
    )
    demo.add_argument("--seeds", type=positive_int, default=4, help="seeds run at once (vmap)")
    demo.set_defaults(run=_run)
    return demo


def _run(args: argparse.Namespace) -> int:
    from curio.experiments import known_answers

    known_answers.run(args.out, seeds=args.seeds)
    return 0
