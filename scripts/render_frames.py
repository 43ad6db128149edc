"""Pictures of the worlds: what the robot sees, and a top-down map with a trajectory.

Writes, for the pen and the rooms, `<world>_view.png` (a strip of camera frames along the
trajectory) and `<world>_map.png` (the walls, the rooms and the path of a robot driven by the
paper's non-reactive behaviour), into `--out` (default docs/images).

Usage:
  python scripts/render_frames.py [--out docs/images] [--steps 3000] [--seed 0]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

from curio import envs
from curio.core import behavior

# the five actions of seed A as Drive Direct wheel speeds [left, right], m/s
_WHEELS = jnp.array([[0.2, 0.2], [-0.2, -0.2], [0.0, 0.0], [0.15, -0.15], [-0.15, 0.15]])


def roll_out(env, key, steps: int):
    """The non-reactive behaviour driving the world: the states at every step."""

    def body(carry, k):
        state, bs = carry
        k_act, _ = jax.random.split(k)
        bs, out = behavior.nonreactive_step(k_act, bs, state.obs["bump"])
        state = env.step(state, _WHEELS[out.action])
        return (state, bs), state

    state = env.reset(key)
    keys = jax.random.split(key, steps)
    return jax.jit(lambda s: jax.lax.scan(body, (s, behavior.nonreactive_init()), keys)[1])(state)


def draw(env, name: str, states, out: pathlib.Path) -> list[pathlib.Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    poses = np.asarray(states.pipeline_state.pose)
    images = np.asarray(states.obs["image"])
    picks = np.linspace(0, len(images) - 1, 6).astype(int)
    fig, axes = plt.subplots(1, len(picks), figsize=(2.4 * len(picks), 2.2))
    for ax, i in zip(axes, picks, strict=True):
        frame = images[i]
        ax.imshow(frame[..., 0] if frame.shape[-1] == 1 else frame, cmap="gray", vmin=0, vmax=255)
        ax.set_title(f"step {i}", fontsize=8)
        ax.axis("off")
    fig.suptitle(f"{name}: what the robot sees", fontsize=10)
    fig.tight_layout()
    view = out / f"{name}_view.png"
    fig.savefig(view, dpi=100)
    plt.close(fig)

    width, height = env.layout.size
    fig, ax = plt.subplots(figsize=(min(14, 4.5 + 3 * width / max(height, 1e-6)), 4))
    walls = env.layout.walls
    for (x0, y0, x1, y1), color in zip(walls.segments, walls.colors, strict=True):
        ax.plot([x0, x1], [y0, y1], color=color, lw=3)
    ax.plot([], [], color="grey", lw=3, label="walls (colour as the camera sees them)")
    for k, (x0, y0, x1, y1) in enumerate(env.layout.rooms):
        label = "a room's area (entering it counts)" if k == 0 else None
        ax.add_patch(
            plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", color="grey", label=label)
        )
        ax.text((x0 + x1) / 2, (y0 + y1) / 2, f"room {k}", ha="center", fontsize=8)
    ax.plot(poses[:, 0], poses[:, 1], lw=0.8, color="black", label="the robot's path")
    ax.plot(*poses[0, :2], "go", label="start")
    ax.plot(*poses[-1, :2], "rs", label="end")
    ax.set_aspect("equal")
    ax.set(xlabel="x (m)", ylabel="y (m)")
    seconds = len(poses) * env.dt
    ax.set_title(
        f"{name} from above: {len(poses)} steps ({seconds:.0f} s) of the non-reactive behaviour",
        fontsize=10,
    )
    # beside the map, not over it: every corner of these maps is a wall
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    top = out / f"{name}_map.png"
    fig.savefig(top, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return [view, top]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="docs/images", help="directory for the PNGs")
    parser.add_argument("--steps", type=int, default=3000, help="steps of each roll-out")
    parser.add_argument("--seed", type=int, default=0, help="the worlds' key")
    args = parser.parse_args(argv)
    if args.steps < 6:
        parser.error("--steps must be at least 6")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    key = jax.random.PRNGKey(args.seed)
    for name, env in (("pen", envs.Pen()), ("rooms", envs.Rooms(fixed_start=True))):
        for path in draw(env, name, roll_out(env, key, args.steps), out):
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
