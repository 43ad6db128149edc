"""Seed B's rooms experiment: demonstrations, pre-training, curiosity, and the rooms count.

Phases, each a jitted `lax.scan` over worlds batched with `vmap`:

1. **Demonstrations.** A scripted explorer drives like a person told to see as much as possible:
   along the corridor, into each room and out again, then the other side, door after door. It
   steers with the paper's four actions (raise or lower one wheel's speed by a step), and it
   corrects its heading only once an error is plain and then finishes the correction, so that
   what it does can mostly be told from what the camera and the wheel speeds show. Its
   transitions (and any tele-operation recordings named in the config) fill the
   15,000-memory replay.
2. **Pre-training.** The curiosity module (autoencoder + forward model) on the demonstrations'
   frames, with a held-out test split (Fig. 5); the Q-network imitates the demonstrator to the
   paper's one-hot targets, `imitation_updates` minibatches of 32 (Fig. 4).
3. **Curiosity.** Q-learning on the intrinsic reward, on-line, with a 128-memory replay, from the
   imitation (`imitation_curiosity`, the paper's), from scratch (`curiosity`), and from the
   imitation with dream roll-outs (`dream`). Figs. 6 and 7.
4. **Evaluation.** 16 runs of equal length from the fixed start pose for every policy, rooms
   entered of 6, z-tests against the rate the random policy shows.

A decision is taken every `action_repeat` world steps of 30 ms; between decisions the wheels
keep their speeds.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import shutil
import sys
import time
import tomllib
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from curio.config import check_table, check_value
from curio.models import actions as act
from curio.models import dqn, replay
from curio.models.learner import REWARDS, Learner, LearnerConfig, LearnerState
from curio.models.networks import IMAGE_SHAPE

__all__ = [
    "POLICIES",
    "CuriosityConfig",
    "DemoConfig",
    "EvalConfig",
    "PretrainConfig",
    "RoomsConfig",
    "WorldConfig",
    "binomial_test",
    "column_offsets",
    "demonstrator_action",
    "demonstrator_start",
    "explorer_action",
    "load_config",
    "load_demonstrations",
    "run",
    "save_demonstrations",
    "sensed_depth",
    "teleop",
    "z_test",
]

POLICIES = ("random", "demonstrator", "imitation", "curiosity", "imitation_curiosity", "dream")
NUM_ROOMS = 6


# --- configuration ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """The world and the action set.

    Attributes:
      dt: the world's step, s (30 ms).
      action_repeat: world steps per decision (the wheels keep their speeds in between).
      speed_step: an action's change of one wheel's speed, m/s.
      max_speed: the Create's limit, m/s.
      fov: the webcam's horizontal field of view, rad (the paper does not give it).
    """

    dt: float = 0.03
    action_repeat: int = 4
    speed_step: float = 0.05
    max_speed: float = 0.5
    fov: float = 1.047

    def camera(self):
        """The 64×64 grey webcam with this field of view."""
        from curio.envs import camera as cam

        return cam.Camera(height=64, width=64, channels=1, fov=self.fov)

    @property
    def decision_seconds(self) -> float:
        return self.dt * self.action_repeat

    def decisions(self, seconds: float) -> int:
        return max(1, round(seconds / self.decision_seconds))


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """The scripted demonstrator's data.

    Attributes:
      worlds: demonstrator worlds run at once, each from its own random pose in the corridor.
      seconds: simulated seconds each drives.
      cruise_speed: its forward speed, m/s.
      turn_speed: its wheels' speed when turning on the spot, m/s.
      files: tele-operation recordings added to the data: `.npz` files of `images` and
        `actions` (`curio rooms --teleop`), or the `demo/` directory of a drive on the robot
        shell (`curio robot --teleop`).
      reactive: the demonstrator is the reactive wall follower (`explorer_action`), which
        decides from the depth the frame shows and the wheel speeds; false: the waypoint
        explorer (`demonstrator_action`), which acts on its pose and a hidden plan.
      wall_distance: the wall follower's distance to the wall on its left, m.
      opening_distance: a wall on the left farther than this is an opening it turns into, m.
      arc_inner, arc_outer: its wheel speeds rounding an opening, m/s.
      noise: probability that the action executed in a demonstration is drawn uniformly
        instead of the demonstrator's; the demonstrator's own action is what is recorded, so
        the data hold its corrections from the states the slips lead to.
    """

    worlds: int = 16
    seconds: float = 120.0
    cruise_speed: float = 0.3
    turn_speed: float = 0.1
    files: tuple[str, ...] = ()
    reactive: bool = False
    wall_distance: float = 0.6
    opening_distance: float = 1.1
    arc_inner: float = 0.2
    arc_outer: float = 0.4
    noise: float = 0.0


@dataclasses.dataclass(frozen=True)
class PretrainConfig:
    """Pre-training of the curiosity module and of the Q-network by imitation.

    Attributes:
      memories: the replay's size (15,000).
      batch: minibatch size (32).
      imitation_updates: imitation updates of a minibatch each (the paper's 2,000 "epochs" of
        32 read as 2,000 updates agree with the demonstrator on 91-92 % of held-out states;
        8,000 on 93-96 %, and more do no better).
      model_updates: autoencoder + forward-model updates (the paper's 1,600 epochs).
      test_fraction: fraction of the demonstrator worlds held out as the test set.
      test_every: updates between test-loss evaluations.
      dagger_rounds: rounds of DAgger after the imitation updates (curio's addition, 0: off).
        In a round the imitation policy drives `demo.worlds` worlds from random poses for
        `dagger_seconds`, ε-greedy with `dagger_epsilon`, the demonstrator labels every state
        it visits with its own action, and `dagger_updates` imitation updates follow on
        minibatches drawn half from the demonstrations, half from the labelled states (a
        second ring of `memories`).
      dagger_seconds: simulated seconds of each round.
      dagger_updates: imitation updates after each round.
      dagger_epsilon: ε of the imitation policy while it drives in a round.
    """

    memories: int = 15000
    batch: int = 32
    imitation_updates: int = 8000
    model_updates: int = 1600
    test_fraction: float = 0.125
    test_every: int = 50
    dagger_rounds: int = 0
    dagger_seconds: float = 30.0
    dagger_updates: int = 2000
    dagger_epsilon: float = 0.05


@dataclasses.dataclass(frozen=True)
class CuriosityConfig:
    """The curious phase.

    An update is the paper's epoch: `decisions_per_update` decisions in every world, each into
    the replay, then one training step. The worlds go back to the start pose after every
    `reset_every` updates, so each world's stretch between resets is one run from the start,
    `reset_every × decisions_per_update` decisions long, and its rooms entered are counted as
    the paper counted them ("reset to an initial starting position every 100 epochs for a
    total of 16 runs").

    Attributes:
      updates: training steps of every curious learner (the paper's 1,600 epochs).
      memories: the on-line replay's size (128).
      worlds: worlds acting at once, all filling the one replay.
      epsilon: ε of the behaviour while learning.
      reset_every: updates between resets to the start pose (the paper's 100 epochs).
      decisions_per_update: decisions in every world before each update.
      chunk: updates per jitted call (a progress line after each).
      q_learning_rate: Adam's step for the Q-network while curious (the imitation's is
        `learner.q_learning_rate`; Adam's moments carry over from the imitation).
    """

    updates: int = 1600
    memories: int = 128
    worlds: int = 8
    epsilon: float = 0.1
    reset_every: int = 800
    decisions_per_update: int = 1
    chunk: int = 200
    q_learning_rate: float = 3e-4

    @property
    def run_decisions(self) -> int:
        """Decisions of one run: a world's stretch from one reset to the next."""
        return self.reset_every * self.decisions_per_update

    @property
    def runs(self) -> int:
        """Complete runs in the curious phase, over all worlds."""
        return (self.updates // self.reset_every) * self.worlds


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """The rooms evaluation (seed B, section III).

    Attributes:
      runs: runs per policy, from the fixed start pose (16).
      seconds: simulated seconds of every run.
      epsilon: ε of every policy but `random` during the runs (without it, 16 runs of a
        deterministic policy from one pose would be 16 copies of one run).
      policies: which policies to evaluate, of POLICIES.
    """

    runs: int = 16
    seconds: float = 240.0
    epsilon: float = 0.05
    policies: tuple[str, ...] = POLICIES


@dataclasses.dataclass(frozen=True)
class RoomsConfig:
    """The whole experiment: the TOML file's sections."""

    world: WorldConfig = dataclasses.field(default_factory=WorldConfig)
    demo: DemoConfig = dataclasses.field(default_factory=DemoConfig)
    pretrain: PretrainConfig = dataclasses.field(default_factory=PretrainConfig)
    curiosity: CuriosityConfig = dataclasses.field(default_factory=CuriosityConfig)
    learner: LearnerConfig = dataclasses.field(default_factory=LearnerConfig)
    dream: LearnerConfig | None = None  # filled in by load_config: the learner with dreams
    evaluation: EvalConfig = dataclasses.field(default_factory=EvalConfig)
    seed: int = 0

    def dream_learner(self) -> LearnerConfig:
        if self.dream is not None:
            return self.dream
        return dataclasses.replace(
            self.learner, dream_horizon=5, members=max(5, self.learner.members)
        )


_SECTIONS = {
    "world": WorldConfig,
    "demo": DemoConfig,
    "pretrain": PretrainConfig,
    "curiosity": CuriosityConfig,
    "learner": LearnerConfig,
    "evaluation": EvalConfig,
}
# (low, high) of each number; None for no bound
_RANGES: dict[str, dict[str, tuple]] = {
    "world": {
        "dt": (1e-3, 0.085),
        "action_repeat": (1, 100),
        "speed_step": (1e-3, 0.5),
        "max_speed": (0.01, 0.5),
        "fov": (0.1, 3.0),
    },
    "demo": {
        "worlds": (1, 4096),
        "seconds": (0.0, None),
        "cruise_speed": (0.0, 0.5),
        "turn_speed": (0.0, 0.5),
        "wall_distance": (0.2, 2.0),
        "opening_distance": (0.3, 5.0),
        "arc_inner": (0.0, 0.5),
        "arc_outer": (0.0, 0.5),
        "noise": (0.0, 1.0),
    },
    "pretrain": {
        "memories": (32, 10**6),
        "batch": (1, 4096),
        "imitation_updates": (0, None),
        "model_updates": (0, None),
        "test_fraction": (0.0, 0.9),
        "test_every": (1, None),
        "dagger_rounds": (0, 100),
        "dagger_seconds": (0.0, None),
        "dagger_updates": (0, None),
        "dagger_epsilon": (0.0, 1.0),
    },
    "curiosity": {
        "updates": (1, None),
        "memories": (1, 10**6),
        "worlds": (1, 4096),
        "epsilon": (0.0, 1.0),
        "reset_every": (1, None),
        "decisions_per_update": (1, 10_000),
        "chunk": (1, None),
        "q_learning_rate": (0.0, 1.0),
    },
    "learner": {
        "code_size": (1, 4096),
        "members": (1, 64),
        "eta": (0.0, None),
        "gamma": (0.0, 0.9999),
        "model_learning_rate": (0.0, 1.0),
        "q_learning_rate": (0.0, 1.0),
        "target_period": (1, None),
        "dream_horizon": (0, 1000),
        "dream_batch": (1, 4096),
        "dream_weight": (0.0, None),
        "dream_epsilon": (0.0, 1.0),
        "speed_step": (1e-3, 0.5),
        "max_speed": (0.01, 0.5),
        "novelty_memory": (1, 10**6),
    },
    "evaluation": {"runs": (1, 4096), "seconds": (0.0, None), "epsilon": (0.0, 1.0)},
}


def load_config(path: str | pathlib.Path) -> RoomsConfig:
    """Read a rooms experiment TOML file into a RoomsConfig.

    Sections `[world]`, `[demo]`, `[pretrain]`, `[curiosity]`, `[learner]`, `[dream]` (keys of
    `[learner]` that the dream learner changes; the rest it shares), `[evaluation]`, and a
    top-level `seed`.

    Raises:
      ValueError: naming the file and the key, for an unknown section or key, a value of the
        wrong type or out of its range, an unknown policy, or a dream learner without an
        ensemble.
    """
    path = pathlib.Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ValueError(f"{path}: cannot read the config: {err}") from err
    allowed = sorted([*_SECTIONS, "dream", "seed"])
    for name in data:
        if name not in allowed:
            raise ValueError(f"{path}: unknown section or key {name!r}; allowed: {allowed}")
    built: dict[str, Any] = {}
    rewards = {}
    for name in ("learner", "dream"):
        table = dict(data.get(name, {}))
        if "reward" in table:
            rewards[name] = table.pop("reward")
            if rewards[name] not in REWARDS:
                raise ValueError(
                    f"{path}: {name}.reward must be one of {list(REWARDS)}, got {rewards[name]!r}"
                )
            data = {**data, name: table}
    for name, cls in _SECTIONS.items():
        values = check_table(path, name, cls, data.get(name, {}), _RANGES[name])
        if name == "learner" and "learner" in rewards:
            values["reward"] = rewards["learner"]
        try:
            built[name] = cls(**values)
        except ValueError as err:
            raise ValueError(f"{path}: [{name}] {err}") from err
    dream_values = check_table(
        path, "dream", LearnerConfig, data.get("dream", {}), _RANGES["learner"]
    )
    if "dream" in rewards:
        dream_values["reward"] = rewards["dream"]
    dream_values.setdefault("dream_horizon", 5)
    if built["learner"].members < 2:
        dream_values.setdefault("members", 5)
    dream = dataclasses.replace(built["learner"], **dream_values)
    seed = check_value(f"{path}: seed", data.get("seed", 0), 0, (0, 2**31 - 1))
    for policy in built["evaluation"].policies:
        if policy not in POLICIES:
            raise ValueError(
                f"{path}: evaluation.policies: unknown policy {policy!r}; allowed: {POLICIES}"
            )
    if "random" not in built["evaluation"].policies:
        raise ValueError(
            f"{path}: evaluation.policies must include 'random': every p-value is against the "
            f"rate random shows, got {list(built['evaluation'].policies)}"
        )
    for name, cfg in (("learner", built["learner"]), ("dream", dream)):
        if cfg.dream_horizon > 0 and cfg.members < 2:
            raise ValueError(
                f"{path}: {name}.members must be at least 2 with dream_horizon > 0 (the "
                f"imagined reward is the ensemble's disagreement), got {cfg.members}"
            )
    world = built["world"]
    if built["demo"].reactive and world.fov < math.radians(2 * _SIDE[1]) - 1e-3:
        raise ValueError(
            f"{path}: world.fov must be at least {math.radians(2 * _SIDE[1]):.3f} rad "
            f"({2 * _SIDE[1]:.0f}°) with demo.reactive = true (the wall follower looks for the "
            f"wall at {_SIDE[0]:.0f}–{_SIDE[1]:.0f}° to its left), got {world.fov}"
        )
    for name, cfg in (("learner", built["learner"]), ("dream", dream)):
        if (cfg.speed_step, cfg.max_speed) != (world.speed_step, world.max_speed):
            raise ValueError(
                f"{path}: {name}.speed_step and max_speed must equal world's "
                f"({world.speed_step}, {world.max_speed}); set them in [world] only"
            )
    return RoomsConfig(**built, dream=dream, seed=seed)


def _with_world_speeds(config: RoomsConfig) -> RoomsConfig:
    w = config.world
    learner = dataclasses.replace(config.learner, speed_step=w.speed_step, max_speed=w.max_speed)
    dream = dataclasses.replace(
        config.dream_learner(), speed_step=w.speed_step, max_speed=w.max_speed
    )
    return dataclasses.replace(config, learner=learner, dream=dream)


# --- the scripted demonstrator ------------------------------------------------------------------


def _waypoints() -> np.ndarray:
    """At each door: the corridor's middle, the doorway, the room's middle, and back; home."""
    points = []
    for x in (2.0, 6.0, 10.0):
        points += [(x, 0.0), (x, 0.45), (x, 1.9), (x, 0.0), (x, -0.45), (x, -1.9), (x, 0.0)]
    points += [(6.0, 0.0), (2.0, 0.0), (0.8, 0.0)]
    return np.array(points, np.float32)


WAYPOINTS = _waypoints()
_DOORS = np.array([0, 7, 14], np.int32)  # the waypoints where each door's round starts
_REACHED = 0.15  # m: a waypoint this close is reached
_PATIENCE = 400  # decisions at one waypoint (48 s) before the demonstrator gives up on it
# heading errors (deg) where it starts and stops a correction: spin on the spot beyond
# _SPIN_ON and until below _SPIN_OFF (the wheels' slow-down turns it the rest of the way);
# steer, the outer wheel two steps faster, beyond _STEER_ON and until below _STEER_OFF
_SPIN_ON, _SPIN_OFF = 20.0, 10.0
_STEER_ON, _STEER_OFF = 8.0, 2.0


class DemoState(NamedTuple):
    """The scripted demonstrator's plan."""

    waypoint: jax.Array  # index into WAYPOINTS, int32 []
    patience: jax.Array  # decisions spent on it, int32 []
    mode: jax.Array  # the correction under way, int32 []: 0 none, ±1 steering, ±2 spinning
    #                  (+ towards the left, counter-clockwise)


def demonstrator_start(pose: jax.Array) -> DemoState:
    """The plan from `pose` [..., 3]: the door round nearest along the corridor, no correction."""
    doors_x = jnp.asarray(WAYPOINTS[_DOORS, 0]).reshape((1,) * (pose.ndim - 1) + (-1,))
    nearest = jnp.argmin(jnp.abs(pose[..., :1] - doors_x), axis=-1)
    zeros = jnp.zeros(pose.shape[:-1], jnp.int32)
    return DemoState(waypoint=jnp.asarray(_DOORS)[nearest], patience=zeros, mode=zeros)


def demonstrator_action(
    pose: jax.Array,
    speeds: jax.Array,
    plan: DemoState,
    *,
    cruise_speed: float = 0.3,
    turn_speed: float = 0.1,
    speed_step: float = 0.05,
    max_speed: float = 0.5,
) -> tuple[jax.Array, DemoState]:
    """The scripted explorer's action: head for the next waypoint with the four actions.

    It drives like a person who corrects a heading error once it is plain and then finishes
    the correction, rather than reacting to every degree (the heading error θₑ is the
    waypoint's bearing minus the heading):

    - spin on the spot (±`turn_speed`) once |θₑ| > 20°, and keep spinning while |θₑ| > 10°
      (the wheels need several decisions to slow down, turning it the rest of the way);
    - else steer, the outer wheel two steps above `cruise_speed`, once |θₑ| > 8°, and keep
      steering while |θₑ| > 2° on the same side;
    - else drive straight at `cruise_speed`.

    The action moves the wheel farther from its target speed towards it (the left wheel if
    equally far). Targets are even multiples of the step; at its target it cycles (left up,
    right up, left down, right down), so both wheels average half a step above their
    targets and it drives straight, and an odd level says which way the next action goes.

    Args:
      pose: [x, y, θ].
      speeds: the current [left, right] m/s.
      plan: which waypoint, for how long, and the correction under way.
      cruise_speed, turn_speed: its speeds, m/s.
      speed_step, max_speed: the action set's.

    Returns:
      (action int32 [], the new plan).

    Note:
      The paper's demonstrations came from four people driving the robot; this explorer, its
      waypoints, speeds and thresholds are curio's. The hysteresis is there for imitation:
      the Q-network sees the frame and the speeds, not the pose or the plan, and a target
      that flipped on every degree of heading error could not be told from them
      (docs/rooms.md, "Imitation").
    """
    wps = jnp.asarray(WAYPOINTS)
    target = wps[plan.waypoint]
    dist = jnp.linalg.norm(target - pose[:2])
    reached = (dist < _REACHED) | (plan.patience >= _PATIENCE)
    waypoint = jnp.where(reached, (plan.waypoint + 1) % wps.shape[0], plan.waypoint)
    d = wps[waypoint] - pose[:2]
    bearing = jnp.arctan2(d[1], d[0]) - pose[2]
    err = jnp.degrees(jnp.arctan2(jnp.sin(bearing), jnp.cos(bearing)))
    side = jnp.where(err >= 0, 1, -1).astype(jnp.int32)
    same_side = jnp.sign(plan.mode) == side
    spin = (jnp.abs(err) > _SPIN_ON) | (
        same_side & (jnp.abs(plan.mode) == 2) & (jnp.abs(err) > _SPIN_OFF)
    )
    steer = ~spin & (
        (jnp.abs(err) > _STEER_ON) | (same_side & (plan.mode != 0) & (jnp.abs(err) > _STEER_OFF))
    )
    mode = jnp.where(spin, 2 * side, jnp.where(steer, side, 0)).astype(jnp.int32)
    plan = DemoState(
        waypoint=waypoint,
        patience=jnp.where(reached, 0, plan.patience + 1).astype(jnp.int32),
        mode=mode,
    )
    # targets in steps, on even multiples of the step: at a target it steps one wheel up, to
    # an odd level, and straight back down, so an odd level says which way the next action goes
    cruise = 2 * jnp.round(cruise_speed / (2 * speed_step))
    turn = 2 * jnp.round(turn_speed / (2 * speed_step))
    outer = jnp.where(steer, 2.0, 0.0)
    left = jnp.where(spin, -side * turn, cruise + jnp.where(side < 0, outer, 0.0))
    right = jnp.where(spin, side * turn, cruise + jnp.where(side > 0, outer, 0.0))
    return _towards(jnp.stack([left, right]), speeds, speed_step, max_speed), plan


def _towards(goal: jax.Array, speeds: jax.Array, speed_step: float, max_speed: float):
    """The action that moves the wheel speeds towards `goal` [2] (in even steps), int32 [].

    It moves the wheel farther from its goal (the left if equally far); at the goal, or one
    step above it on each wheel, it cycles (0,0) → left up → (1,0) → right up → (1,1) → left
    down → (0,1) → right down → (0,0), so both wheels average half a step above the goal and
    an odd level says which way the next action goes.
    """
    limit = 2 * jnp.floor(max_speed / (2 * speed_step) + 1e-6)
    goal = jnp.clip(goal, -limit, limit)
    gap = goal - jnp.round(speeds / speed_step)
    wheel = jnp.where(jnp.abs(gap[1]) > jnp.abs(gap[0]), 1, 0)
    g = gap[wheel]
    action = (2 * wheel + jnp.where(g > 0, 0, 1)).astype(jnp.int32)
    above = -gap  # 0 or 1 on each wheel inside the cycle
    in_cycle = jnp.all((above == 0) | (above == 1))
    cycle = jnp.where(
        above[0] == 0,
        jnp.where(above[1] == 0, 0, 3),
        jnp.where(above[1] == 0, 2, 1),
    )
    # at the speed limit a wheel cannot step up: step it down instead
    cycle = jnp.where((cycle == 0) & (goal[0] >= limit), 1, cycle)
    cycle = jnp.where((cycle == 2) & (goal[1] >= limit), 3, cycle)
    return jnp.where(in_cycle, cycle, action).astype(jnp.int32)


# --- the reactive demonstrator: a wall follower that acts on what the camera shows ----------------

# the columns in which it looks for the wall on its left (degrees left of the heading)
_SIDE = (40.0, 60.0)
_WALL_TOLERANCE = 0.08  # m either side of wall_distance before it steers back
_BLOCK = 0.45  # m: a wall this close in the body's path ahead makes it turn on the spot
_LEAVE = 0.15  # m more clearance needed before a turn on the spot ends
_BODY = 0.17 + 0.05  # m: the Create's radius and a margin, the half-width of its path
_STEER = 2  # speed steps each wheel is off the cruise speed while steering back to the wall


def column_offsets(camera) -> np.ndarray:
    """Each column's ray angle from the heading, rad [W] (left, counter-clockwise, positive).

    The same angles `camera.render` casts: αc = atan((W/2 − c − 0.5) / f).
    """
    w, f = camera.width, camera.focal_length
    return np.arctan((w / 2 - np.arange(w) - 0.5) / f).astype(np.float32)


def sensed_depth(pose: jax.Array, walls, camera) -> jax.Array:
    """The distance to the wall each camera column sees from `pose`, m [W].

    This is what the frame shows: column c's wall strip spans f·wall_height/d⊥ rows, with
    d⊥ = d·cos αc, so the depth is read off the strip's height (capped at the camera's range).
    """
    from curio.envs import camera as cam

    offsets = jnp.asarray(column_offsets(camera))
    hit = cam.cast(pose[:2], pose[2] + offsets, walls)
    return jnp.minimum(hit.distance, camera.max_distance)


def explorer_action(
    depth: jax.Array,
    speeds: jax.Array,
    offsets,
    *,
    cruise_speed: float = 0.3,
    turn_speed: float = 0.2,
    wall_distance: float = 0.6,
    opening_distance: float = 1.1,
    arc_inner: float = 0.2,
    arc_outer: float = 0.4,
    speed_step: float = 0.05,
    max_speed: float = 0.5,
) -> jax.Array:
    """The reactive demonstrator's action: follow the wall on the left, seen by the camera.

    From the depth d of each column at angle α (lateral distance d·sin α, forward d·cos α):

    - **blocked**: a wall closer than 0.45 m ahead within the body's path (|d·sin α| <
      0.22 m) → turn clockwise on the spot (±`turn_speed`), until 0.6 m are clear;
    - **opening**: the nearest lateral distance seen 40–60° to the left is over
      `opening_distance` (a doorway, or the corridor beyond a door) → round it on an arc,
      wheels at (`arc_inner`, `arc_outer`);
    - else hold the wall at `wall_distance` ± 0.08 m: steer away from or back to it (the
      wheels two steps either side of `cruise_speed`), or drive straight.

    A left-wall follower goes round every room whose door is on its left: along the corridor,
    into each room, round it and out, and back along the other side. What it does is a
    function of the frame (through the depths) and the speeds, which is all the Q-network sees,
    so imitation can learn it and its labels stay right on states it never drove to itself.

    Args:
      depth: `sensed_depth` of the frame, m [W].
      speeds: the current [left, right] m/s; a turn on the spot already under way (the
        speeds opposite) goes on until the path is clear by the margin.
      offsets: `column_offsets` of the camera, rad [W]; its field of view must reach 60°.
      cruise_speed, turn_speed, wall_distance, opening_distance, arc_inner, arc_outer: its
        settings (m/s, m).
      speed_step, max_speed: the action set's.

    Returns:
      the action, int32 [].

    Note:
      curio's: the paper's demonstrations came from four people; this follower stands in for
      a person who drives by what the camera shows. Speeds are rounded to even steps, at
      which `_towards` cycles.
    """
    deg = np.degrees(np.asarray(offsets))
    off = jnp.asarray(offsets)
    forward, lateral = depth * jnp.cos(off), depth * jnp.sin(off)
    in_path = (jnp.abs(lateral) < _BODY) & (forward > 0)
    front = jnp.min(jnp.where(in_path, forward, 1e3))
    side = jnp.asarray((deg >= _SIDE[0]) & (deg <= _SIDE[1]))
    left = jnp.min(jnp.where(side, lateral, 1e3))
    level = jnp.round(speeds / speed_step)
    spinning = (level[0] > 0) & (level[1] < 0)
    blocked = (front < _BLOCK) | (spinning & (front < _BLOCK + _LEAVE))
    opening = ~blocked & (left > opening_distance)
    near = ~blocked & ~opening & (left < wall_distance - _WALL_TOLERANCE)
    far = ~blocked & ~opening & (left > wall_distance + _WALL_TOLERANCE)

    def even(v):
        return 2 * jnp.round(v / (2 * speed_step))

    c, t = even(cruise_speed), even(turn_speed)
    goal = jnp.stack([c, c])
    goal = jnp.where(far, jnp.stack([c - _STEER, c + _STEER]), goal)
    goal = jnp.where(near, jnp.stack([c + _STEER, c - _STEER]), goal)
    goal = jnp.where(opening, jnp.stack([even(arc_inner), even(arc_outer)]), goal)
    goal = jnp.where(blocked, jnp.stack([t, -t]), goal)
    return _towards(goal, speeds, speed_step, max_speed)


# --- tele-operation recordings ------------------------------------------------------------------


def save_demonstrations(path: str | pathlib.Path, images: np.ndarray, actions: np.ndarray) -> None:
    """Write a demonstration `.npz`: `images` uint8 [T, 64, 64, 1], `actions` int32 [T].

    `actions[t]` is the action taken at `images[t]` (0 left up, 1 left down, 2 right up,
    3 right down); the recording starts with the wheels at rest, so the speeds follow.
    """
    np.savez_compressed(
        path, images=np.asarray(images, np.uint8), actions=np.asarray(actions, np.int32)
    )


def load_demonstrations(
    path: str | pathlib.Path, *, speed_step: float = 0.05, max_speed: float = 0.5
) -> replay.Batch:
    """Read a tele-operation recording into transitions.

    `path` is either a directory `curio robot --teleop` recorded on the robot (`OUT/demo`; see
    `curio.robot.teleop`) or a `.npz` file. From a robot recording, decisions t and t + 1 make
    a transition when a key chose the action at t, the speeds at t + 1 are what that action
    gives, and the watchdog did not hold the wheels in between.

    The file is a NumPy `.npz` holding `images`, uint8 [T, 64, 64, 1] (the grey camera frame at
    each decision), and `actions`, integers in 0..3 [T] (the action the operator took at that
    frame: 0 left up, 1 left down, 2 right up, 3 right down), with the wheels at rest when the
    recording starts. Transition t is (images[t], speeds[t], actions[t], images[t+1],
    speeds[t+1]), the speeds replayed from rest through the actions.

    Raises:
      ValueError: naming the file, for a missing array, a wrong shape or dtype, fewer than two
        frames, or an action outside 0..3; for a directory that is not a tele-operation
        recording, or one without a single transition.
    """
    path = pathlib.Path(path)
    if path.is_dir():
        return _demonstrations_from_robot(path, speed_step=speed_step, max_speed=max_speed)
    try:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: cannot read the demonstrations: {err}") from err
    for key in ("images", "actions"):
        if key not in arrays:
            raise ValueError(
                f"{path}: no {key!r} array; a demonstration file holds 'images' "
                f"uint8 [T, 64, 64, 1] and 'actions' int [T]"
            )
    images, actions = arrays["images"], arrays["actions"]
    if images.dtype != np.uint8 or images.ndim != 4 or images.shape[1:] != IMAGE_SHAPE:
        raise ValueError(
            f"{path}: images must be uint8 [T, 64, 64, 1], got {images.dtype} {images.shape}"
        )
    if not np.issubdtype(actions.dtype, np.integer) or actions.shape != images.shape[:1]:
        raise ValueError(
            f"{path}: actions must be integers [T] with T = {images.shape[0]} (one per frame), "
            f"got {actions.dtype} {actions.shape}"
        )
    if images.shape[0] < 2:
        raise ValueError(f"{path}: at least 2 frames are needed, got {images.shape[0]}")
    if actions.min() < 0 or actions.max() >= act.NUM_ACTIONS:
        raise ValueError(f"{path}: actions must be in 0..3, got {actions.min()}..{actions.max()}")
    actions = actions.astype(np.int32)
    speeds = np.zeros((len(actions), 2), np.float32)
    for t in range(len(actions) - 1):
        speeds[t + 1] = np.asarray(
            act.apply_action(
                jnp.asarray(speeds[t]), actions[t], step=speed_step, max_speed=max_speed
            )
        )
    return replay.Batch(
        image=images[:-1],
        speeds=speeds[:-1],
        action=actions[:-1],
        next_image=images[1:],
        next_speeds=speeds[1:],
    )


def _demonstrations_from_robot(path: pathlib.Path, *, speed_step: float, max_speed: float):
    from curio import log

    r = log.read(path).records
    fields = ("decision", "image", "speeds", "action", "held")
    missing = [k for k in fields if k not in r]
    if missing:
        raise ValueError(
            f"{path}: not a tele-operation recording (no {', '.join(missing)}): record one "
            "with `curio robot --teleop` and name its OUT/demo directory"
        )
    if r["image"].shape[1:] != IMAGE_SHAPE or r["image"].dtype != np.uint8:
        raise ValueError(f"{path}: frames must be uint8 [64, 64, 1], got {r['image'].shape[1:]}")
    action, speeds = r["action"].astype(np.int32), r["speeds"].astype(np.float32)
    after = np.asarray(
        act.apply_action(
            jnp.asarray(speeds), jnp.maximum(action, 0), step=speed_step, max_speed=max_speed
        )
    )
    keep = (
        (action[:-1] >= 0)
        & (np.diff(r["decision"]) == 1)  # no decision lost in between
        & ~r["held"][1:].astype(bool)
        & np.all(np.abs(after[:-1] - speeds[1:]) < 1e-4, axis=-1)
    )
    t = np.flatnonzero(keep)
    if not len(t):
        raise ValueError(
            f"{path}: no transition in {len(action)} decisions: no key chose an action, or "
            "every one was held by the watchdog"
        )
    return replay.Batch(
        image=r["image"][t],
        speeds=speeds[t],
        action=action[t],
        next_image=r["image"][t + 1],
        next_speeds=speeds[t + 1],
    )


def teleop(
    out: str | pathlib.Path,
    *,
    decisions: int = 2000,
    config: RoomsConfig | None = None,
    seed: int = 0,
    keys=None,
    show=None,
) -> int:
    """Drive the simulated Create from the keyboard and record a demonstration `.npz`.

    Turn-based: each key press is one decision (`q`/`a` left wheel up/down, `e`/`d` right wheel
    up/down), after which the world runs `action_repeat` steps; `x` (or the end of input)
    stops and saves. The frame is drawn in the terminal as text (the installed OpenCV is the
    headless build, which has no windows). Keys are read raw from the terminal when stdin is
    one, else line by line.

    Args:
      out: the `.npz` to write (see `load_demonstrations`).
      decisions: most decisions to record.
      config: the world settings (default `RoomsConfig()`).
      seed: the world's key.
      keys: an iterable of key characters instead of the terminal (for tests and scripts).
      show: a function taking (frame uint8 [64, 64, 1], text) to draw it (default: terminal).

    Returns:
      the number of decisions recorded.
    """
    from curio import envs

    config = config or RoomsConfig()
    w = config.world
    env = envs.Rooms(camera=w.camera(), dt=w.dt, fixed_start=True)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    state = reset(jax.random.PRNGKey(seed))
    speeds = jnp.zeros(2, jnp.float32)
    show = show or _show_terminal
    images, actions = [], []
    from curio.agents import keyboard

    source = iter(keys) if keys is not None else keyboard.terminal_keys()
    for key in source:
        if key == keyboard.QUIT_KEY or len(actions) >= decisions:
            break
        if key not in keyboard.KEYS:
            continue
        frame = np.asarray(state.obs["image"])
        a = keyboard.KEYS[key]
        images.append(frame)
        actions.append(a)
        speeds = act.apply_action(speeds, jnp.int32(a), step=w.speed_step, max_speed=w.max_speed)
        for _ in range(w.action_repeat):
            state = step(state, speeds)
        ps = state.pipeline_state
        show(
            np.asarray(state.obs["image"]),
            f"speeds {np.asarray(speeds).round(2).tolist()} m/s, room {int(ps.room)}, "
            f"entered {int(np.sum(ps.rooms_entered))}/6, {len(actions)} decisions "
            "(q/a left up/down, e/d right up/down, x quit)",
        )
    if actions:
        save_demonstrations(out, np.stack(images), np.array(actions))
    return len(actions)


def _show_terminal(frame: np.ndarray, text: str) -> None:
    ramp = " .:-=+*#%@"
    small = frame[::4, ::2, 0].astype(np.float32)  # 16 rows × 32 columns
    rows = ["".join(ramp[int(v / 256 * len(ramp))] for v in row) for row in small]
    sys.stdout.write("\x1b[H\x1b[2J" + "\n".join(rows) + "\n" + text + "\n")
    sys.stdout.flush()


# --- statistics ---------------------------------------------------------------------------------


def z_test(successes: int, trials: int, p0: float) -> tuple[float, float]:
    """One-sided z-test for a proportion: is successes / trials above p0? Returns (z, p).

    z = (p̂ − p0) / √(p0 (1 − p0) / n), p = P(Z ≥ z). With p0 = 0 or 1 the normal
    approximation has no spread: z = ±inf and p = 0 if p̂ > p0 (p0 = 0), else (z, p) = (0, 1)
    when p̂ equals p0.

    References:
      Seed B, section III. The paper prints z = 4.2 for 76 of 96 rooms against p0 = 0.5; its
      own formula gives 5.7:

    >>> round(z_test(76, 96, 0.5)[0], 1)
    5.7
    """
    if trials < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    p_hat = successes / trials
    if p0 <= 0.0 or p0 >= 1.0:
        if p_hat == p0:
            return 0.0, 1.0
        return (math.inf, 0.0) if p_hat > p0 else (-math.inf, 1.0)
    z = (p_hat - p0) / math.sqrt(p0 * (1.0 - p0) / trials)
    return z, 0.5 * math.erfc(z / math.sqrt(2.0))


# --- the phases ---------------------------------------------------------------------------------


class _Phases:
    """The worlds and the learners of one config, with the jitted functions of every phase."""

    def __init__(self, config: RoomsConfig):
        from curio import envs

        self.config = config
        w = config.world
        self.env_fixed = envs.Rooms(camera=w.camera(), dt=w.dt, fixed_start=True)
        self.env_random = envs.Rooms(camera=w.camera(), dt=w.dt, fixed_start=False)
        self._walls = jax.tree.map(jnp.asarray, self.env_fixed.layout.walls)
        self._offsets = column_offsets(self.env_fixed.camera)
        cc = config.curiosity
        self.learner = Learner(config.learner, streams=cc.worlds)
        # the curious phase's learners: the same networks, Adam's Q step `curiosity.q_learning_rate`
        curious = dataclasses.replace(config.learner, q_learning_rate=cc.q_learning_rate)
        self.curious_learner = Learner(curious, streams=cc.worlds)
        dreamer = dataclasses.replace(config.dream_learner(), q_learning_rate=cc.q_learning_rate)
        self.dream_learner = Learner(dreamer, streams=cc.worlds)
        self._demo = jax.jit(self._collect_demo, static_argnums=1)
        bs = config.pretrain.batch
        self._model_step = jax.jit(
            lambda st, mem, k: self.learner.model_step(st, replay.sample(k, mem, bs))
        )
        self._imitation_step = jax.jit(
            lambda st, mem, k: self.learner.imitation_step(st, replay.sample(k, mem, bs))
        )
        half = bs - bs // 2
        self._dagger_step = jax.jit(
            lambda st, mem, labelled, k: self.learner.imitation_step(
                st,
                _join(
                    replay.sample(jax.random.fold_in(k, 0), mem, half),
                    replay.sample(jax.random.fold_in(k, 1), labelled, bs - half),
                ),
            )
        )
        self._relabel = jax.jit(self._collect_relabelled, static_argnums=2)
        self._model_chunk = self._model_updates
        self._imitation = self._imitation_updates
        self._curious = {}
        self._eval = {}
        self._q_eval = None

    @property
    def held_out_worlds(self) -> int:
        """How many demonstrator worlds are held out: `test_fraction` of them, at least one."""
        worlds, fraction = self.config.demo.worlds, self.config.pretrain.test_fraction
        if worlds < 2 or fraction <= 0:
            return 0
        return min(max(round(worlds * fraction), 1), worlds - 1)

    def split_demo(self, demo: replay.Batch) -> tuple[replay.Batch | None, replay.Batch]:
        """Demonstrations of [W, T, ...] as (the held-out worlds, the others), each [N, ...]."""
        n = self.held_out_worlds
        test = _flat(jax.tree.map(lambda x: x[:n], demo)) if n else None
        return test, _flat(jax.tree.map(lambda x: x[n:], demo))

    def agreement(self, q_params, batch: replay.Batch) -> float:
        """The fraction of `batch`'s states where argmaxₐ Q(s, a) is the demonstrated action."""
        if self._q_eval is None:
            self._q_eval = jax.jit(self.learner.q_values)
        hits = []
        for s in range(0, len(batch.action), 1024):
            q = self._q_eval(q_params, batch.image[s : s + 1024], batch.speeds[s : s + 1024])
            hits.append(np.asarray(jnp.argmax(q, -1) == batch.action[s : s + 1024]))
        return float(np.mean(np.concatenate(hits)))

    # one decision of one world: the new speeds, then `action_repeat` world steps
    def _act(self, env, state, speeds, action):
        w = self.config.world
        speeds = act.apply_action(speeds, action, step=w.speed_step, max_speed=w.max_speed)
        state = jax.lax.fori_loop(0, w.action_repeat, lambda _, s: env.step(s, speeds), state)
        return state, speeds

    def _demo_action(self, pose, speeds, plan):
        """The demonstrator's action at `pose` and `speeds`: (action int32 [], the new plan).

        The reactive follower reads the depths the frame at `pose` shows and keeps `plan`
        as it is; the waypoint explorer acts on the pose and its plan.
        """
        d, w = self.config.demo, self.config.world
        if d.reactive:
            depth = sensed_depth(pose, self._walls, self.env_fixed.camera)
            action = explorer_action(
                depth,
                speeds,
                self._offsets,
                cruise_speed=d.cruise_speed,
                turn_speed=d.turn_speed,
                wall_distance=d.wall_distance,
                opening_distance=d.opening_distance,
                arc_inner=d.arc_inner,
                arc_outer=d.arc_outer,
                speed_step=w.speed_step,
                max_speed=w.max_speed,
            )
            return action, plan
        return demonstrator_action(
            pose,
            speeds,
            plan,
            cruise_speed=d.cruise_speed,
            turn_speed=d.turn_speed,
            speed_step=w.speed_step,
            max_speed=w.max_speed,
        )

    def _drive(self, key, decisions: int, choose):
        """`demo.worlds` worlds from random poses for `decisions` decisions, the demonstrator's
        plan following the poses they reach.

        Args:
          key: the worlds' key (its first split) and the chooser's (its second).
          choose: `(key, t, images, speeds, labels) -> actions taken` [W], where `labels` are
            the demonstrator's actions at those states.

        Returns:
          (Batch of [W, T, ...] whose `action` is the demonstrator's label and whose next frame
          and speeds follow the action taken, the actions taken [W, T], rooms entered [T, W, 6]).
        """
        worlds = self.config.demo.worlds
        env = self.env_random
        k_reset, k_choose = jax.random.split(key)
        states = jax.vmap(env.reset)(jax.random.split(k_reset, worlds))
        plan = demonstrator_start(states.pipeline_state.pose)
        speeds = jnp.zeros((worlds, 2), jnp.float32)

        def body(carry, t):
            states, speeds, plan = carry
            label, plan = jax.vmap(self._demo_action)(states.pipeline_state.pose, speeds, plan)
            a = choose(k_choose, t, states.obs["image"], speeds, label)
            new_states, new_speeds = jax.vmap(lambda s, v, x: self._act(env, s, v, x))(
                states, speeds, a
            )
            out = replay.Batch(
                image=states.obs["image"],
                speeds=speeds,
                action=label,
                next_image=new_states.obs["image"],
                next_speeds=new_speeds,
            )
            return (new_states, new_speeds, plan), (out, a, new_states.pipeline_state.rooms_entered)

        carry = (states, speeds, plan)
        _, (batch, taken, entered) = jax.lax.scan(body, carry, jnp.arange(decisions))
        batch, taken = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), (batch, taken))
        return batch, taken, entered

    def _collect_demo(self, key, decisions: int):
        """The demonstrator in `demo.worlds` worlds from random poses: Batch of [W, T, ...].

        With `demo.noise` > 0 a drawn action replaces the demonstrator's that often; the
        batch records the demonstrator's action (its correction) at every state either way.
        """
        noise = self.config.demo.noise

        def choose(k, t, image, speeds, label):
            if noise <= 0:
                return label
            k_slip, k_action = jax.random.split(jax.random.fold_in(k, t))
            slip = jax.random.uniform(k_slip, label.shape) < noise
            random = jax.random.randint(k_action, label.shape, 0, act.NUM_ACTIONS)
            return jnp.where(slip, random, label).astype(jnp.int32)

        batch, _, entered = self._drive(key, decisions, choose)
        return batch, entered[-1]

    def _collect_relabelled(self, q_params, key, decisions: int):
        """A DAgger round's data: the Q-policy drives, the demonstrator labels what it sees.

        `demo.worlds` worlds from random poses; at each decision the imitation policy acts
        (ε-greedy with `dagger_epsilon`) while the demonstrator's plan follows the poses the
        policy reaches and names the action it would take there.

        Returns:
          (Batch [W·T, ...] whose `action` is the demonstrator's label and whose next frame
          and speeds follow the action taken, the actions taken int32 [W·T]).

        References:
          Ross, Gordon & Bagnell, "A Reduction of Imitation Learning and Structured
          Prediction to No-Regret Online Learning", 2011 (DAgger, with β = 0 after the
          first round).
        """
        eps = self.config.pretrain.dagger_epsilon

        def choose(k, t, image, speeds, label):
            q = self.learner.q_values(q_params, image, speeds)
            return dqn.epsilon_greedy(jax.random.fold_in(k, t), q, eps)

        batch, taken, _ = self._drive(key, decisions, choose)
        return _flat(batch), taken.reshape(-1)

    def _dagger_updates(self, state: LearnerState, memory, labelled, key, steps: int):
        return _updates(self._dagger_step, state, key, steps, memory, labelled)

    # Training steps run as a Python loop of jitted steps, not inside `lax.scan`: XLA on CPU
    # runs these convolutions several times slower inside a loop (measured: 154 ms against 22 ms
    # a step for imitation), so only the cheap world steps are scanned.

    def _model_updates(self, state: LearnerState, memory, key, steps: int, batch_size: int):
        ae, fm = [], []
        for k in jax.random.split(key, steps):
            state, info = self._model_step(state, memory, k)
            ae.append(info.ae_loss)
            fm.append(info.fm_loss)
        return state, (jnp.stack(ae), jnp.stack(fm))

    def _imitation_updates(self, state: LearnerState, memory, key, steps: int):
        return _updates(self._imitation_step, state, key, steps, memory)

    def curious_chunk(self, learner: Learner):
        """The curious phase's chunk for `learner`: a loop of one jitted update each.

        An update: `decisions_per_update` decisions, each ε-greedy actions in every world,
        `action_repeat` world steps, the new transitions into the replay and their on-line
        reward into the running std; then one `train_step` on a batch sampled from the replay
        (compiled once per learner). After every `reset_every` updates the worlds go back to
        the start pose at rest and the running return restarts.

        Returns:
          `chunk(carry, start, key, fresh, length) -> (carry, series)`, where `series` holds,
          per update, the `TrainInfo`, the mean on-line reward of its decisions and the rooms
          entered in each world [W] (before a reset).
        """
        if id(learner) in self._curious:
            return self._curious[id(learner)]
        cc, bs = self.config.curiosity, self.config.pretrain.batch
        env = self.env_fixed

        def chunk(carry, start, key, fresh, length: int):
            outs = []
            for t in range(start, start + length):
                carry, out = update(carry, jnp.int32(t), key, fresh)
                outs.append(out)
            return carry, jax.tree.map(lambda *xs: jnp.stack(xs), *outs)

        def decide(c, k_act):
            lstate, memory, states, speeds = c
            images = states.obs["image"]
            q = learner.q_values(lstate.q, images, speeds)
            a = dqn.epsilon_greedy(k_act, q, cc.epsilon)
            new_states, new_speeds = jax.vmap(lambda s, v, x: self._act(env, s, v, x))(
                states, speeds, a
            )
            step = replay.Batch(
                image=images,
                speeds=speeds,
                action=a,
                next_image=new_states.obs["image"],
                next_speeds=new_speeds,
            )
            memory = replay.add(memory, step)
            online = learner.online_reward(lstate, step)
            lstate = learner.observe(lstate, online)
            lstate = learner.remember(lstate, step)
            return (lstate, memory, new_states, new_speeds), jnp.mean(online)

        def update(c, t, key, fresh):
            k_act, k_sample, k_train = jax.random.split(jax.random.fold_in(key, t), 3)
            if cc.decisions_per_update == 1:  # no loop: convolutions in a loop are slower
                c, online = decide(c, k_act)
            else:
                keys = jax.random.split(k_act, cc.decisions_per_update)
                c, online = jax.lax.scan(decide, c, keys)
                online = jnp.mean(online)
            lstate, memory, states, speeds = c
            lstate, info = learner.train_step(lstate, replay.sample(k_sample, memory, bs), k_train)
            entered = jnp.sum(states.pipeline_state.rooms_entered, axis=-1)
            reset = (t + 1) % cc.reset_every == 0
            states = jax.tree.map(lambda f, s: jnp.where(reset, f, s), fresh, states)
            speeds = jnp.where(reset, 0.0, speeds)
            rs = lstate.reward_std
            lstate = lstate._replace(reward_std=rs._replace(ret=jnp.where(reset, 0.0, rs.ret)))
            lstate = learner.forget(lstate, reset)
            out = (info, online, entered)
            return (lstate, memory, states, speeds), out

        update = jax.jit(update)
        self._curious[id(learner)] = chunk
        return chunk

    def evaluator(self, kind: str):
        """The jitted evaluation of a kind of policy: `random`, `demonstrator` or `q`."""
        if kind in self._eval:
            return self._eval[kind]
        ev, w = self.config.evaluation, self.config.world
        decisions = w.decisions(ev.seconds)
        env = self.env_fixed

        def evaluate(q_params, key):
            keys = jax.random.split(jax.random.fold_in(key, 0), ev.runs)
            states = jax.vmap(env.reset)(keys)
            speeds = jnp.zeros((ev.runs, 2), jnp.float32)
            plan = demonstrator_start(states.pipeline_state.pose)

            def body(carry, t):
                states, speeds, plan = carry
                k_a, k_e = jax.random.split(jax.random.fold_in(key, t + 1))
                random = jax.random.randint(k_a, (ev.runs,), 0, act.NUM_ACTIONS)
                if kind == "random":
                    a = random
                elif kind == "demonstrator":
                    a, plan = jax.vmap(self._demo_action)(states.pipeline_state.pose, speeds, plan)
                    slip = jax.random.uniform(k_e, (ev.runs,)) < ev.epsilon
                    a = jnp.where(slip, random, a)
                else:
                    q = self.learner.q_values(q_params, states.obs["image"], speeds)
                    a = dqn.epsilon_greedy(k_e, q, ev.epsilon)
                states, speeds = jax.vmap(lambda s, v, x: self._act(env, s, v, x))(
                    states, speeds, a.astype(jnp.int32)
                )
                return (states, speeds, plan), states.pipeline_state.pose[:, :2]

            (states, _, _), poses = jax.lax.scan(
                body, (states, speeds, plan), jnp.arange(decisions)
            )
            return states.pipeline_state.rooms_entered, poses

        fn = jax.jit(evaluate)
        self._eval[kind] = fn
        return fn


# --- the run ------------------------------------------------------------------------------------


def _log(progress: bool, text: str) -> None:
    if progress:
        sys.stderr.write(f"[curio rooms] {text}\n")
        sys.stderr.flush()


def _window_mean(x: np.ndarray, window: int = 100) -> np.ndarray:
    x = np.asarray(x, np.float64)
    n = len(x) // window
    if n == 0:
        return np.array([x.mean()]) if len(x) else x
    return x[: n * window].reshape(n, window).mean(axis=1)


def _updates(step, state, key, steps: int, *data):
    """`steps` calls of the jitted `step(state, *data, key) -> (state, loss)`, a key each from
    `key`: the final state and the losses [steps]."""
    losses = []
    for k in jax.random.split(key, steps):
        state, loss = step(state, *data, k)
        losses.append(loss)
    return state, jnp.stack(losses) if losses else jnp.zeros(0)


def _flat(batch):
    """[W, T, ...] → [W·T, ...]."""
    return jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), batch)


def _join(a, b):
    """Two batches as one, a's then b's."""
    return jax.tree.map(lambda x, y: jnp.concatenate([x, y]), a, b)


def _runs_rooms(per_world: np.ndarray, reset_every: int) -> np.ndarray:
    """Rooms entered in each complete run of the curious phase: the counts at the update before
    each reset, from per-update counts [U, W], as int [runs · W] (run-major)."""
    return np.asarray(per_world)[reset_every - 1 :: reset_every].reshape(-1).astype(int)


def _concat(parts):
    return jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *parts)


def _curious(ph: _Phases, name: str, lrn: Learner, start, k_init, k_run, fresh_worlds, *, progress):
    """The curious phase of one learner from `start`: (final state, curves, rooms per run).

    The running std, the update count, the lagging models and the episodic memory start
    afresh; the parameters and optimiser states are `start`'s.
    """
    cc = ph.config.curiosity
    t0 = time.perf_counter()
    chunk = ph.curious_chunk(lrn)
    carry = (
        start._replace(
            reward_std=lrn.init(k_init).reward_std,
            step=jnp.int32(0),
            model_lag=start.model,
            episodic_size=jnp.int32(0),
        ),
        replay.init(cc.memories),
        fresh_worlds,
        jnp.zeros((cc.worlds, 2), jnp.float32),
    )
    parts, t = [], 0
    while t < cc.updates:
        length = min(cc.chunk, cc.updates - t)
        carry, series = chunk(carry, t, k_run, fresh_worlds, length)
        parts.append(jax.device_get(series))
        t += length
        so_far = _runs_rooms(np.concatenate([p[2] for p in parts]), cc.reset_every)
        _log(
            progress,
            f"{name}: {t}/{cc.updates} updates ({t * cc.decisions_per_update} decisions), "
            f"{len(so_far)} runs done, {np.mean(so_far) if len(so_far) else 0:.2f} rooms "
            f"entered a run; {time.perf_counter() - t0:.0f} s",
        )
    (info, online, per_world) = _concat(parts)
    curves = {
        "ae_loss": info.ae_loss,
        "fm_loss": info.fm_loss,
        "q_loss": info.q_loss,
        "reward": online,
        "dream_reward": info.dream_reward,
        "rooms_entered": per_world.mean(axis=-1),  # mean over the worlds
    }
    return carry[0], curves, _runs_rooms(per_world, cc.reset_every)


def _imitate(ph: _Phases, state: LearnerState, memory, k_imit, *, progress=False, stage=None):
    """Imitation updates, then the DAgger rounds: (state, losses [U], on-policy agreement).

    `stage(name, state, on-policy agreement so far)`, if given, is called after the plain
    updates and after each round.
    """
    pc, w = ph.config.pretrain, ph.config.world
    state, imit_loss = ph._imitation(state, memory, k_imit, pc.imitation_updates)
    if stage is not None:
        stage("imitation", state, [])
    imit_loss = [np.asarray(imit_loss)]
    labelled = replay.init(pc.memories) if pc.dagger_rounds else None
    on_policy: list[float] = []
    dagger_keys = jax.random.split(jax.random.fold_in(k_imit, 1), max(pc.dagger_rounds, 1))
    for r in range(pc.dagger_rounds):
        k_drive, k_updates = jax.random.split(dagger_keys[r])
        batch, taken = ph._relabel(state.q, k_drive, w.decisions(pc.dagger_seconds))
        on_policy.append(float(jnp.mean(taken == batch.action)))
        labelled = replay.add(labelled, batch)
        state, loss = ph._dagger_updates(state, memory, labelled, k_updates, pc.dagger_updates)
        imit_loss.append(np.asarray(loss))
        _log(
            progress,
            f"DAgger round {r + 1}: the imitation policy agreed with the demonstrator on "
            f"{on_policy[-1]:.3f} of the states it drove to; {pc.dagger_updates} updates",
        )
        if stage is not None:
            stage(f"dagger_{r + 1}", state, list(on_policy))
    return state, np.concatenate(imit_loss), on_policy


def imitation_stages(config: RoomsConfig) -> dict[str, dict[str, Any]]:
    """Imitation alone, evaluated after the plain updates and after each DAgger round.

    The same demonstrations, keys and evaluation as `run` (the autoencoder is not trained:
    imitation does not use it), plus `random` and `demonstrator` under the same keys.

    Returns:
      {stage: {"rooms": rooms entered per run [runs], "agreement": held-out agreement,
      "on_policy": agreement on the states the policy drove to in the rounds so far}}, the
      stages "random", "demonstrator", "imitation", "dagger_1", ….
    """
    config = _with_world_speeds(config)
    ph = _Phases(config)
    pc, w = config.pretrain, config.world
    k_demo, k_init, _, k_imit, _, k_eval = jax.random.split(jax.random.PRNGKey(config.seed), 6)
    demo, _ = ph._demo(k_demo, w.decisions(config.demo.seconds))
    test, train = ph.split_demo(demo)
    memory = replay.add(replay.init(pc.memories), train)
    state = ph.learner.init(k_init)
    out: dict[str, dict[str, Any]] = {}

    def evaluate(name, kind, q_params):
        k = jax.random.fold_in(k_eval, POLICIES.index(name))
        entered, _ = ph.evaluator(kind)(q_params, k)
        return np.sum(np.asarray(entered), -1).astype(int).tolist()

    for name in ("random", "demonstrator"):
        out[name] = {"rooms": evaluate(name, name, state.q), "agreement": 1.0, "on_policy": []}

    def stage(name, st, on_policy):
        agreement = ph.agreement(st.q, test) if test is not None else float("nan")
        out[name] = {
            "rooms": evaluate("imitation", "q", st.q),
            "agreement": agreement,
            "on_policy": on_policy,
        }

    _imitate(ph, state, memory, k_imit, stage=stage)
    return out


def run(
    config: RoomsConfig,
    out: str | pathlib.Path,
    *,
    overwrite: bool = False,
    config_text: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run every phase and write the run directory.

    `out` gets `config.toml`, `config.json`, orbax checkpoints in `checkpoints/` (step 0: the
    pre-trained learner; step 1: every trained learner by policy), `curves.npz`,
    `fig4_imitation_loss.png`, `fig5_autoencoder_loss.png`, `fig6_q_loss.png`,
    `fig7_prediction_error.png`, `rooms.png` (rooms entered per policy), `trajectories.png`
    and `metrics.json`.

    Args:
      config: the experiment.
      out: the run directory.
      overwrite: replace a run already in `out` (otherwise that is an error and nothing in
        `out` is touched).
      config_text: the TOML text to save (default: written from `config`).
      progress: per-phase progress lines on stderr.

    Returns:
      the metrics dict.
    """
    from curio.agents.checkpoint import Checkpointer

    config = _with_world_speeds(config)
    out = pathlib.Path(out)
    earlier = [out / n for n in ("checkpoints", "metrics.json", "curves.npz") if (out / n).exists()]
    if earlier and not overwrite:
        raise ValueError(
            f"{out} already holds a run; replace it with --overwrite or choose another --out"
        )
    files = [
        load_demonstrations(f, speed_step=config.world.speed_step, max_speed=config.world.max_speed)
        for f in config.demo.files
    ]
    for path in earlier:
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.toml").write_text(config_text or _to_toml(config))
    (out / "config.json").write_text(json.dumps(dataclasses.asdict(config), indent=2))

    timings: dict[str, float] = {}
    started = time.perf_counter()
    ph = _Phases(config)
    w, pc, cc = config.world, config.pretrain, config.curiosity
    key = jax.random.PRNGKey(config.seed)
    k_demo, k_init, k_model, k_imit, k_cur, k_eval = jax.random.split(key, 6)

    # 1. demonstrations
    t0 = time.perf_counter()
    demo_steps = w.decisions(config.demo.seconds)
    demo, demo_entered = ph._demo(k_demo, demo_steps)
    test, train = ph.split_demo(demo)
    if files:
        train = _concat([train, *files])
    memory = replay.add(replay.init(pc.memories), train)
    timings["demonstrations"] = time.perf_counter() - t0
    demo_rooms = float(np.mean(np.sum(np.asarray(demo_entered), axis=-1)))
    _log(
        progress,
        f"demonstrations: {config.demo.worlds} worlds × {demo_steps} decisions "
        f"({int(memory.size)} memories, {sum(len(f.action) for f in files)} from "
        f"files); {timings['demonstrations']:.1f} s",
    )

    # 2. pre-training: the curiosity module, then imitation
    t0 = time.perf_counter()
    learner = ph.learner
    fresh = learner.init(k_init)
    state = fresh
    test_images = (test.image if test is not None else train.image)[:: max(1, 1)][:512]
    ae_train, fm_train, ae_test, test_at = [], [], [], []
    done = 0
    test_loss = jax.jit(learner.ae_loss)  # made once: a new jit wrapper each time retraces
    keys = jax.random.split(k_model, max(1, -(-pc.model_updates // pc.test_every)))
    for i in range(len(keys)):
        steps = min(pc.test_every, pc.model_updates - done)
        if steps <= 0:
            break
        state, (a_l, f_l) = ph._model_chunk(state, memory, keys[i], steps, pc.batch)
        done += steps
        ae_train.append(np.asarray(a_l))
        fm_train.append(np.asarray(f_l))
        ae_test.append(float(test_loss(state.model, test_images)))
        test_at.append(done)
    ae_train = np.concatenate(ae_train) if ae_train else np.zeros(0)
    fm_train = np.concatenate(fm_train) if fm_train else np.zeros(0)
    timings["pretrain_model"] = time.perf_counter() - t0
    _log(
        progress,
        f"pre-training the autoencoder and forward model: {pc.model_updates} updates; "
        f"{timings['pretrain_model']:.1f} s",
    )
    t0 = time.perf_counter()
    state, imit_loss, on_policy = _imitate(ph, state, memory, k_imit, progress=progress)
    timings["pretrain_imitation"] = time.perf_counter() - t0
    n_test = ph.held_out_worlds
    agreement = {
        "on_policy": on_policy,
        "test": ph.agreement(state.q, test) if test is not None else float("nan"),
        "train": ph.agreement(state.q, _flat(jax.tree.map(lambda x: x[n_test:][:, :200], demo))),
    }
    _log(
        progress,
        f"imitation: {pc.imitation_updates} updates"
        + (f" and {pc.dagger_rounds} DAgger rounds" if pc.dagger_rounds else "")
        + ", agreement with the demonstrator "
        f"{agreement['test']:.3f} on held-out states; "
        f"{timings['pretrain_imitation']:.1f} s",
    )
    pretrained = state

    # 3. curiosity
    wanted = config.evaluation.policies
    starts = {
        "curiosity": (ph.curious_learner, fresh),
        "imitation_curiosity": (ph.curious_learner, pretrained),
        "dream": (ph.dream_learner, pretrained),
    }
    trained: dict[str, LearnerState] = {"imitation": pretrained}
    curves: dict[str, dict[str, np.ndarray]] = {}
    learning_rooms: dict[str, np.ndarray] = {}  # rooms entered in each run of the curious phase
    fresh_worlds = jax.vmap(ph.env_fixed.reset)(jax.random.split(k_cur, cc.worlds))
    for index, (name, (lrn, start)) in enumerate(starts.items()):
        if name not in wanted:
            continue
        t0 = time.perf_counter()
        k_run = jax.random.fold_in(k_cur, index)
        trained[name], curves[name], learning_rooms[name] = _curious(
            ph, name, lrn, start, k_init, k_run, fresh_worlds, progress=progress
        )
        timings[name] = time.perf_counter() - t0

    with Checkpointer(out / "checkpoints", max_to_keep=None) as ckpt:
        ckpt.save(0, {"model": pretrained.model, "q": pretrained.q})
        ckpt.save(1, {n: {"model": s.model, "q": s.q} for n, s in trained.items()})

    # 4. evaluation
    ev = config.evaluation
    rooms: dict[str, np.ndarray] = {}
    poses: dict[str, np.ndarray] = {}
    for name in wanted:
        t0 = time.perf_counter()
        kind = name if name in ("random", "demonstrator") else "q"
        q_params = trained[name].q if kind == "q" else pretrained.q
        # each policy its own key whatever else is evaluated, so that its runs do not change
        # with the list (rooms entered vary a lot with the runs' ε draws alone)
        k_policy = jax.random.fold_in(k_eval, POLICIES.index(name))
        entered, path = ph.evaluator(kind)(q_params, k_policy)
        rooms[name] = np.asarray(entered)
        poses[name] = np.asarray(path)
        timings[f"eval_{name}"] = time.perf_counter() - t0
        _log(
            progress,
            f"evaluation {name}: {np.sum(rooms[name], -1).mean():.2f} rooms of 6 "
            f"(mean of {ev.runs}); {timings[f'eval_{name}']:.1f} s",
        )

    timings["total"] = time.perf_counter() - started
    metrics = _metrics(
        config,
        rooms,
        ae_train,
        fm_train,
        ae_test,
        imit_loss,
        curves,
        agreement,
        demo_rooms,
        timings,
        learning_rooms,
    )
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    np.savez_compressed(
        out / "curves.npz",
        ae_train=ae_train,
        fm_train=fm_train,
        ae_test=np.asarray(ae_test),
        ae_test_at=np.asarray(test_at),
        imitation_loss=imit_loss,
        **{f"{p}_{k}": v for p, c in curves.items() for k, v in c.items()},
        **{f"rooms_{p}": v for p, v in rooms.items()},
        **{f"rooms_while_learning_{p}": v for p, v in learning_rooms.items()},
    )
    _log(progress, "drawing the figures")
    _plots(out, config, ae_train, ae_test, test_at, imit_loss, curves, rooms, poses, metrics)
    _log(progress, f"done in {timings['total']:.0f} s")
    return metrics


def binomial_test(successes: int, trials: int, p0: float) -> float:
    """Exact one-sided binomial test: P(X ≥ successes) for X ~ Binomial(trials, p0).

    The rooms a run enters are not independent trials (the paper's footnote 3 says so), so
    read it as the z-test's exact counterpart under the same assumption, not as more.

    >>> round(binomial_test(76, 96, 0.5), 12) < 1e-8
    True
    """
    from scipy import stats

    if trials < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    return float(stats.binomtest(int(successes), int(trials), p0, alternative="greater").pvalue)


def _rooms_entry(counts: np.ndarray, p0: float | None) -> dict[str, Any]:
    """metrics.json's summary of rooms entered per run; the tests against random only with its
    rate `p0`, and the paper's z against p = 0.5 always.

    `p_value_vs_random` is the exact one-sided binomial test against `p0`; `z_vs_random` and
    `p_z_vs_random` the z-test against it; `z_vs_half`, `p_z_vs_half` the paper's z-test
    against 0.5. `sd` is the sample standard deviation over runs (`sd_ddof` = 1), `ci95` the
    95 % confidence interval of the mean (Student's t over runs).
    """
    c = np.asarray(counts)
    n = len(c)
    entry: dict[str, Any] = {
        "mean": float(c.mean()) if n else None,
        "sd": float(c.std(ddof=1)) if n > 1 else (0.0 if n else None),
        "sd_ddof": 1,
        "runs": n,
        "p_value_vs_random": None,
        "z_vs_random": None,
        "p_z_vs_random": None,
        "z_vs_half": None,
        "p_z_vs_half": None,
        "rate": float(c.sum() / (NUM_ROOMS * n)) if n else None,
        "per_run": c.astype(int).tolist(),
        "ci95": None,
    }
    if n > 1:
        from scipy import stats

        half = float(stats.t.ppf(0.975, n - 1) * c.std(ddof=1) / math.sqrt(n))
        entry["ci95"] = [float(c.mean()) - half, float(c.mean()) + half]

    def finite(z):
        return z if math.isfinite(z) else str(z)

    if n:
        k, trials = int(c.sum()), NUM_ROOMS * n
        z, p = z_test(k, trials, 0.5)
        entry["z_vs_half"], entry["p_z_vs_half"] = finite(z), p
        if p0 is not None:
            entry["p_value_vs_random"] = binomial_test(k, trials, p0)
            z, p = z_test(k, trials, p0)
            entry["z_vs_random"], entry["p_z_vs_random"] = finite(z), p
    return entry


def _metrics(
    config,
    rooms,
    ae_train,
    fm_train,
    ae_test,
    imit_loss,
    curves,
    agreement,
    demo_rooms,
    timings,
    learning_rooms,
):
    runs = config.evaluation.runs
    counts = {p: np.sum(r, axis=-1) for p, r in rooms.items()}
    if "random" not in counts:
        raise ValueError(
            "evaluation.policies must include 'random': every p-value is against the rate "
            f"random shows (got {sorted(counts)})"
        )
    p0 = float(counts["random"].sum() / (NUM_ROOMS * runs))
    out: dict[str, Any] = {"rooms": {p: _rooms_entry(c, p0) for p, c in counts.items()}}
    out["random_rate"] = p0
    out["paper_M_reached"] = {p: bool(v["mean"] >= 4.75) for p, v in out["rooms"].items()}
    # the paper's own count: the runs of the curious phase itself; tested against random's
    # rate only when a run lasts as long as an evaluation run
    w, cc = config.world, config.curiosity
    same_length = cc.run_decisions == w.decisions(config.evaluation.seconds)
    out["rooms_while_learning"] = {
        p: _rooms_entry(c, p0 if same_length else None) for p, c in learning_rooms.items()
    }
    out["rooms_while_learning_seconds"] = cc.run_decisions * w.decision_seconds

    def last(x, n=100):
        x = np.asarray(x)
        return float(np.mean(x[-n:])) if len(x) else float("nan")

    final = {
        "imitation_loss": last(imit_loss),
        "imitation_agreement_test": agreement["test"],
        "imitation_agreement_train": agreement["train"],
        "dagger_on_policy_agreement": agreement["on_policy"],
        "ae_train_loss": last(ae_train),
        "ae_test_loss": float(ae_test[-1]) if ae_test else float("nan"),
        "fm_train_loss": last(fm_train),
    }
    for policy, c in curves.items():
        final[f"{policy}_q_loss"] = last(c["q_loss"])
        final[f"{policy}_prediction_error"] = last(c["fm_loss"])
        final[f"{policy}_ae_loss"] = last(c["ae_loss"])
        final[f"{policy}_reward"] = last(c["reward"])
        if config.dream_learner().dream_horizon and policy == "dream":
            final["dream_imagined_reward"] = last(c["dream_reward"])
    out["final"] = final
    out["settings"] = {
        "decision_seconds": w.decision_seconds,
        "eval_seconds": config.evaluation.seconds,
        "eval_decisions": w.decisions(config.evaluation.seconds),
        "demo_rooms_entered_mean": demo_rooms,
    }
    out["timings_s"] = timings
    return out


def _save(fig, path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _rooms_plot(out, config, metrics) -> None:
    """`rooms.png`: rooms entered per policy, in the evaluation and in the curious phase's runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.8))
    names = list(metrics["rooms"])
    x = np.arange(len(names))
    learning = metrics["rooms_while_learning"]
    width = 0.4
    both = {n: bool(learning.get(n, {}).get("runs")) for n in names}  # two bars side by side
    for side, label, table, color in (
        (-1, "evaluation (learning off)", metrics["rooms"], "tab:blue"),
        (1, "the curious phase's own runs", learning, "tab:orange"),
    ):
        for i, n in enumerate(names):
            entry = table.get(n)
            if not entry or not entry["runs"]:
                continue
            offset = side * width / 2 if both[n] else 0.0
            lo, hi = entry.get("ci95") or (entry["mean"], entry["mean"])
            ax.bar(
                x[i] + offset,
                entry["mean"],
                width,
                yerr=[[entry["mean"] - lo], [hi - entry["mean"]]],
                capsize=3,
                color=color,
                label=label,
            )
            label = None
            if entry["p_value_vs_random"] is not None:
                ax.text(
                    x[i] + offset,
                    entry["mean"] + 0.1,
                    f"p={entry['p_value_vs_random']:.2g}",
                    ha="center",
                    fontsize=6,
                )
    ax.axhline(4.75, color="tab:red", ls="--", label="paper, M = 4.75")
    ax.set_xticks(x, names)
    cc = config.curiosity
    ax.set(
        ylim=(0, 6.5),
        ylabel="rooms entered of 6 (mean, 95 % CI)",
        title=f"{config.evaluation.runs} runs of {config.evaluation.seconds:.0f} s per policy; "
        f"while learning, {cc.runs} runs of {metrics['rooms_while_learning_seconds']:.0f} s",
    )
    ax.tick_params(axis="x", rotation=20)
    ax.legend(loc="upper right", fontsize=8)
    _save(fig, pathlib.Path(out) / "rooms.png")


def _plots(out, config, ae_train, ae_test, test_at, imit_loss, curves, rooms, poses, metrics):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def save(fig, name):
        _save(fig, out / name)

    window = 100
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(np.arange(len(_window_mean(imit_loss))) * window, _window_mean(imit_loss))
    ax.set(
        xlabel="imitation update (DAgger rounds' updates after the plain ones)",
        ylabel="imitation loss, ½‖targets − Q(s, ·)‖²\n(mean of 100 updates)",
        title="Fig. 4: Q-network imitating the demonstrator",
    )
    save(fig, "fig4_imitation_loss.png")

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(np.arange(len(_window_mean(ae_train))) * window, _window_mean(ae_train), label="train")
    ax.plot(test_at, ae_test, label="test")
    ax.set(
        xlabel="pre-training update",
        ylabel="reconstruction loss per frame,\n½‖s − φ′(φ(s))‖² (train: mean of 100)",
        title="Fig. 5: autoencoder loss",
    )
    ax.legend()
    save(fig, "fig5_autoencoder_loss.png")

    for name, key, title, ylabel in (
        (
            "fig6_q_loss.png",
            "q_loss",
            "Fig. 6: Q-network loss while curious",
            "Q-learning loss, ½(y − Q(s, a))²",
        ),
        (
            "fig7_prediction_error.png",
            "fm_loss",
            "Fig. 7: forward-model prediction error",
            "prediction error, ½‖φ(s′) − θ(φ(s), a)‖²",
        ),
    ):
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for policy, c in curves.items():
            m = _window_mean(c[key])
            ax.plot(np.arange(len(m)) * window, m, label=policy)
        ax.set(
            xlabel="curious update (the paper's epoch)",
            ylabel=f"{ylabel}\n(mean of 100 updates)",
            title=title,
        )
        if curves:
            ax.legend()
        save(fig, name)

    _rooms_plot(out, config, metrics)

    from curio.envs.rooms import rooms_layout

    segs = rooms_layout().walls.segments
    fig, axes = plt.subplots(len(poses), 1, figsize=(7, 3.0 * len(poses)), squeeze=False)
    for ax, (name, path) in zip(axes[:, 0], poses.items(), strict=True):
        for x0, y0, x1, y1 in segs:
            ax.plot([x0, x1], [y0, y1], color="k", lw=1)
        entered = np.sum(rooms[name], axis=-1)
        for r in range(min(4, path.shape[1])):
            ax.plot(path[:, r, 0], path[:, r, 1], lw=0.7, label=f"run {r + 1}: {entered[r]} rooms")
        ax.plot(*path[0, 0], "k^", ms=5, label="start")
        ax.set(
            aspect="equal",
            xlabel="x (m)",
            ylabel="y (m)",
            title=f"{name}: runs 1–4 of {path.shape[1]} "
            f"({config.evaluation.seconds:.0f} s each, learning off)",
        )
        ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7)
    save(fig, "trajectories.png")


def _to_toml(config: RoomsConfig) -> str:
    lines = [f"seed = {config.seed}", ""]
    sections = {**{k: getattr(config, k) for k in _SECTIONS}, "dream": config.dream_learner()}
    for section, values in sections.items():
        lines.append(f"[{section}]")
        for key, value in dataclasses.asdict(values).items():
            if isinstance(value, bool):
                text = "true" if value else "false"
            elif isinstance(value, tuple | list):
                text = json.dumps(list(value))
            else:
                text = repr(value)
            lines.append(f"{key} = {text}")
        lines.append("")
    return "\n".join(lines)
