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
from flax import struct

from curio.envs import camera as cam
from curio.envs import create
from curio.envs.base import Env, State
from curio.envs.geometry import (
    arc_point,
    closest_points,
    nearest_wall,
    sweep_disc,
    wall_distance,
)

__all__ = ["CreateState", "CreateWorld", "Layout", "SensorNoise", "WorldParams"]

# a blocked body stops this fraction of the step short of the contact (2 µm at full speed), so
# that it never rests exactly on a wall
_BACK_OFF = 2.0**-12
# walls first met within this fraction of the step of each other all stopped the body (a corner)
_SAME_CONTACT = 2.0**-10
# the front bumper's two switches: the left one closes for contacts from 15° right of the heading
# round to 80° left, the right one mirrored, so a head-on contact closes both and a wall the body
# only brushes along its side (at 90°) closes neither
_BUMPER_OVERLAP = np.deg2rad(15.0)
_BUMPER_SIDE = np.deg2rad(80.0)
# walls within this distance of the body where it stopped count as touching it (the bumper's give)
_CONTACT_TOLERANCE = 1e-3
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
class SensorNoise:
    """The sensors' noise as a real Create and a cheap webcam give it (a pytree of floats).

    The battery current's own noise is `BatteryParams.noise_sd` (20 mA); these are the rest.

    Attributes:
      pixel_sd: each pixel's temporal noise, grey levels of 255 (`camera.add_noise`). 3: a
        cheap webcam; a machine-vision camera varies by 4–5 levels peak to peak (sd ≈ 1.5).
      gain_sd: relative gain flicker of a whole frame, from automatic exposure and gain
        (`camera.add_noise`). 0.01: curio's estimate.
      current_resolution: the current reading's step, mA. The Open Interface sends packet 23
        as a signed 16-bit integer number of mA, so 1 (0 leaves the reading unrounded).
      wheel_speed_sd: each wheel's executed speed about the commanded one, m/s, a step, for a
        wheel commanded to turn (a stopped wheel stays still). 0.005 (5 mm/s, 2.5 % of 0.2 m/s):
        curio's estimate of the Create's speed control, which the OI does not specify; Drive
        Direct itself takes whole mm/s. The odometry (packets 19, 20) reports the executed
        speeds, the velocity packets (41, 42) the commanded ones.

    References:
      iRobot, "iRobot Create Open Interface (OI) Specification", 2006: packet 23 (Current, mA,
      signed 16 bits), Drive Direct (opcode 145, mm/s). See `camera.add_noise` for the camera.
    """

    pixel_sd: float = 3.0
    gain_sd: float = 0.01
    current_resolution: float = 1.0
    wheel_speed_sd: float = 0.005


@struct.dataclass
class WorldParams:
    """A world's physical parameters as a pytree (gymnax's `EnvParams`): `reset` and `step` take
    them, and default to the world's own (`CreateWorld.default_params`), so a step vmaps over
    bodies, batteries and sensor noise. The payload is the state's (`with_payload`).

    Build them with `CreateWorld.params(**changes)`, which checks that a body cannot cross a wall
    in one step at the world's `dt` (what the world's constructor checks of its own body).

    Attributes:
      wheel_base: the distance between the wheels, m (`create.Body.wheel_base`).
      radius: the body's radius, m.
      max_speed: each wheel's speed limit, m/s (Drive Direct's clip).
      battery: BatteryParams.
      noise: SensorNoise, or None where the world has no sensor noise: which of the two is fixed
        by the world (a world built with `noise=None` draws none), only the values may change.
    """

    wheel_base: Any
    radius: Any
    max_speed: Any
    battery: create.BatteryParams
    noise: SensorNoise | None = None


# no noise beyond the battery current's own: the worlds' sensors when `noise` is None
QUIET = SensorNoise(pixel_sd=0.0, gain_sd=0.0, current_resolution=0.0, wheel_speed_sd=0.0)


