"""The `curio replay` command: rerun learners over a robot log far faster than real time.

Only argparse and the standard library at the top: the replay (`curio.experiments.replay`) is
imported when it runs.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser"]


def add_parser(sub) -> argparse.ArgumentParser:
    """Add the `replay` sub-command to `sub`."""
    p = sub.add_parser(
        "replay",
        help="rerun the learners over a robot log (or a simulated one) under lax.scan",
        description=(
            "Rerun the GVFs over a log's experience. By default the agent's own GVFs, rebuilt "
            "from the log's config, whose δ is checked against the logged δ; with --gvfs N, "
            "about N new questions (every signal × every action's policy × time scales) "
            "learned with the fast horde."
        ),
    )
    p.add_argument(
        "log", nargs="?", help="a log directory (`curio robot --out DIR` writes DIR/log)"
    )
    p.add_argument(
        "--simulate",
        type=int,
        metavar="STEPS",
        help="first write a log of seed A's agent in the simulated pen, STEPS cycles, to LOG",
    )
    p.add_argument("--gvfs", type=int, metavar="N", help="replay about N new GVFs instead")
    p.add_argument("--window", type=int, help="the fast horde's window (--gvfs; default its own)")
    p.add_argument("--chunk", type=int, default=8192, help="transitions per lax.scan call")
    p.add_argument(
        "--engine",
        choices=("auto", "compiled", "scan", "exact"),
        default="auto",
        help="how the agent's GVFs (or a --gvfs horde of <= 64) are stepped: 'exact' is "
        "Horde.update itself, δ bit for bit the robot's; 'scan' the same arithmetic in fewer XLA "
        "operations; 'compiled' a Numba loop (curio-robot[replay]); 'auto' compiled if Numba is "
        "installed, else scan (default)",
    )
    p.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    p.set_defaults(run=_run)
    return p


def _run(args: argparse.Namespace) -> int:
    import os

    try:
        affinity = os.sched_getaffinity(0)
    except (AttributeError, OSError):
        affinity = None
    try:
        return _replay(args)
    finally:  # the calling thread's CPUs as they were (threads JAX started meanwhile keep theirs)
        if affinity is not None:
            os.sched_setaffinity(0, affinity)


def _replay(args: argparse.Namespace) -> int:
    import json
    import os
    import pathlib

    if args.log is None:
        print("curio replay: give a log directory", file=sys.stderr)
        return 2
    if args.gvfs is not None and args.gvfs < 1:
        print(f"curio replay: --gvfs must be >= 1, got {args.gvfs}", file=sys.stderr)
        return 2
    if args.chunk < 1 or (args.window is not None and args.window < 1):
        print("curio replay: --chunk and --window must be >= 1", file=sys.stderr)
        return 2
    log_dir = pathlib.Path(args.log)
    if args.simulate is not None:
        if args.simulate < 2:
            print("curio replay: --simulate needs at least 2 steps", file=sys.stderr)
            return 2
        if log_dir.exists() and any(log_dir.iterdir()):
            print(
                f"curio replay: {log_dir} is not empty; --simulate writes a new log",
                file=sys.stderr,
            )
            return 2

    if args.gvfs is None or args.gvfs <= 64:
        # a few GVFs take a few microseconds a step: XLA's hand-offs between threads cost more
        # than they save, and one core replays them faster (measured 3,200× → 5,100× real time
        # for seed A's two GVFs on a 2-core Xeon). Set before JAX starts its threads.
        try:
            os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        except (AttributeError, OSError):
            pass

    import jax

    from curio.core import horde
    from curio.core.fast_horde import FastHorde
    from curio.experiments import replay

    if args.simulate is not None:
        print(f"curio replay: simulating {args.simulate} cycles of the pen into {log_dir} ...")
        replay.simulate_log(log_dir, steps=args.simulate)
    try:
        tr = replay.load_transitions(log_dir)
    except ValueError as err:
        print(f"curio replay: {err}", file=sys.stderr)
        return 2

    if args.gvfs is None:
        from curio import log as robot_log
        from curio.agents.surprise import SurpriseAgent, agent_config

        meta = robot_log.read(log_dir).meta
        try:
            config = agent_config(meta["config_text"], f"{log_dir}/meta.json")
        except (KeyError, ValueError) as err:
            print(f"curio replay: the log's config: {err}", file=sys.stderr)
            return 2
        agent = SurpriseAgent(config)
        h, pi, what = agent.horde, agent.pi, "the agent's GVFs"
    else:
        spec, pi = replay.wide_spec(tr, args.gvfs)
        h = FastHorde(spec, window=args.window) if len(spec.questions) > 64 else horde.Horde(spec)
        what = f"{len(spec.questions)} GVFs ({type(h).__name__})"

    print(
        f"curio replay: {len(tr) - 1} transitions ({(len(tr) - 1) * tr.dt / 60:.1f} min at "
        f"{tr.dt * 1e3:.0f} ms), {tr.skipped} skipped; {what}"
    )
    for line in tr.lost:  # what the log lost, by cycle range: never a silent difference
        print(f"  the log: {line}")
    if tr.check_until is not None:
        print(
            f"  δ is checked over the first {tr.check_until} rows only: after a gap the robot "
            "had learned from cycles the log lost"
        )

    def progress(done, total):
        print(f"\r  {done}/{total} transitions", end="", file=sys.stderr, flush=True)

    try:
        result = replay.replay(
            tr,
            h,
            pi,
            chunk=args.chunk,
            keep_delta=args.gvfs is None,
            engine=args.engine,
            progress=progress,
        )
    except ValueError as err:
        print(f"\ncurio replay: {err}", file=sys.stderr)
        return 2
    print(file=sys.stderr)
    steps_s = result.steps / result.seconds
    figures = {
        "log": str(log_dir),
        "transitions": result.steps,
        "skipped": tr.skipped,
        "gvfs": h.num_gvfs,
        "seconds": result.seconds,
        "compile_seconds": result.compile_seconds,
        "steps_per_second": steps_s,
        "gvf_updates_per_second": steps_s * h.num_gvfs,
        "real_time_factor": result.real_time_factor,
        "max_delta_error": result.max_delta_error,
        "device": str(jax.devices()[0]),
        "cpus": os.cpu_count(),
    }
    print(
        f"  {result.seconds:.3f} s ({result.compile_seconds:.1f} s compiling first): "
        f"{steps_s:,.0f} steps/s, {steps_s * h.num_gvfs:,.0f} GVF updates/s, "
        f"{result.real_time_factor:,.0f}× real time"
    )
    if result.max_delta_error is not None:
        print(f"  replayed δ against the logged δ: max |difference| {result.max_delta_error:.3g}")
    if args.gvfs is None:
        z = result.last.z
        for name, value in zip(h.names, z.tolist(), strict=True):
            print(f"  {name}: final Z {value:.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=2)
    return 0
