"""The `curio` command. Each sub-command is a function that takes the parsed arguments."""

from __future__ import annotations

import argparse
import importlib
import sys


def _demo(args: argparse.Namespace) -> int:
    from curio.experiments import demo

    demo.run(args.out, seeds=args.seeds)
    return 0


def _surprise(args: argparse.Namespace) -> int:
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
    for key in surprise_metrics.REQUIRED_METRICS:
        m = metrics[key]
        print(f"  {key:<42} {m['mean']:10.3f} ± {m['std']:.3f}")
    print(
        f"Figures: {args.out}/figure2.png {args.out}/figure3.png  Metrics: {args.out}/metrics.json"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="curio",
        description="Curiosity-driven, off-policy, life-long robot learning in JAX.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    demo = sub.add_parser(
        "known-answers",
        help="known answers: Baird's counterexample and an off-policy random walk",
        description="Run GTD(λ) and TD(λ) on problems with known answers and print a table.",
    )
    demo.add_argument(
        "--out", default="runs/known_answers", help="directory for metrics and the figure"
    )
    demo.add_argument("--seeds", type=_positive_int, default=4, help="seeds run at once (vmap)")
    demo.set_defaults(run=_demo)

    surprise = sub.add_parser(
        "surprise",
        help="seed A's surprise experiment in the simulated pen (Figures 2 and 3)",
        description="Non-reactive, then curious behaviour, then a payload; with a control run.",
    )
    surprise.add_argument("--config", default="configs/surprise_pen.toml", help="TOML file")
    surprise.add_argument("--seeds", type=_positive_int, default=1, help="seeds run at once")
    surprise.add_argument("--out", default="runs/surprise", help="run directory")
    surprise.add_argument("--resume", action="store_true", help="continue from a checkpoint")
    surprise.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    surprise.set_defaults(run=_surprise)

    logs = sub.add_parser(
        "log",
        help="check a robot log for what it lost, or move its bad chunks aside",
        description="check: report gaps, duplicate, foreign and damaged chunks by cycle range "
        "(exit 1 if any). repair: move the chunks a read skips into DIR/quarantine/.",
    )
    logs.add_argument("action", choices=("check", "repair"))
    logs.add_argument("dir", help="a log directory (`curio robot --out OUT` writes OUT/log)")
    logs.set_defaults(run=_log)

    # sub-commands defined beside the code they run; each module imports only argparse at the top
    for module in _SUBCOMMAND_MODULES:
        importlib.import_module(module).add_parser(sub)
    return parser


# modules with an `add_parser(subparsers)` that adds their sub-command
_SUBCOMMAND_MODULES = (
    "curio.experiments.rooms_cli",
    "curio.robot.cli",
    "curio.experiments.replay_cli",
)


def _log(args: argparse.Namespace) -> int:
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
