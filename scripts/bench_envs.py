"""Steps per second of the simulated worlds, rendering included, under vmap and lax.scan.

For each world (the pen with its 120×160 colour camera, the rooms with their 64×64 grey one)
and each number of worlds, one jitted call scans `--steps` steps of all the worlds under random
Drive Direct commands, summing every frame so that no rendering is optimised away; the figure
is worlds × steps / seconds, the median of `--repeats` calls after a warm-up call that compiles.

Usage:
  python scripts/bench_envs.py [--worlds 1,64,1024] [--steps 100] [--markdown BENCHMARKS.md]
  python scripts/bench_envs.py --tiny-camera     # the same worlds with 2×2 frames
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(__file__))
from bench_horde import heading, machine

from curio import envs


def steps_per_second(env, worlds: int, steps: int, repeats: int) -> float:
    def run(keys, commands):
        state = jax.vmap(env.reset)(keys)

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            # every frame is read, so no step's rendering can be optimised away
            frames = jnp.sum(s.obs["image"], dtype=jnp.uint32)
            return s, (frames, s.obs["current"])

        state, (frames, current) = jax.lax.scan(body, state, commands)
        return frames.sum() + current.sum()

    run = jax.jit(run)
    keys = jax.random.split(jax.random.PRNGKey(0), worlds)
    commands = jax.random.uniform(
        jax.random.PRNGKey(1), (steps, worlds, 2), minval=-0.5, maxval=0.5
    )
    run(keys, commands).block_until_ready()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run(keys, commands).block_until_ready()
        times.append(time.perf_counter() - start)
    return worlds * steps / statistics.median(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", default="1,64,1024", help="comma-separated world counts")
    parser.add_argument("--steps", type=int, default=100, help="steps per timed call")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls (median)")
    parser.add_argument("--markdown", metavar="FILE", help="append the table to FILE")
    parser.add_argument(
        "--tiny-camera",
        action="store_true",
        help="render 2×2 frames instead, to see what the rest of a step costs",
    )
    args = parser.parse_args(argv)
    try:
        counts = [int(w) for w in args.worlds.split(",") if w]
    except ValueError:
        parser.error(f"--worlds: expected comma-separated integers, got {args.worlds!r}")
    if not counts or min(counts) < 1 or args.steps < 1 or args.repeats < 1:
        parser.error("--worlds, --steps and --repeats must be positive")

    command = "python " + " ".join([os.path.relpath(sys.argv[0]), *sys.argv[1:]])
    print(f"machine: {machine()}")
    print(f"command: {command}")
    if args.tiny_camera:
        tiny = envs.Camera(height=2, width=2, channels=1)
        worlds = {"pen (2×2×1)": envs.Pen(camera=tiny), "rooms (2×2×1)": envs.Rooms(camera=tiny)}
    else:
        worlds = {"pen (120×160×3)": envs.Pen(), "rooms (64×64×1)": envs.Rooms()}
    rows = []
    for name, env in worlds.items():
        cells = []
        for n in counts:
            sps = steps_per_second(env, n, args.steps, args.repeats)
            print(f"{name:<18} {n:>5} worlds: {sps:>12,.0f} steps/s", flush=True)
            cells.append(f"{sps:,.0f}")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    head = "| world | " + " | ".join(f"{n} worlds (steps/s)" for n in counts) + " |\n"
    head += "|---|" + "---:|" * len(counts) + "\n"
    text = head + "\n".join(rows) + "\n"
    print()
    print(text)
    if args.markdown:
        with open(args.markdown, "a") as f:
            f.write(heading("World steps", command) + "\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
