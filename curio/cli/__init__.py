"""The `curio` command: argument parsing and the glue that hands each sub-command to the library.

One module a command, each with `add_parser(subparsers)` that adds its sub-command and sets the
function that runs it (`args.run(args) -> exit code`):

- `known_answers`: `curio known-answers`, GTD(λ) and TD(λ) on problems with known answers;
- `surprise`: `curio surprise`, seed A's experiment in the simulated pen;
- `log`: `curio log check|repair`, a robot log's losses;
- `rooms`: `curio rooms`, seed B's experiment in the corridor with six rooms;
- `robot`: `curio robot`, seed A's agent (or the keyboard) on a Create or the fake Create;
- `replay`: `curio replay`, the learners rerun over a robot log.

This package sits on top of every other (`tests/test_layers.py`): it may import all of curio,
and nothing in curio imports it. Each command module imports only the standard library (and
curio's own light modules) at its top, so `curio --help` loads no JAX or NumPy; the library is
imported when a command runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys

import curio

__all__ = ["build_parser", "main"]

# the command modules, in the order `curio --help` lists their sub-commands
COMMANDS = (
    "curio.cli.known_answers",
    "curio.cli.surprise",
    "curio.cli.log",
    "curio.cli.rooms",
    "curio.cli.robot",
    "curio.cli.replay",
)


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
    for module in COMMANDS:
        importlib.import_module(module).add_parser(sub)
    return parser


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
    from curio.interrupts import Interrupts

    try:
        with Interrupts():  # Ctrl-C and SIGTERM interrupt, even inside a garbage collection
            compile_cache.enable(disabled=args.no_compile_cache)  # imports jax: seconds
            return args.run(args)
    except KeyboardInterrupt:  # Ctrl-C: one line, not the traceback of whatever it stopped
        print(
            f"\ncurio {args.command}: interrupted{_AFTER_CTRL_C.get(args.command, '')}",
            file=sys.stderr,
        )
        return 130
    except ModuleNotFoundError as err:
        needs = _NEEDS.get((err.name or "").split(".")[0])
        if needs is None:
            raise
        print(f"curio {args.command}: {err.name} is not installed; {needs}", file=sys.stderr)
        return 2


# what a command interrupted by Ctrl-C keeps (`curio robot` says its own: the wheels stopped)
_AFTER_CTRL_C = {
    "surprise": "; what was checkpointed is kept, and --resume continues from it",
}

# what to install for a module that an optional part of curio needs
_NEEDS = {
    "serial": "pip install 'curio-robot[robot]'",
    "cv2": "pip install 'curio-robot[robot]'",
    "numba": "pip install 'curio-robot[replay]'",
}
