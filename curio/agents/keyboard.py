"""The keyboard as an agent: keys change seed B's wheel speeds, one decision every few cycles.

Tele-operation (seed B pre-trains its Q-network on people driving the robot) puts the keyboard
in the agent's place: the same `(state, obs, key) -> (state, command, info)` step the robot
shell runs for a learning agent (`curio robot --teleop`), and the same key map the simulator's
`curio rooms --teleop` uses.

- `q`/`a` raise or lower the left wheel's speed by one step, `e`/`d` the right wheel's (seed
  B's four actions), space stops both wheels, `x` ends the run.
- Every `decision_cycles` cycles (4 × 30 ms = 0.12 s, the rooms world's decision) is a
  decision: the newest key pressed since the last one, if any, changes the speeds, and the
  wheels keep them until the next.

Only NumPy and the standard library are imported at the top; JAX inside the functions.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

__all__ = [
    "IMAGE_SHAPE",
    "KEYS",
    "QUIT_KEY",
    "STOP",
    "STOP_KEY",
    "Keyboard",
    "TeleopConfig",
    "TeleopInfo",
    "TeleopState",
    "init",
    "make_step",
    "not_taken",
    "terminal_keys",
]

KEYS = {
    "q": 0,
    "a": 1,
    "e": 2,
    "d": 3,
}  # seed B's actions: left up, left down, right up, right down
STOP_KEY, QUIT_KEY = " ", "x"
IMAGE_SHAPE = (64, 64, 1)  # seed B's input
STOP = -2  # a pending "stop both wheels"


@dataclasses.dataclass(frozen=True)
class TeleopConfig:
    """How keys drive the wheels (the rooms world's numbers, `configs/curious_rooms.toml`).

    Attributes:
      decision_cycles: loop cycles per decision (4 × 30 ms = 0.12 s).
      speed_step: m/s one key press adds to or takes from one wheel's speed.
      max_speed: the wheels' limit, m/s.
    """

    decision_cycles: int = 4
    speed_step: float = 0.05
    max_speed: float = 0.5

    def __post_init__(self):
        if not (isinstance(self.decision_cycles, int) and self.decision_cycles >= 1):
            raise ValueError(
                f"decision_cycles must be an integer ≥ 1, got {self.decision_cycles!r}"
            )
        if not 0 < self.speed_step <= self.max_speed <= 0.5:
            raise ValueError(
                f"need 0 < speed_step ≤ max_speed ≤ 0.5 m/s, got {self.speed_step} and "
                f"{self.max_speed}"
            )


class TeleopState(NamedTuple):
    """The keyboard agent's state (arrays, so the jitted step never recompiles)."""

    speeds: Any  # [left, right] m/s the wheels are sent, float32 [2]
    pending: Any  # the newest key since the last decision: an action 0..3, −1 none, −2 stop
    since: Any  # cycles since the last decision, int32
    held: Any  # 1 if the watchdog held the wheels since the last decision, int32


class TeleopInfo(NamedTuple):
    """What each cycle logs (the loop writes these as fields of its record)."""

    decision: Any  # this cycle is a decision, bool
    action: Any  # the action taken at it (−1: none), int32
    speeds: Any  # the speeds before it, float32 [2]
    held: Any  # the wheels were held since the last decision, bool


def init() -> TeleopState:
    """At rest, no key pending; the first cycle is a decision."""
    import jax.numpy as jnp

    return TeleopState(jnp.zeros(2, jnp.float32), jnp.int32(-1), jnp.int32(1 << 20), jnp.int32(0))


def not_taken(state: TeleopState, command=None) -> TeleopState:
    """For `Loop(not_taken=...)`: the wheels were held this cycle (`command`, what they did
    instead, is not needed: the keyboard learns nothing)."""
    import jax.numpy as jnp

    return state._replace(held=jnp.ones_like(state.held))


def make_step(config: TeleopConfig = TeleopConfig()) -> Callable:
    """The keyboard agent's step for `curio.robot.loop.make_step`: `(state, obs, key) ->
    (state, command, info)`, the command being the speeds after the cycle's decision, if any."""
    import jax.numpy as jnp

    from curio.models import actions

    def step(state: TeleopState, obs, key):
        since = state.since + 1
        decide = since >= config.decision_cycles
        act = jnp.where(decide & (state.pending >= 0), state.pending, -1)
        moved = actions.apply_action(
            state.speeds,
            jnp.maximum(act, 0),
            step=config.speed_step,
            max_speed=config.max_speed,
        )
        speeds = jnp.where(act >= 0, moved, state.speeds)
        speeds = jnp.where(decide & (state.pending == STOP), 0.0, speeds)
        info = TeleopInfo(decide, act.astype(jnp.int32), state.speeds, state.held > 0)
        new = TeleopState(
            speeds.astype(jnp.float32),
            jnp.where(decide, -1, state.pending).astype(jnp.int32),
            jnp.where(decide, 0, since).astype(jnp.int32),
            jnp.where(decide, 0, state.held).astype(jnp.int32),
        )
        return new, new.speeds, info

    return step


def terminal_keys() -> Iterator[str]:
    """Key presses from the terminal, one character each, lower-cased (raw, without Enter, when
    stdin is a terminal; otherwise its lines, character by character)."""
    if not sys.stdin.isatty():
        for line in sys.stdin:
            yield from line.rstrip("\n").lower()
        return
    import atexit
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    # a reader thread blocked in `read` at the end of a run never reaches `finally`: the
    # terminal gets its echo and line editing back when the process exits all the same
    atexit.register(termios.tcsetattr, fd, termios.TCSADRAIN, saved)
    try:
        tty.setcbreak(fd)
        while True:
            ch = sys.stdin.read(1)
            if not ch:
                return
            yield ch.lower()
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


class Keyboard:
    """The keyboard agent behind the agents' protocol (`curio.agents.base.Agent`): the pending
    key is posted into its state by the shell's key thread; `act` takes it at the next decision.

    Args:
      config: how keys drive the wheels.
    """

    def __init__(self, config: TeleopConfig = TeleopConfig()):
        self.config = config
        self._step = make_step(config)

    def init(self, key=None, obs=None) -> TeleopState:
        """At rest, no key pending (the key and the observation are not needed)."""
        return init()

    def act(self, state: TeleopState, obs, key):
        """`(state, command, info)` for one cycle: see `make_step`."""
        return self._step(state, obs, key)

    def not_taken(self, state: TeleopState, command=None) -> TeleopState:
        """The wheels were held this cycle."""
        return not_taken(state, command)
