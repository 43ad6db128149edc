"""`curio rooms`: seed B's prediction-error curiosity in the corridor with six rooms.

Only argparse and the standard library at the top: the experiment (`curio.experiments.rooms`)
is imported when it runs.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

__all__ = ["add_parser"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `rooms` sub-command to `subparsers`."""
    parser = subparsers.add_parser(
        "rooms",
        help="seed B's curiosity experiment: rooms entered off a corridor",
        description=(
            "Demonstrations, imitation and autoencoder pre-training, Q-learning on the "
            "prediction-error reward, and 16 evaluation runs per policy counting the rooms "
            "entered of 6. With --teleop, drive the simulated robot from the keyboard instead "
            "and record a demonstration .npz."
        ),
    )
    parser.add_argument("--config", default="configs/curious_rooms.toml", help="TOML file")
    parser.add_argument("--out", default="runs/rooms", help="run directory")
    parser.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="with --seeds: keep the seeds an earlier run into --out finished, run the rest",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="run seeds SEED … SEED+N−1 in turn (SEED: the config's), each into OUT/seed_S/, "
        "and summarise their spread in OUT/metrics.json and OUT/rooms_seeds.png",
    )
    parser.add_argument(
        "--teleop",
        metavar="FILE.npz",
        help="keyboard tele-operation (q/a left wheel up/down, e/d right, x quit): record here",
    )
    parser.add_argument(
        "--teleop-decisions", type=int, default=2000, help="most decisions to record"
    )
    parser.set_defaults(run=_run)
    return parser


def _run(args: argparse.Namespace) -> int:
    from curio.experiments import rooms

    try:
        config = rooms.load_config(args.config)
    except ValueError as err:
        print(f"curio rooms: {err}", file=sys.stderr)
        return 2
    if args.teleop:
        target = pathlib.Path(args.teleop)
        if target.exists() and not args.overwrite:
            print(f"curio rooms: {target} exists; use --overwrite to replace it", file=sys.stderr)
            return 2
        n = rooms.teleop(target, decisions=args.teleop_decisions, config=config)
        print(f"recorded {n} decisions in {target}" if n else "nothing recorded")
        return 0
    if args.seeds < 1:
        print(f"curio rooms: --seeds must be at least 1, got {args.seeds}", file=sys.stderr)
        return 2
    if args.resume and args.seeds == 1:
        print("curio rooms: --resume is for --seeds N (N > 1)", file=sys.stderr)
        return 2
    ev = config.evaluation
    print(
        f"Seed B's rooms experiment: policies {', '.join(ev.policies)}; {ev.runs} runs of "
        f"{ev.seconds:.0f} s each"
        + (f"; seeds {config.seed}–{config.seed + args.seeds - 1}" if args.seeds > 1 else "")
    )
    common = dict(
        overwrite=args.overwrite,
        config_text=pathlib.Path(args.config).read_text(),
        progress=not args.quiet,
    )
    try:
        if args.seeds > 1:
            summary = rooms.run_seeds(config, args.out, args.seeds, resume=args.resume, **common)
        else:
            metrics = rooms.run(config, args.out, **common)
    except ValueError as err:
        print(f"curio rooms: {err}", file=sys.stderr)
        return 2
    if args.seeds > 1:
        return _print_seeds(args, summary)
    seconds = metrics["rooms_while_learning_seconds"]
    print(
        f"  {'policy':<20} {'rooms of 6':>12} {'p vs random':>12}   while learning "
        f"({config.curiosity.runs} runs of {seconds:.0f} s)"
    )
    for name, m in metrics["rooms"].items():
        line = f"  {name:<20} {m['mean']:5.2f} ± {m['sd']:4.2f} {m['p_value_vs_random']:12.3g}"
        learning = metrics["rooms_while_learning"].get(name)
        if learning and learning["runs"]:
            line += f"   {learning['mean']:5.2f} ± {learning['sd']:4.2f}"
            if learning["p_value_vs_random"] is not None:
                line += f" (p {learning['p_value_vs_random']:.3g})"
        print(line)
    print(f"Random rate {metrics['random_rate']:.3f}; paper's M = 4.75 of 6")
    print(f"Figures and metrics in {args.out}; {metrics['timings_s']['total']:.0f} s")
    return 0


def _print_seeds(args: argparse.Namespace, summary: dict) -> int:
    n = len(summary["seeds"])
    print(
        f"  {'policy':<20} {'rooms of 6, mean ± sd over seeds [min, max]':>44}   "
        f"seeds ≥ M   while learning"
    )
    for name, m in summary["rooms"].items():
        line = (
            f"  {name:<20} {m['mean']:13.2f} ± {m['sd']:4.2f} [{m['min']:4.2f}, {m['max']:4.2f}]"
            f"{'':>13} {m['seeds_reaching_paper_M']:>3}/{n}"
        )
        learning = summary["rooms_while_learning"].get(name)
        if learning:
            line += (
                f"   {learning['mean']:4.2f} ± {learning['sd']:4.2f} "
                f"({learning['seeds_reaching_paper_M']}/{n} ≥ M)"
            )
        print(line)
    print(f"Paper's M = {summary['paper_M']} of 6; one dot a seed in {args.out}/rooms_seeds.png")
    print(f"Each seed's run in {args.out}/seed_S/; {summary['timings_s']['total']:.0f} s")
    return 0
