"""Time `FastHorde` steps at several windows, paired: the hordes stepped in turn in one process.

Runs of `bench_horde.py`, one horde a process, vary on a shared VM by as much as a window
changes the step. Here two or more `FastHorde`s of the same questions, each with its own window,
are built in one process and stepped one after the other on `bench_horde.py`'s features, the
order alternating step by step, after 2·W + 10 steps of warm-up (every slice rewritten at least
twice). The figure is each window's median step and the median of its step-by-step differences
against the first window's, in milliseconds.

Usage:
  python scripts/bench_horde_windows.py --gvfs 100000 --features 1600 --active 100 --windows 32,48
  python scripts/bench_horde_windows.py --gvfs 6000 --features 6065 --active 457 --windows 64,96,48
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from bench_horde import _pool, _spec, command_line, machine, step_inputs

from curio import memory
from curio.core.fast_horde import FastHorde


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gvfs", type=int, required=True)
    p.add_argument("--features", type=int, required=True)
    p.add_argument("--active", type=int, required=True)
    p.add_argument("--windows", required=True, help="comma-separated windows, the first the base")
    p.add_argument("--steps", type=int, default=200, help="timed steps of each horde")
    p.add_argument(
        "--hold-memory",
        action="store_true",
        help="keep freed memory (curio.memory), as a robot does",
    )
    args = p.parse_args(argv)
    try:
        windows = [int(w) for w in args.windows.split(",")]
    except ValueError:
        p.error(f"--windows: expected comma-separated ints, got {args.windows!r}")
    if len(windows) < 2 or min(windows) < 1:
        p.error(f"--windows: expected two or more windows >= 1, got {args.windows!r}")
    if args.steps < 1:
        p.error(f"--steps: expected at least 1, got {args.steps}")
    if args.hold_memory and not memory.held() and not memory.hold_freed_memory():
        p.error("--hold-memory: this C library has no glibc mallopt")
    print(f"machine: {machine()}")
    print(f"command: {command_line()}", flush=True)

    n, m = args.features, args.active
    spec = _spec(n, m, args.gvfs)
    idx = jnp.asarray(_pool(n, m)[0])  # the features bench_horde.py steps on

    def call(step, state, t):
        state, info = step(state, **step_inputs(idx, t))
        info.delta.block_until_ready()
        return state

    runs = {}
    for w in windows:
        fast = FastHorde(spec, window=w)
        step = jax.jit(fast.update, donate_argnums=0)
        start = time.perf_counter()
        state = call(step, fast.init(), 0)
        print(f"W = {w}: first step (compile) {time.perf_counter() - start:.1f} s", flush=True)
        runs[w] = [step, state, []]
    warm = 2 * max(windows) + 10
    for t in range(1, warm + args.steps):
        for w in windows if t % 2 else windows[::-1]:
            run = runs[w]
            start = time.perf_counter()
            run[1] = call(run[0], run[1], t)
            if t >= warm:
                run[2].append((time.perf_counter() - start) * 1e3)
    base = np.array(runs[windows[0]][2])
    print(f"\n{args.gvfs} GVFs x {n} features ({m} active), {args.steps} steps each, in turn")
    print(f"| W | median (ms) | p99 (ms) | paired difference against W = {windows[0]} (ms) |")
    print("|---:|---:|---:|---:|")
    for w, run in runs.items():
        diff = float(np.median(np.array(run[2]) - base))
        print(
            f"| {w} | {statistics.median(run[2]):.2f} | {np.percentile(run[2], 99):.2f} "
            f"| {diff:+.2f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
