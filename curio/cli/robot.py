"""`curio robot`: seed A's surprise agent (or seed B's curious one, `--agent rooms`) on an iRobot
Create, a Create 2, or the fake Create.

The argument parsing and the exit codes; the run itself is `curio.robot.session.run`. Only
argparse and the standard library (and curio's standard-library-only `robot.faults` and
`robot.session`) are imported here; the robot shell, JAX and the agent are imported when the
command runs.
"""

from __future__ import annotations

import argparse
import math
import sys

from curio.robot.session import AGENTS, DEFAULT_CONFIGS, FAULT_KINDS, SAFETY_KINDS, run

__all__ = ["add_parser"]


def _faults(text: str | None) -> list[str] | str:
    if text is None or text == "":
        return []
    if text == "all":
        return "all"
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    unknown = [k for k in kinds if k not in FAULT_KINDS + SAFETY_KINDS]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"unknown fault kind(s) {unknown}; allowed: "
            f"{', '.join(FAULT_KINDS + SAFETY_KINDS)} or all"
        )
    return kinds


def _duration(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add `robot` to the `curio` command's sub-commands."""
    p = subparsers.add_parser(
        "robot",
        help="run seed A's surprise agent on a Create, a Create 2 or the fake Create",
        description=(
            "Run the jitted surprise agent on a 30 ms loop with a watchdog, logging every "
            "cycle. --port fake starts the byte-accurate fake Create on a pseudo-terminal. "
            "--teleop drives from the keyboard instead and records seed B's demonstrations."
        ),
    )
    p.add_argument(
        "--port",
        required=True,
        help="serial device (/dev/ttyUSB0), any pyserial URL, or 'fake'",
    )
    p.add_argument(
        "--model",
        choices=("create1", "create2"),
        default="create2",
        help="iRobot Create (57600 baud) or Create 2 (115200 baud); default create2",
    )
    p.add_argument(
        "--camera",
        default=None,
        help="V4L2 index (0), a path or URL OpenCV opens, or 'fake' (the fake Create's); "
        "default 'fake' with --port fake, else 0",
    )
    p.add_argument(
        "--agent",
        choices=AGENTS,
        default="surprise",
        help="seed A's surprise agent (default), or rooms: seed B's curious DQN, learning on a "
        "thread beside the loop (with --port fake the fake Create drives in the rooms world)",
    )
    p.add_argument(
        "--run",
        dest="run_dir",  # `run` is the sub-command's handler
        default=None,
        metavar="RUNDIR",
        help="with --agent rooms: a `curio rooms` run directory whose pre-trained networks "
        "(checkpoints step 0) the agent starts from (default: fresh networks)",
    )
    p.add_argument(
        "--config",
        default=None,
        help="TOML file ([agent] and [robot]; [learner] too for rooms); default "
        + ", ".join(f"{v} for {k}" for k, v in DEFAULT_CONFIGS.items()),
    )
    p.add_argument(
        "--duration", type=_duration, default=None, help="seconds to run (default: until Ctrl-C)"
    )
    p.add_argument(
        "--faults",
        type=_faults,
        default=[],
        help="faults the fake injects over the run (only with --port fake): a comma list of "
        f"{', '.join(FAULT_KINDS + SAFETY_KINDS)}, or all (all but the last two, which drop "
        "the OI to Passive for the rest of the run)",
    )
    p.add_argument("--out", default="runs/robot", help="directory for logs, checkpoints, metrics")
    p.add_argument(
        "--overwrite", action="store_true", help="replace a run already in --out (else refused)"
    )
    p.add_argument("--quiet", action="store_true", help="no live view")
    p.add_argument(
        "--teleop",
        action="store_true",
        help="drive from the keyboard instead of the agent (q/a left wheel up/down, e/d right, "
        "space stop, x end) and record seed B's demonstrations in OUT/demo",
    )
    p.set_defaults(run=_run)
    return p


def _run(args: argparse.Namespace) -> int:
    try:
        return run(
            port=args.port,
            model=args.model,
            camera=args.camera,
            config_path=args.config,
            duration=args.duration,
            faults=args.faults,
            out=args.out,
            overwrite=args.overwrite,
            view=not args.quiet,
            teleop=args.teleop,
            agent=args.agent,
            run_dir=args.run_dir,
        )
    except ValueError as err:
        print(f"curio robot: {err}", file=sys.stderr)
        return 2
    except (RuntimeError, OSError) as err:  # no camera, no serial port, no first frame
        print(f"curio robot: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # Ctrl-C before the loop ran (it handles its own): one line
        print("\ncurio robot: interrupted; the wheels are stopped", file=sys.stderr)
        return 130
