"""Steps per second of the simulated worlds, rendering included, under vmap and lax.scan.

For each world (the pen with its 120×160 colour camera, the rooms with their 64×64 grey one)
and each number of worlds, one jitted call scans `--steps` steps of all the worlds under random
Drive Direct commands, reading every byte of every frame so that no rendering is optimised away;
the figure is worlds × steps / seconds, the median of `--repeats` calls after a warm-up call
that compiles.

Each world is also timed, in the same run, with a naive raycaster in place of its camera: one
ray per pixel (H·W rays, not W), each against every wall, the nearest found by a reduction over
the walls, then the pixel's colour; the same frames (checked), the same physics. The table gives
the ratio, which varies less with the machine's load than the steps per second do.

A frame is read (`--read`) as its largest byte (`max`, the default: a byte-wise reduction that
costs the consumer little) or as the uint32 sum of its bytes (`sum`: the reader of the first
rows in BENCHMARKS.md, which on a CPU costs more than rendering the frame).

Usage:
  python scripts/bench_envs.py [--worlds 1,64,1024] [--steps 100] [--markdown BENCHMARKS.md]
  python scripts/bench_envs.py --tiny-camera     # the same worlds with 2×2 frames
  python scripts/bench_envs.py --read sum        # every frame summed, as the first rows were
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
from bench_horde import command_line, heading, machine

from curio import envs
from curio.envs import camera as cam


def naive_render(camera: cam.Camera, pose, walls: cam.WallSet) -> jax.Array:
    """`camera.render`'s frame by one ray per pixel, each against every wall, uint8 [H, W, C].

    The textbook raycaster that `camera.render` improves on: pixel (y, c) casts column c's ray
    (walls are vertical, so every row of a column casts the same one), the nearest wall is a
    reduction over the [H·W, K] pairs, and the pixel is the wall's colour if its row lies in the
    wall's strip, else the row's ceiling or floor colour.
    """
    h, w, f = camera.height, camera.width, camera.focal_length
    offset = np.arctan((w / 2 - np.arange(w) - 0.5) / f)  # [W]
    angle = pose[2] + jnp.asarray(np.tile(offset, h), jnp.float32)  # [H·W], row-major
    dx, dy = jnp.cos(angle)[:, None], jnp.sin(angle)[:, None]
    x0, y0, x1, y1 = (walls.segments[None, :, i] for i in range(4))  # [1, K]
    ex, ey, wx, wy = x1 - x0, y1 - y0, x0 - pose[0], y0 - pose[1]
    denom = dx * ey - dy * ex
    safe = jnp.where(denom == 0, 1.0, denom)
    t, s = (wx * ey - wy * ex) / safe, (wx * dy - wy * dx) / safe
    t = jnp.where((denom != 0) & (t > 1e-9) & (s >= 0) & (s <= 1), t, jnp.inf)  # [H·W, K]
    wall = jnp.argmin(t, axis=1)
    distance = jnp.min(t, axis=1)
    u = jnp.take_along_axis(s, wall[:, None], axis=1)[:, 0] * jnp.hypot(ex, ey)[0, wall]
    seen = distance <= camera.max_distance
    d = jnp.where(seen, distance, 0.0)
    cos_off = jnp.asarray(np.tile(np.cos(offset), h), jnp.float32)
    inverse = jnp.where(seen, 1 / jnp.where(seen, d * cos_off, 1.0), 0.0)
    top = h / 2 - f * (camera.wall_height - camera.camera_height) * inverse
    bottom = h / 2 + f * camera.camera_height * inverse
    phase = u / walls.stripe[wall]
    shade = jnp.where(phase - jnp.floor(phase) < 0.5, 1.0, 0.75) / (1 + camera.attenuation * d)
    rgb = walls.colors[wall] * shade[:, None]
    if camera.channels == 1:
        luma = jnp.asarray([0.299, 0.587, 0.114], jnp.float32)
        rgb = jnp.sum(rgb * luma, axis=1, keepdims=True)
    wall_px = jnp.round(255 * jnp.clip(rgb, 0, 1)).astype(jnp.uint8)  # [H·W, C]
    # each row's ceiling or floor colour, per pixel (`camera.render`'s docstring)
    below = np.repeat(np.arange(h) + 0.5 - h / 2, w)  # [H·W], > 0 below the horizon
    with np.errstate(divide="ignore"):
        seen_at = np.where(
            below > 0,
            camera.camera_height * f / below,
            (camera.wall_height - camera.camera_height) * f / -below,
        )
    seen_at = np.where(below == 0, camera.max_distance, np.minimum(seen_at, camera.max_distance))
    floor, ceiling = np.array(camera.floor_color), np.array(camera.ceiling_color)
    sky = (
        np.where(
            (below > 0)[:, None],
            floor,
            np.where((below < 0)[:, None], ceiling, (floor + ceiling) / 2),
        )
        / (1 + camera.attenuation * seen_at)[:, None]
    )
    sky = jnp.asarray(sky, jnp.float32)
    if camera.channels == 1:
        sky = jnp.sum(sky * jnp.asarray([0.299, 0.587, 0.114], jnp.float32), axis=1, keepdims=True)
    sky = jnp.round(255 * jnp.clip(sky, 0, 1)).astype(jnp.uint8)
    rows = jnp.asarray(np.repeat(np.arange(h) + 0.5, w), jnp.float32)
    on_wall = (rows >= top) & (rows < bottom)
    return jnp.where(on_wall[:, None], wall_px, sky).reshape(h, w, camera.channels)


def naive(env: envs.CreateWorld) -> envs.CreateWorld:
    """The same world, its camera drawn by `naive_render`."""

    class Naive(type(env)):
        def _render(self, pose):
            return naive_render(self.camera, pose, self._walls)

    twin = Naive.__new__(Naive)
    twin.__dict__.update(env.__dict__)
    return twin


def check_frames(env, twin) -> int:
    """How many pixels of 256 frames from random poses differ between the two worlds' cameras."""
    keys = jax.random.split(jax.random.PRNGKey(2), 256)
    poses = jax.vmap(env.reset)(keys).pipeline_state.pose
    a = jax.jit(jax.vmap(env._render))(poses)
    b = jax.jit(jax.vmap(twin._render))(poses)
    return int(jnp.sum(a != b))