def quantize(value, resolution):
    """`value` rounded to a multiple of `resolution` (unchanged where resolution is 0).

        q(v) = resolution · round(v / resolution)

    Args:
      value: readings, [...].
      resolution: the step ≥ 0, [] or [...].
    """
    resolution = jnp.asarray(resolution, jnp.result_type(value))
    safe = jnp.where(resolution > 0, resolution, 1)
    return jnp.where(resolution > 0, safe * jnp.round(value / safe), value)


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
    """

    pose: jax.Array
    wheel_velocity: jax.Array
    payload: jax.Array
    charge: jax.Array
    key: jax.Array
    room: jax.Array
    rooms_entered: jax.Array


class CreateWorld(Env):
    """An iRobot Create with a forward-facing webcam in a world of walls (brax `Env` API).

    Observations are a dict named after the Create's sensor packets (what the robot shell
    produces from real bytes): `image` uint8 [H, W, C]; `bump` bool [left, right] (packet 7);
    `wall` bool (8); `distance` m and `angle` rad since the last step (19, 20, in SI units);
    `current` mA, negative while discharging (23); `voltage` mV (22); `charge` mAh (25);
    `velocity` the requested [left, right] m/s (42, 41). The world has no reward (0) and never
    ends an episode by itself (done = 0): wrap it in brax's `EpisodeWrapper` for episodes.

    Args:
      layout: the walls and start area.
      camera: the camera's static settings.
      body: the Create model (geometry and speed limit).
      battery: the battery model's constants.
      dt: the step, s (the paper's 30 ms cycle).
      fixed_start: start every reset at `layout.start_pose` instead of a pose drawn from the key.
      noise: the sensors' noise (`SensorNoise()`: a real Create and webcam); None, the
        default, for exact wheels and camera and an unrounded current (the battery current's
        own `noise_sd` applies either way).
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
        noise: SensorNoise | None = None,
    ):
        # the walls have no thickness: a step must be short next to the body, or it could jump
        # a wall between two clearance tests
        longest = body.radius / (4 * body.max_speed)
        if not 0 < dt <= longest:
            raise ValueError(
                f"dt must be in (0, {longest:.3f}] s for the {body.name} (a step of at most a "
                f"quarter of its radius at full speed), got {dt}"
            )
        self.layout = layout
        self.camera = camera
        self.body = body
        self.battery = create.BatteryParams() if battery is None else battery
        self.dt = float(dt)
        self.fixed_start = bool(fixed_start)
        if noise is not None and not isinstance(noise, SensorNoise):
            raise ValueError(f"noise: expected a SensorNoise or None, got {type(noise).__name__}")
        self.noise = noise
        # the camera's noise is read from one fixed normal sequence (see `camera.add_noise`)
        self._noise_field = None if noise is None else cam.noise_field(camera)
        self._walls = jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), layout.walls)
        self._rooms = jnp.asarray(layout.rooms, jnp.float32).reshape(-1, 4)

    @property
    def default_params(self) -> WorldParams:
        """The world's own parameters: its body's, its battery's and its sensor noise."""
        return WorldParams(
            wheel_base=self.body.wheel_base,
            radius=self.body.radius,
            max_speed=self.body.max_speed,
            battery=self.battery,
            noise=self.noise,
        )

    def params(self, **changes) -> WorldParams:
        """`default_params` with `changes` (fields of WorldParams), checked on the host.

        A change given as an array [N] (or a BatteryParams or SensorNoise with [N] fields) makes
        a batch of N: every other field is broadcast to [N] as well, so
        `jax.vmap(env.step, in_axes=(None, None, 0))(state, action, params)` steps N worlds.

        Raises:
          ValueError: an unknown field; noise given to a world without it, or None to one with
            it; a body that could cross a wall in one step (radius < 4 · max_speed · dt) or a
            non-positive size.
        """
        fields = [f.name for f in dataclasses.fields(WorldParams)]
        unknown = sorted(set(changes) - set(fields))
        if unknown:
            raise ValueError(f"unknown world parameters {unknown}; allowed: {fields}")
        params = self.default_params.replace(**changes)
        sizes = {np.shape(leaf)[0] for leaf in jax.tree.leaves(changes) if np.ndim(leaf) > 0}
        if len(sizes) > 1:
            raise ValueError(f"the changes' batches differ in size: {sorted(sizes)}")
        if sizes:
            (n,) = sizes
            params = jax.tree.map(
                lambda leaf: np.broadcast_to(np.asarray(leaf, np.float32), (n,)), params
            )
        self._check_noise(params)
        radius, speed = np.asarray(params.radius), np.asarray(params.max_speed)
        wheel_base = np.asarray(params.wheel_base)
        if np.any(radius <= 0) or np.any(speed <= 0) or np.any(wheel_base <= 0):
            raise ValueError("radius, max_speed and wheel_base must be positive")
        if np.any(4 * speed * self.dt > radius):
            raise ValueError(
                f"a body of radius {radius} m at up to {speed} m/s could cross a wall in one "
                f"step of {self.dt} s: radius must be at least 4 · max_speed · dt"
            )
        return params

    def _resolve(self, params: WorldParams | None) -> WorldParams:
        if params is None:
            return self.default_params
        self._check_noise(params)
        return params

    def _check_noise(self, params: WorldParams) -> None:
        """Whether a world draws sensor noise is fixed when it is built; params only set values."""
        if (params.noise is None) != (self.noise is None):
            raise ValueError(
                "noise: this world was built "
                + ("without sensor noise (noise=None)" if self.noise is None else "with it")
                + "; build it with noise= to change whether it has any, and give SensorNoise "
                "values here only to a world that has noise"
            )

    # --- brax Env API ---------------------------------------------------------------------------

    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        """The shape of each observation, by name."""
        obs = jax.eval_shape(self.reset, jax.random.key(0)).obs
        return {k: tuple(v.shape) for k, v in obs.items()}

    @property
    def action_size(self) -> int:
        """2: the Drive Direct command [left, right] in m/s."""
        return 2

    @property
    def backend(self) -> str:
        """curio's own kinematic pipeline (not one of brax's physics backends)."""
        return "curio"

    def reset(self, rng: jax.Array, params: WorldParams | None = None) -> State:
        """A robot at rest with a charged battery, at a pose drawn from `rng` (or the fixed one).

        Args:
          rng: a raw PRNG key, uint32 [2] (as brax's wrappers pass).
          params: WorldParams (default: the world's own, `default_params`).
        """
        p = self._resolve(params)
        rng = _raw_key(rng)
        key, k_pose = jax.random.split(rng)
        if self.fixed_start:
            pose = jnp.asarray(self.layout.start_pose, jnp.float32)
        else:
            pose = self._random_pose(k_pose, p)
        num_rooms = self._rooms.shape[0]
        ps = CreateState(
            pose=pose,
            wheel_velocity=jnp.zeros(2, jnp.float32),
            payload=jnp.zeros((), jnp.float32),
            charge=jnp.asarray(p.battery.initial_charge * p.battery.capacity_mah, jnp.float32),
            key=key,
            room=jnp.int32(-1),
            rooms_entered=jnp.zeros((num_rooms,), bool),
        )
        ps = self._enter_rooms(ps)
        ps, obs = self._sense(
            ps, p, moved=jnp.float32(1.0), blocked=jnp.float32(0.0), bump=jnp.zeros(2, bool)
        )
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=ps, obs=obs, reward=zero, done=zero, metrics={}, info={})

    def step(self, state: State, action: jax.Array, params: WorldParams | None = None) -> State:
        """One 30 ms step under the Drive Direct command `action` = [left, right] m/s.

        Args:
          state: the world's State.
          action: [left, right] m/s.
          params: WorldParams (default: the world's own, `default_params`).
        """
        p = self._resolve(params)
        ps: CreateState = state.pipeline_state
        command = create.clip_command(jnp.asarray(action, jnp.float32), p)  # p.max_speed
        executed = command
        if p.noise is not None:
            key, k_wheels = jax.random.split(ps.key)
            jitter = p.noise.wheel_speed_sd * jax.random.normal(k_wheels, (2,))
            executed = create.clip_command(jnp.where(command != 0, command + jitter, 0), p)
            ps = ps.replace(key=key)
        v_left, v_right = executed[0], executed[1]
        moved, pose, touch, stopped_by = self._sweep(ps.pose, v_left, v_right, p)
        blocked = 1.0 - moved
        bump = self._bump(touch, stopped_by, blocked, p)
        ps = ps.replace(pose=pose, wheel_velocity=command)
        ps = self._enter_rooms(ps)
        ps, obs = self._sense(ps, p, moved=moved, blocked=blocked, bump=bump, executed=executed)
        return state.replace(pipeline_state=ps, obs=obs)

    # --- curio's additions ----------------------------------------------------------------------

    def with_payload(self, state: State, kg) -> State:
        """The same state with a payload of `kg` kilograms on board (seed A's 5 lb is 2.3 kg).

        Works on a single world or a batch (`kg` a scalar or one value per world). Under brax's
        `AutoResetWrapper` the payload also goes into the state a reset returns to, so it stays
        on board across episodes. (That wrapper also replays each world's first pose and noise
        key at every reset: brax's design.)
        """
        ps = state.pipeline_state
        payload = jnp.broadcast_to(jnp.asarray(kg, jnp.float32), ps.payload.shape)
        info = dict(state.info)
        if "first_pipeline_state" in info:
            info["first_pipeline_state"] = info["first_pipeline_state"].replace(payload=payload)
        return state.replace(pipeline_state=ps.replace(payload=payload), info=info)

    # --- internals ------------------------------------------------------------------------------

    def _random_pose(self, key, p: WorldParams) -> jax.Array:
        x0, y0, x1, y1 = self.layout.start_box
        k_xy, k_theta = jax.random.split(key)
        lo = jnp.array([x0, y0], jnp.float32)
        hi = jnp.array([x1, y1], jnp.float32)
        # draw a few candidates and keep the first clear of every wall; the start boxes keep the
        # body clear of the outer walls, so only a layout with walls inside its box (none of
        # curio's) could leave all eight blocked, and then the first is used
        xy = jax.random.uniform(k_xy, (8, 2), minval=lo, maxval=hi)
        margin = p.radius + 0.02
        clear = jax.vmap(lambda p: nearest_wall(p, self._walls.segments).distance)(xy) > margin
        xy = xy[jnp.argmax(clear)]
        theta = jax.random.uniform(k_theta, (), minval=-jnp.pi, maxval=jnp.pi)
        return jnp.concatenate([xy, theta[None]])

    def _clearance(self, pose, p: WorldParams) -> jax.Array:
        return wall_distance(pose[:2], self._walls.segments) - p.radius

    def _at(self, pose, v_left, v_right, fraction, p: WorldParams):
        return create.integrate(
            pose, v_left, v_right, wheel_base=p.wheel_base, dt=fraction * self.dt
        )

    def _sweep(self, pose, v_left, v_right, params: WorldParams | None = None):
        """How far along the step the body moves clear of every wall, and what stopped it.

        The time of impact is closed-form (`geometry.sweep_disc`: the disc along the step's
        exact arc against each wall's side and ends). A blocked body stops 2⁻¹² of the step
        (2 µm at full speed) short of the contact, so it never rests exactly on a wall, and a
        stop that rounding would still leave inside a wall (closer than where it started) is
        refused: the body then stays where it was. The body's clearance therefore never falls
        below the smaller of 0 and its clearance before the step. A wall stops the travel, not
        the turn: a blocked body still turns the whole step's angle, in place where it stopped
        (the round body turning about its centre sweeps no new ground), as a Create at a wall
        turns away with its bumper sliding on it.

        Returns:
          (moved: the fraction of the step travelled, [];
           pose: where the body ends, [3];
           touch: the pose at first contact (the end pose if nothing was hit), [3];
           stopped_by: which walls the body met first (within 2⁻¹⁰ of the step), bool [K]).
        """
        p = self._resolve(params)
        segments = self._walls.segments
        length = 0.5 * (v_left + v_right) * self.dt
        turn = (v_right - v_left) / p.wheel_base * self.dt
        kwargs = dict(heading=pose[2], length=length, turn=turn)
        t_wall = sweep_disc(pose[:2], radius=p.radius, segments=segments, **kwargs)
        t_hit = jnp.min(t_wall)
        hit = jnp.isfinite(t_hit)
        one = jnp.float32(1.0)
        _, s_hit = arc_point(jnp.where(hit, t_hit, one), **kwargs)
        s_hit = jnp.where(hit, s_hit, one)
        s_stop = jnp.where(hit, jnp.maximum(s_hit - _BACK_OFF, 0.0), one)
        end = self._at(pose, v_left, v_right, s_stop, p)
        ok = self._clearance(end, p) >= jnp.minimum(self._clearance(pose, p), 0.0)
        moved = jnp.where(ok, s_stop, 0.0)
        end = jnp.where(ok, end, pose)
        touch = jnp.where(hit, self._at(pose, v_left, v_right, s_hit, p), end)
        # a wall stops the body's travel, not its turn: the rest of the step's turn is made in
        # place where it stopped (the round body turning about its centre sweeps no new ground)
        whole_turn = create.integrate(pose, v_left, v_right, wheel_base=p.wheel_base, dt=self.dt)
        end = jnp.where(hit, end.at[2].set(whole_turn[2]), end)
        stopped_by = hit & (t_wall <= t_hit + _SAME_CONTACT)
        return moved, end, touch, stopped_by

    def _bump(self, pose_touch, stopped_by, blocked, p: WorldParams) -> jax.Array:
        """[left, right] bumper switches, from the walls the body ran into.

        `pose_touch` is the pose along the arc at which the body first touched a wall, and
        `stopped_by` the walls it met there; each presses the switch whose arc holds that wall's
        contact bearing (the front bumper: left from 15° right of the heading round to 90° left,
        right mirrored). Walls within 1 mm count too if they lie within 80° of the heading, so a
        head-on push into a corner closes both switches while a wall the body only brushes along
        its side closes neither. A wall behind the body stops it without a bump.
        """
        points, d2 = closest_points(pose_touch[:2], self._walls.segments)
        r = p.radius
        entered = (blocked > 0) & stopped_by  # the walls that stopped the body
        near = (blocked > 0) & (d2 < (r + _CONTACT_TOLERANCE) ** 2)  # and those it just touches
        # the contact point in the body's frame: ahead (x) and to the left (y) of the heading
        vx, vy = points[:, 0] - pose_touch[0], points[:, 1] - pose_touch[1]
        cos_h, sin_h = jnp.cos(pose_touch[2]), jnp.sin(pose_touch[2])
        ahead, left_of = cos_h * vx + sin_h * vy, cos_h * vy - sin_h * vx
        # a wall the body ran into presses the bumper anywhere on its front half; one it only
        # touches must lie within 80° of the heading (not one it brushes along its side)
        cos_side = jnp.where(entered, 0.0, np.cos(_BUMPER_SIDE))
        sin_side = jnp.where(entered, 1.0, np.sin(_BUMPER_SIDE))
        near = near | entered
        # the bearing φ of (ahead, left_of) within [α, β], an arc of less than π, is the point
        # on the left of the ray at α and on the right of the ray at β: two cross products
        # (no arctangent a wall)
        cos_o, sin_o = np.cos(_BUMPER_OVERLAP), np.sin(_BUMPER_OVERLAP)
        left = (
            near
            & (cos_o * left_of + sin_o * ahead >= 0)  # φ ≥ −overlap
            & (sin_side * ahead - cos_side * left_of >= 0)  # φ ≤ side
        )
        right = (
            near
            & (sin_o * ahead - cos_o * left_of >= 0)  # φ ≤ overlap
            & (cos_side * left_of + sin_side * ahead >= 0)  # φ ≥ −side
        )
        return jnp.stack([jnp.any(left), jnp.any(right)])

    def _render(self, pose) -> jax.Array:
        """The camera's frame from `pose` (`camera.render`), uint8 [H, W, C]."""
        return cam.render(self.camera, pose, self._walls)

    def _enter_rooms(self, ps: CreateState) -> CreateState:
        if self._rooms.shape[0] == 0:
            return ps
        x, y = ps.pose[0], ps.pose[1]
        r = self._rooms
        inside = (x > r[:, 0]) & (y > r[:, 1]) & (x < r[:, 2]) & (y < r[:, 3])
        room = jnp.where(jnp.any(inside), jnp.argmax(inside), -1).astype(jnp.int32)
        return ps.replace(room=room, rooms_entered=ps.rooms_entered | inside)

    def _sense(
        self, ps: CreateState, p: WorldParams, *, moved, blocked, bump, executed=None
    ) -> tuple[CreateState, dict]:
        """The observation of `ps`; `executed` are the wheel speeds the step ran (default: the
        commanded ones)."""
        key, k_noise = jax.random.split(ps.key)
        noise = jax.random.normal(k_noise, (2,))  # the current's and the voltage's reading noise
        executed = ps.wheel_velocity if executed is None else executed
        v_left, v_right = executed[0], executed[1]
        current = create.battery_current(
            p.battery,
            v_left=v_left,
            v_right=v_right,
            payload=ps.payload,
            blocked=blocked,
            noise=noise[0],
        )
        charge = create.battery_charge(p.battery, charge=ps.charge, current=current, dt=self.dt)
        voltage = create.battery_voltage(p.battery, charge=charge, current=current)
        voltage = voltage + p.battery.voltage_noise_sd * noise[1]
        # the distance the body travelled, the angle it turned (the whole step's: a wall stops
        # the travel only)
        distance, _ = create.wheel_distance_angle(
            v_left, v_right, wheel_base=p.wheel_base, dt=moved * self.dt
        )
        _, angle = create.wheel_distance_angle(v_left, v_right, wheel_base=p.wheel_base, dt=self.dt)
        wall_range = cam.range_sensor(ps.pose[:2], ps.pose[2], _WALL_SENSOR_ANGLE, self._walls)
        image = self._render(ps.pose)
        if p.noise is not None:
            key, k_camera = jax.random.split(key)
            image = cam.add_noise(
                k_camera,
                image,
                self._noise_field,
                pixel_sd=p.noise.pixel_sd,
                gain_sd=p.noise.gain_sd,
            )
            current = quantize(current, p.noise.current_resolution)
        obs = {
            "image": image,
            "bump": bump,
            "wall": wall_range - p.radius < _WALL_SENSOR_RANGE,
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
