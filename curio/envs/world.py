"""A simulated iRobot Create with a webcam among walls, as a brax `Env`.

The pen and the rooms are this world with different walls (`Layout`). One step is one 30 ms cycle
of the robot: the Drive Direct command [left, right] in m/s is clipped to the Create's ±0.5 m/s,
the body moves along the exact arc of a differential drive and stops where it would touch a
wall, and the sensors are read as the Open Interface reports them, with the camera frame.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from flax import struct

from curio.envs import camera as cam
from curio.envs import create
from curio.envs.geometry import nearest_wall, wall_distance, wrap_angle

__all__ = ["CreateState", "CreateWorld", "Layout"]

# bisection steps that find how far along its arc the body can move before touching a wall
_BISECTIONS = 10
# the front bumper's two switches: the left one closes for contacts from 15° right of the heading
# round to 90° left, the right one mirrored, so a head-on contact closes both
_BUMPER_OVERLAP = np.deg2rad(15.0)
# the Create's wall sensor looks right from the front of the body and sees a wall within ~4 cm
_WALL_SENSOR_ANGLE = -np.pi / 2
_WALL_SENSOR_RANGE = 0.04


@dataclasses.dataclass(frozen=True)
class Layout:
    """The walls of a world, where a robot may start, and its rooms.

    Attributes:
      walls: WallSet of K segments.
      start_box: (x_min, y_min, x_max, y_max) of the area a random start is drawn from; the
        world keeps the body clear of the walls.
      start_pose: (x, y, θ) of the fixed start used for evaluation runs.
      rooms: (x_min, y_min, x_max, y_max) of each room, [R, 4]; R = 0 for a world without rooms.
      size: (width, height) of the world's bounding box, m, for plots.
    """

    walls: cam.WallSet
    start_box: tuple[float, float, float, float]
    start_pose: tuple[float, float, float]
    rooms: np.ndarray
    size: tuple[float, float]


@struct.dataclass
class CreateState:
    """The robot's state: brax's `pipeline_state` of a curio world.

    Attributes:
      pose: [x, y, θ], metres and radians (θ counter-clockwise from +x), [3].
      wheel_velocity: the requested [left, right] wheel velocities, m/s, [2].
      payload: load carried, kg, [].
      charge: battery charge, mAh, [].
      key: the world's raw PRNG key (uint32 [2]), from which sensor noise is drawn.
      room: index of the room the robot's centre is in, −1 outside every room, int32 [].
      rooms_entered: which rooms it has entered so far, bool [R].
      steps: steps since the reset, int32 [].
    """

    pose: jax.Array
    wheel_velocity: jax.Array
    payload: jax.Array
    charge: jax.Array
    key: jax.Array
    room: jax.Array
    rooms_entered: jax.Array
    steps: jax.Array


class CreateWorld(Env):
    """An iRobot Create with a forward-facing webcam in a world of walls (brax `Env` API).

    Observations are a dict named after the Create's sensor packets (what the robot shell
    produces from real bytes): `image` uint8 [H, W, C]; `bump` bool [left, right] (packet 7);
    `wall` bool (8); `distance` m and `angle` rad since the last step (19, 20, in SI units);
    `current` mA, negative while discharging (23); `voltage` mV (22); `charge` mAh (25);
    `velocity` the requested [left, right] m/s (41, 42). The world has no reward (0) and never
    ends an episode by itself (done = 0): wrap it in brax's `EpisodeWrapper` for episodes.

    Args:
      layout: the walls and start area.
      camera: the camera's static settings.
      body: the Create model (geometry and speed limit).
      battery: the battery model's constants.
      dt: the step, s (the paper's 30 ms cycle).
      fixed_start: start every reset at `layout.start_pose` instead of a pose drawn from the key.
    """

    def __init__(
        self,
        layout: Layout,
        camera: cam.Camera,
        *,
        body: create.Body = create.CREATE,
        battery: create.BatteryParams | None = None,
        dt: float = 0.03,
        fixed_start: bool = False,
    ):
        if not 0 < dt <= 1:
            raise ValueError(f"dt must be in (0, 1] seconds, got {dt}")
        self.layout = layout
        self.camera = camera
        self.body = body
        self.battery = create.BatteryParams() if battery is None else battery
        self.dt = float(dt)
        self.fixed_start = bool(fixed_start)
        self._walls = jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), layout.walls)
        self._rooms = jnp.asarray(layout.rooms, jnp.float32).reshape(-1, 4)

    # --- brax Env API ---------------------------------------------------------------------------

    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        """The shape of each observation, by name."""
        obs = jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs
        return {k: tuple(v.shape) for k, v in obs.items()}

    @property
    def action_size(self) -> int:
        """2: the Drive Direct command [left, right] in m/s."""
        return 2

    @property
    def backend(self) -> str:
        """curio's own kinematic pipeline (not one of brax's physics backends)."""
        return "curio"

    def reset(self, rng: jax.Array) -> State:
        """A robot at rest with a charged battery, at a pose drawn from `rng` (or the fixed one).

        Args:
          rng: a raw PRNG key, uint32 [2] (as brax's wrappers pass).
        """
        rng = _raw_key(rng)
        key, k_pose = jax.random.split(rng)
        if self.fixed_start:
            pose = jnp.asarray(self.layout.start_pose, jnp.float32)
        else:
            pose = self._random_pose(k_pose)
        num_rooms = self._rooms.shape[0]
        ps = CreateState(
            pose=pose,
            wheel_velocity=jnp.zeros(2, jnp.float32),
            payload=jnp.zeros((), jnp.float32),
            charge=jnp.asarray(0.9 * self.battery.capacity_mah, jnp.float32),
            key=key,
            room=jnp.int32(-1),
            rooms_entered=jnp.zeros((num_rooms,), bool),
            steps=jnp.int32(0),
        )
        ps = self._enter_rooms(ps)
        ps, obs = self._sense(
            ps, moved=jnp.float32(1.0), blocked=jnp.float32(0.0), bump=jnp.zeros(2, bool)
        )
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=ps, obs=obs, reward=zero, done=zero, metrics={}, info={})

    def step(self, state: State, action: jax.Array) -> State:
        """One 30 ms step under the Drive Direct command `action` = [left, right] m/s."""
        ps: CreateState = state.pipeline_state
        command = create.clip_command(jnp.asarray(action, jnp.float32), self.body)
        v_left, v_right = command[0], command[1]
        moved = self._free_fraction(ps.pose, v_left, v_right)
        pose = create.integrate(
            ps.pose, v_left, v_right, wheel_base=self.body.wheel_base, dt=moved * self.dt
        )
        blocked = 1.0 - moved
        bump = self._bump(pose, blocked)
        ps = ps.replace(pose=pose, wheel_velocity=command, steps=ps.steps + 1)
        ps = self._enter_rooms(ps)
        ps, obs = self._sense(ps, moved=moved, blocked=blocked, bump=bump)
        return state.replace(pipeline_state=ps, obs=obs)

    # --- curio's additions ----------------------------------------------------------------------

    def with_payload(self, state: State, kg) -> State:
        """The same state with a payload of `kg` kilograms on board (seed A's 5 lb is 2.3 kg)."""
        ps = state.pipeline_state
        return state.replace(pipeline_state=ps.replace(payload=jnp.asarray(kg, jnp.float32)))

    # --- internals ------------------------------------------------------------------------------

    def _random_pose(self, key) -> jax.Array:
        x0, y0, x1, y1 = self.layout.start_box
        k_xy, k_theta = jax.random.split(key)
        lo = jnp.array([x0, y0], jnp.float32)
        hi = jnp.array([x1, y1], jnp.float32)
        # draw a few candidates and keep the first clear of every wall (the boxes are chosen so
        # that nearly all are)
        xy = jax.random.uniform(k_xy, (8, 2), minval=lo, maxval=hi)
        margin = self.body.radius + 0.02
        clear = jax.vmap(lambda p: nearest_wall(p, self._walls.segments).distance)(xy) > margin
        xy = xy[jnp.argmax(clear)]
        theta = jax.random.uniform(k_theta, (), minval=-jnp.pi, maxval=jnp.pi)
        return jnp.concatenate([xy, theta[None]])

    def _clearance(self, pose) -> jax.Array:
        return wall_distance(pose[:2], self._walls.segments) - self.body.radius

    def _free_fraction(self, pose, v_left, v_right) -> jax.Array:
        """The largest fraction s of the step for which the body stays clear of every wall.

        If the whole step is clear, 1; otherwise a bisection along the arc, which keeps the
        body clear at every trial it accepts, so it stops short of the first contact by less
        than 2⁻¹⁰ of the step (15 µm at full speed).
        """

        def ok(s):
            at = create.integrate(
                pose, v_left, v_right, wheel_base=self.body.wheel_base, dt=s * self.dt
            )
            return self._clearance(at) >= 0

        def bisect(_, bounds):
            lo, hi = bounds
            mid = 0.5 * (lo + hi)
            clear = ok(mid)
            return jnp.where(clear, mid, lo), jnp.where(clear, hi, mid)

        lo, _ = jax.lax.fori_loop(0, _BISECTIONS, bisect, (jnp.float32(0.0), jnp.float32(1.0)))
        return jnp.where(ok(jnp.float32(1.0)), jnp.float32(1.0), lo)

    def _bump(self, pose, blocked) -> jax.Array:
        """[left, right] bumper switches: pressed when the body was stopped by a wall in front."""
        contact = nearest_wall(pose[:2], self._walls.segments)
        direction = jnp.arctan2(contact.point[1] - pose[1], contact.point[0] - pose[0])
        phi = wrap_angle(direction - pose[2])  # contact bearing, counter-clockwise positive
        pushed = (blocked > 0) & (contact.distance <= self.body.radius + 1e-3)
        left = pushed & (phi >= -_BUMPER_OVERLAP) & (phi <= np.pi / 2)
        right = pushed & (phi <= _BUMPER_OVERLAP) & (phi >= -np.pi / 2)
        return jnp.stack([left, right])

    def _enter_rooms(self, ps: CreateState) -> CreateState:
        if self._rooms.shape[0] == 0:
            return ps
        x, y = ps.pose[0], ps.pose[1]
        r = self._rooms
        inside = (x > r[:, 0]) & (y > r[:, 1]) & (x < r[:, 2]) & (y < r[:, 3])
        room = jnp.where(jnp.any(inside), jnp.argmax(inside), -1).astype(jnp.int32)
        return ps.replace(room=room, rooms_entered=ps.rooms_entered | inside)

    def _sense(self, ps: CreateState, *, moved, blocked, bump) -> tuple[CreateState, dict]:
        key, k_noise = jax.random.split(ps.key)
        noise = jax.random.normal(k_noise, (2,))  # the current's and the voltage's reading noise
        v_left, v_right = ps.wheel_velocity[0], ps.wheel_velocity[1]
        current = create.battery_current(
            self.battery,
            v_left=v_left,
            v_right=v_right,
            payload=ps.payload,
            blocked=blocked,
            noise=noise[0],
        )
        charge = create.battery_charge(self.battery, charge=ps.charge, current=current, dt=self.dt)
        voltage = create.battery_voltage(self.battery, charge=charge, current=current)
        voltage = voltage + 5.0 * noise[1]  # 5 mV sd of reading noise
        distance, angle = create.wheel_distance_angle(
            v_left, v_right, wheel_base=self.body.wheel_base, dt=moved * self.dt
        )
        wall_range = cam.range_sensor(ps.pose[:2], ps.pose[2], _WALL_SENSOR_ANGLE, self._walls)
        obs = {
            "image": cam.render(self.camera, ps.pose, self._walls),
            "bump": bump,
            "wall": wall_range - self.body.radius < _WALL_SENSOR_RANGE,
            "distance": jnp.asarray(distance, jnp.float32),
            "angle": jnp.asarray(angle, jnp.float32),
            "current": jnp.asarray(current, jnp.float32),
            "voltage": jnp.asarray(voltage, jnp.float32),
            "charge": jnp.asarray(charge, jnp.float32),
            "velocity": ps.wheel_velocity,
        }
        return ps.replace(key=key, charge=charge), obs


def _raw_key(rng: Any) -> jax.Array:
    """A raw uint32 [2] key from a raw key (what brax's wrappers pass) or a typed key."""
    if isinstance(rng, jax.Array) and jnp.issubdtype(rng.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(rng)
    rng = jnp.asarray(rng)
    if rng.dtype != jnp.uint32 or rng.shape != (2,):
        raise ValueError(
            f"rng: expected a PRNG key, uint32 [2] as jax.random.PRNGKey gives, "
            f"got {rng.dtype} {rng.shape}"
        )
    return rng
