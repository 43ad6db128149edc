"""The `curio` command. Each sub-command is a function that takes the parsed arguments."""

from __future__ import annotations

import argparse
import sys


def _demo(args: argparse.Namespace) -> int:
    from curio.experiments import demo

    demo.run(args.out, seeds=args.seeds)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="curio",
        description="Curiosity-driven, off-policy, life-long robot learning in JAX.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    demo = sub.add_parser(
        "demo",
        help="known answers: Baird's counterexample and an off-policy random walk",
        description="Run GTD(λ) and TD(λ) on problems with known answers and print a table.",
    )
    demo.add_argument("--out", default="runs/demo", help="directory for metrics and the figure")
    demo.add_argument("--seeds", type=_positive_int, default=4, help="seeds run at once (vmap)")
    demo.set_defaults(run=_demo)
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
