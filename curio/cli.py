"""The `curio` command. Each sub-command is a function that takes the parsed arguments."""

from __future__ import annotations

import argparse
import importlib
import sys

import curio


def _demo(args: argparse.Namespace) -> int:
    from curio.experiments import known_answers

    known_answers.run(args.out, seeds=args.seeds)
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
    for line in surprise_metrics.report(metrics, args.out):
        print(line)
    return 0


class _DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Help that ends each option with its default, except flags that are off unless given,
    options that are unset unless given (None), and help that already states its default."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or "default" in text:
            return text
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose --help shows the defaults; sub-commands are made with it too."""

    def __init__(self, *args, formatter_class=_DefaultsFormatter, **kwargs):
        super().__init__(*args, formatter_class=formatter_class, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="curio",
        description="Curiosity-driven, off-policy, life-long robot learning in JAX.",
    )
    parser.add_argument(
        "--no-compile-cache",
        action="store_true",
        help="compile every jitted step afresh instead of loading it from the user cache "
        "(also CURIO_JAX_CACHE=0; the cache lives in $CURIO_JAX_CACHE_DIR, else "
        "~/.cache/curio/jax)",
    )
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {curio.__version__} (curio-robot)"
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
    surprise.add_argument(
        "--config", default="surprise_pen", help="a shipped config's name, or a TOML file"
    )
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
    if getattr(args, "config", None) is not None:  # a shipped config's name, or a file
        from curio.config import find_config

        try:
            args.config = str(find_config(args.config))
        except ValueError as err:
            print(f"curio {args.command}: {err}", file=sys.stderr)
            return 2
    from curio import compile_cache

    compile_cache.enable(disabled=args.no_compile_cache)
    try:
        return args.run(args)
    except ModuleNotFoundError as err:
        needs = _NEEDS.get((err.name or "").split(".")[0])
        if needs is None:
            raise
        print(f"curio {args.command}: {err.name} is not installed; {needs}", file=sys.stderr)
        return 2


# what to install for a module that an optional part of curio needs
_NEEDS = {
    "brax": "pip install curio-robot installs it (or: pip install 'brax>=0.14,<0.15')",
    "serial": "pip install 'curio-robot[robot]'",
    "cv2": "pip install 'curio-robot[robot]'",
    "numba": "pip install 'curio-robot[replay]'",
}


if __name__ == "__main__":
    sys.exit(main())