def read_frames(images, read: str):
    """Every byte of a batch of frames [N, H, W, C], reduced to one uint32."""
    if read == "sum":
        return jnp.sum(images, dtype=jnp.uint32)
    return jnp.max(images.reshape(images.shape[0], -1), axis=1).astype(jnp.uint32).sum()


def steps_per_second(env, worlds: int, steps: int, repeats: int, read: str = "max") -> float:
    def run(keys, commands):
        state = jax.vmap(env.reset)(keys)

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            # every frame is read, so no step's rendering can be optimised away
            frames = read_frames(s.obs["image"], read)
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
        "--read",
        choices=("max", "sum"),
        default="max",
        help="how each frame is read: its largest byte, or the uint32 sum of its bytes",
    )
    parser.add_argument(
        "--naive-steps",
        type=int,
        default=10,
        help="steps per timed call of the naive raycaster (it is slow)",
    )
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

    command = command_line()
    print(f"machine: {machine()}")
    print(f"command: {command}")
    if args.tiny_camera:
        tiny = envs.Camera(height=2, width=2, channels=1)
        worlds = {"pen (2×2×1)": envs.Pen(camera=tiny), "rooms (2×2×1)": envs.Rooms(camera=tiny)}
    else:
        worlds = {"pen (120×160×3)": envs.Pen(), "rooms (64×64×1)": envs.Rooms()}
    rows = []
    for name, env in worlds.items():
        twin = naive(env)
        differ = check_frames(env, twin)
        if differ:
            raise SystemExit(f"{name}: the naive raycaster's frames differ in {differ} pixels")
        cells = []
        for n in counts:
            sps = steps_per_second(env, n, args.steps, args.repeats, args.read)
            ref = steps_per_second(twin, n, args.naive_steps, args.repeats, args.read)
            print(
                f"{name:<18} {n:>5} worlds: {sps:>12,.0f} steps/s; naive raycaster "
                f"{ref:>10,.0f} steps/s; ratio {sps / ref:6.1f}",
                flush=True,
            )
            cells.append(f"{sps:,.0f} ({sps / ref:.1f}×)")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    head = "| world | " + " | ".join(f"{n} worlds (steps/s)" for n in counts) + " |\n"
    head += "|---|" + "---:|" * len(counts) + "\n"
    text = head + "\n".join(rows) + "\n"
    text += f"\n(×: against the naive raycaster in the same run; frames read: {args.read})\n"
    print()
    print(text)
    if args.markdown:
        with open(args.markdown, "a") as f:
            f.write(heading("World steps", command) + "\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
