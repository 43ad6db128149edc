"""Tele-operation on the robot shell: drive the Create from the keyboard, record demonstrations.

Seed B pre-trains its Q-network on people driving the robot ("we programmed the robot to be
human controlled"). `curio robot --teleop` runs the robot shell as it runs an agent (the link,
the camera, the watchdog, the 30 ms loop and its crash-safe log), with the keyboard in the
agent's place, and records what seed B learns from:

- Keys, read raw from the terminal on a thread of their own: `q`/`a` raise or lower the left
  wheel's speed by one step, `e`/`d` the right wheel's (seed B's four actions, as in the
  simulator's `curio rooms --teleop`), space stops both wheels, `x` ends the run.
- Every `decision_cycles` cycles (4 × 30 ms = 0.12 s, the rooms world's decision) is a
  decision: the newest key pressed since the last one, if any, changes the speeds, and the
  wheels keep them until the next.
- At every decision the frame (64×64 grey, seed B's input), the speeds before it, the action
  (−1 when no key was pressed, or after space) and whether the watchdog held the wheels since
  the last decision go to a second crash-safe log, `OUT/demo` (`curio.log`).

`curio.experiments.rooms.load_demonstrations` reads that directory as demonstrations (name it
in `[demo] files`): decision t and t + 1 make a transition when a key chose the action at t,
the speeds at t + 1 are what that action gives, and the wheels were not held in between.

Only NumPy and the standard library are imported at the top; JAX inside the functions.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable

import numpy as np

from curio.agents import keyboard

__all__ = ["grey", "recorder", "start_keys"]


def grey(image: np.ndarray) -> np.ndarray:
    """An RGB frame (the fake's) or a grey one as seed B's input, uint8 [64, 64, 1]: the
    webcam grabber's own conversion (`curio.robot.camera.convert`: INTER_AREA, Rec. 601 grey).

    >>> grey(np.full((120, 160, 3), 200, np.uint8)).shape
    (64, 64, 1)
    """
    from curio.robot.camera import convert

    return convert(np.asarray(image), keyboard.IMAGE_SHAPE[:2], keyboard.IMAGE_SHAPE[2], bgr=False)


def recorder(writer) -> Callable:
    """A `Loop(trainer=...)` that appends each decision's frame, speeds and action to `writer`
    (a `curio.log.Writer`); it returns when the loop puts None on its queue."""

    def run(items) -> None:
        index = 0
        while True:
            item = items.get()
            if item is None:
                return
            cycle, obs, _, info = item
            if not bool(info.decision):
                continue
            writer.append(
                {
                    "decision": np.int64(index),
                    "cycle": np.int64(cycle),
                    "image": grey(obs["image"]),
                    "speeds": np.asarray(info.speeds, np.float32).reshape(2),
                    "action": np.int32(info.action),
                    "held": np.bool_(info.held),
                }
            )
            index += 1

    return run


def start_keys(loop, keys: Iterable[str] | None = None) -> threading.Thread:
    """Feed key presses to a running `Loop` from a daemon thread: each action key or space
    becomes the pending key of the next decision (`loop.post`); `x` ends the run."""
    import jax.numpy as jnp

    source = iter(keys) if keys is not None else keyboard.terminal_keys()

    def run():
        ch = None
        for ch in source:
            if ch == keyboard.QUIT_KEY:
                break
            code = keyboard.KEYS.get(ch, keyboard.STOP if ch == keyboard.STOP_KEY else None)
            if code is not None:
                loop.post(lambda s, c=code: s._replace(pending=jnp.int32(c)))
        if keys is None or ch == keyboard.QUIT_KEY:
            loop.request_stop()

    thread = threading.Thread(target=run, name="curio-keys", daemon=True)
    thread.start()
    return thread
