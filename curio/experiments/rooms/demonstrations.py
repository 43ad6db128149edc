"""Seed B's demonstrations (section III): the scripted demonstrators, the demonstration phase,
tele-operation recordings and keyboard tele-operation.

Two demonstrators stand in for the paper's four people: the waypoint explorer
(`demonstrator_action`), which acts on its pose and a hidden plan, and the reactive wall
follower (`explorer_action`), which acts on the depths the frame shows and the wheel speeds.
`collect_demonstrations` drives one of them in worlds from random poses; `drive` is the loop
both it and DAgger's relabelling (`pretraining.relabel`) run.
"""

from __future__ import annotations

import functools
import pathlib
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from curio.experiments.rooms.worlds import Setup, take_action
from curio.models import actions as act
from curio.models import replay
from curio.models.networks import IMAGE_SHAPE

if TYPE_CHECKING:
    from curio.experiments.rooms.config import RoomsConfig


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
PATIENCE = 400  # decisions at one waypoint (48 s) before the demonstrator gives up on it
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
    reached = (dist < _REACHED) | (plan.patience >= PATIENCE)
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
    return towards(jnp.stack([left, right]), speeds, speed_step, max_speed), plan


def towards(goal: jax.Array, speeds: jax.Array, speed_step: float, max_speed: float):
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
WALL_SIDE = (40.0, 60.0)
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
      which `towards` cycles.
    """
    deg = np.degrees(np.asarray(offsets))
    off = jnp.asarray(offsets)
    forward, lateral = depth * jnp.cos(off), depth * jnp.sin(off)
    in_path = (jnp.abs(lateral) < _BODY) & (forward > 0)
    front = jnp.min(jnp.where(in_path, forward, 1e3))
    side = jnp.asarray((deg >= WALL_SIDE[0]) & (deg <= WALL_SIDE[1]))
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
    return towards(goal, speeds, speed_step, max_speed)


# --- the demonstration phase ----------------------------------------------------------------------


def demo_action(setup: Setup, pose: jax.Array, speeds: jax.Array, plan: DemoState):
    """The configured demonstrator's action at `pose` and `speeds`: (action int32 [], new plan).

    The reactive follower (`demo.reactive`) reads the depths the frame at `pose` shows and
    keeps `plan` as it is; the waypoint explorer acts on the pose and its plan.
    """
    d, w = setup.config.demo, setup.config.world
    if d.reactive:
        camera = setup.env_fixed.camera
        depth = sensed_depth(pose, setup.walls, camera)
        action = explorer_action(
            depth,
            speeds,
            column_offsets(camera),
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


def drive(key: jax.Array, setup: Setup, decisions: int, choose):
    """`demo.worlds` worlds from random poses for `decisions` decisions, the demonstrator's
    plan following the poses they reach.

    Args:
      key: the worlds' key (its first split) and the chooser's (its second).
      setup: the worlds (`env_random`) and the demonstrator's settings.
      decisions: decisions in every world.
      choose: `(key, t, images, speeds, labels) -> actions taken` [W], where `labels` are
        the demonstrator's actions at those states.

    Returns:
      (Batch of [W, T, ...] whose `action` is the demonstrator's label and whose next frame
      and speeds follow the action taken, the actions taken [W, T], rooms entered [T, W, 6]).
    """
    worlds = setup.config.demo.worlds
    env, world = setup.env_random, setup.config.world
    k_reset, k_choose = jax.random.split(key)
    states = jax.vmap(env.reset)(jax.random.split(k_reset, worlds))
    plan = demonstrator_start(states.pipeline_state.pose)
    speeds = jnp.zeros((worlds, 2), jnp.float32)

    def body(carry, t):
        states, speeds, plan = carry
        label, plan = jax.vmap(functools.partial(demo_action, setup))(
            states.pipeline_state.pose, speeds, plan
        )
        a = choose(k_choose, t, states.obs["image"], speeds, label)
        new_states, new_speeds = jax.vmap(lambda s, v, x: take_action(world, env, s, v, x))(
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


@functools.partial(jax.jit, static_argnames=("setup", "decisions"))
def collect_demonstrations(key: jax.Array, setup: Setup, decisions: int):
    """The demonstrator in `demo.worlds` worlds from random poses (phase 1).

    With `demo.noise` > 0 a drawn action replaces the demonstrator's that often; the batch
    records the demonstrator's action (its correction) at every state either way.

    Returns:
      (Batch of [W, T, ...], rooms entered at the end [W, 6]).
    """
    noise = setup.config.demo.noise

    def choose(k, t, image, speeds, label):
        if noise <= 0:
            return label
        k_slip, k_action = jax.random.split(jax.random.fold_in(k, t))
        slip = jax.random.uniform(k_slip, label.shape) < noise
        random = jax.random.randint(k_action, label.shape, 0, act.NUM_ACTIONS)
        return jnp.where(slip, random, label).astype(jnp.int32)

    batch, _, entered = drive(key, setup, decisions, choose)
    return batch, entered[-1]


# --- tele-operation recordings --------------------------------------------------------------------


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
    gives, and the watchdog did not hold the wheels in between. The `OUT/demo` of seed B's
    agent on the robot (`curio robot --agent rooms`) is read the same way, each transition
    with the action the wheels executed (its `learned_action`, which a hold's stop can make
    another than the one chosen).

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
    consecutive = np.diff(r["decision"]) == 1  # no decision lost in between
    if "learned_action" in r:
        # seed B's agent on the robot (`curio robot --agent rooms`): decision t + 1 records the
        # action the wheels executed from t (after a hold, the one that gave their speeds; −1
        # where none did or the port was down), as the agent learned it
        action = np.append(r["learned_action"][1:].astype(np.int32), -1)
        keep = (action[:-1] >= 0) & consecutive
    else:
        after = np.asarray(
            act.apply_action(
                jnp.asarray(speeds), jnp.maximum(action, 0), step=speed_step, max_speed=max_speed
            )
        )
        keep = (
            (action[:-1] >= 0)
            & consecutive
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
    from curio.experiments.rooms.config import RoomsConfig
    from curio.experiments.rooms.view import show_terminal

    config = config or RoomsConfig()
    w = config.world
    env = envs.Rooms(camera=w.camera(), dt=w.dt, fixed_start=True)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    state = reset(jax.random.key(seed))
    speeds = jnp.zeros(2, jnp.float32)
    show = show or show_terminal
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
