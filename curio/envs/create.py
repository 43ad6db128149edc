"""The iRobot Create's body: its geometry, differential-drive kinematics and battery.

Everything here is a pure function of arrays (float32 by default, float64 under `jax_enable_x64`
when the inputs are float64), written for one robot and batched with `jax.vmap` by the worlds.
Units are SI for motion (m, m/s, rad, s) and the Open Interface's own for the battery (mA, mV,
mAh), with its sign convention: current is negative while the battery discharges.

Example:
    >>> import jax.numpy as jnp
    >>> from curio.envs import create
    >>> command = create.clip_command(jnp.array([0.2, 0.9]), create.CREATE)
    >>> pose = create.integrate(jnp.zeros(3), command[0], command[1],
    ...                         wheel_base=create.CREATE.wheel_base, dt=0.03)
    >>> [round(float(p), 4) for p in pose]
    [0.0105, 0.0002, 0.0349]
    >>> params = create.BatteryParams()
    >>> rest = create.battery_current(params, v_left=0.0, v_right=0.0, payload=0.0,
    ...                               blocked=0.0, noise=0.0)
    >>> float(rest)
    -150.0

References:
    iRobot, "iRobot Create Open Interface (OI) Specification", 2006: Drive Direct (opcode 145,
    ±500 mm/s a wheel); sensor packets 19 (distance), 20 (angle), 22 (voltage), 23 (current),
    25 (charge), 26 (capacity). iRobot, "iRobot Create 2 Open Interface (OI) Specification
    based on the iRobot Roomba 600", 2015 (235 mm wheel base, 115200 baud).
    White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014 (the 5 lb load).
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import jax
import jax.numpy as jnp
from flax import struct

__all__ = [
    "CREATE",
    "CREATE2",
    "BatteryParams",
    "Body",
    "battery_charge",
    "battery_current",
    "battery_voltage",
    "clip_command",
    "integrate",
    "wheel_distance_angle",
]

# seconds in an hour: mA · s / 3600 = mAh
_SECONDS_PER_HOUR = 3600.0


# --- the body -----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Body:
    """A Create model: the static geometry, speed limit and serial speed of one robot.

    Attributes:
      name: a label ("create", "create2").
      wheel_base: distance between the two drive wheels' contact points, m.
      radius: radius of the round body (its footprint on the floor), m.
      max_speed: the largest wheel speed Drive Direct accepts, m/s (the OI's ±500 mm/s).
      baud: the Open Interface's serial speed, bits/s.

    Every field after `name` is keyword-only, so `max_speed` can keep its default ahead of
    `baud`: `Body("create", wheel_base=0.258, radius=0.17, baud=57600)`.
    """

    name: str
    _: dataclasses.KW_ONLY
    wheel_base: float
    radius: float
    max_speed: float = 0.5
    baud: int

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Body.name must be a non-empty string, got {self.name!r}")
        for field in ("wheel_base", "radius", "max_speed"):
            value = getattr(self, field)
            if (
                isinstance(value, bool)
                or not isinstance(value, numbers.Real)
                or not math.isfinite(value)
                or value <= 0
            ):
                raise ValueError(f"Body.{field} must be a positive finite number, got {value!r}")
        if isinstance(self.baud, bool) or not isinstance(self.baud, numbers.Integral):
            raise ValueError(f"Body.baud must be a positive int, got {self.baud!r}")
        if self.baud <= 0:
            raise ValueError(f"Body.baud must be a positive int, got {self.baud!r}")


# iRobot Create (2006): 258 mm wheel base, 34 cm round body, OI at 57600 baud.
CREATE = Body("create", wheel_base=0.258, radius=0.17, baud=57600)
# iRobot Create 2 (2014, a Roomba 600): 235 mm wheel base, same footprint, OI at 115200 baud.
CREATE2 = Body("create2", wheel_base=0.235, radius=0.17, baud=115200)


# --- kinematics ---------------------------------------------------------------------------------


def _dtype(*values):
    """The float dtype to compute in: the inputs' promoted type, at least float32."""
    return jnp.promote_types(jnp.result_type(*values), jnp.float32)


def _wrap(angle):
    """`angle` wrapped into (−π, π]; an angle already there is returned exactly."""
    pi = jnp.asarray(jnp.pi, angle.dtype)
    wrapped = pi - jnp.mod(pi - angle, 2 * pi)
    # in floating point the remainder can round up to 2π itself, which would give −π
    wrapped = jnp.where(wrapped <= -pi, wrapped + 2 * pi, wrapped)
    # π − (π − θ) rounds away small θ: keep in-range angles as they are
    return jnp.where((angle > -pi) & (angle <= pi), angle, wrapped)


def integrate(pose, v_left, v_right, *, wheel_base, dt) -> jax.Array:
    """The pose after `dt` seconds of constant wheel speeds: the exact arc of a differential drive.

        v  = (v_l + v_r) / 2              ω = (v_r − v_l) / b           Δθ = ω Δt
        x′ = x + v Δt cos(θ + Δθ/2) sinc(Δθ/2)
        y′ = y + v Δt sin(θ + Δθ/2) sinc(Δθ/2)
        θ′ = wrap(θ + Δθ)  into (−π, π]

    with sinc(u) = sin(u)/u (1 at u = 0), so a straight line (Δθ = 0) and a turn on the spot
    (v = 0) need no special case. The chord of the arc has length v Δt sinc(Δθ/2) and points
    along the mean heading θ + Δθ/2.

    Args:
      pose: [x, y, θ] in m, m, rad (θ counter-clockwise from +x), [..., 3].
      v_left: left wheel speed, m/s, [...] or [].
      v_right: right wheel speed, m/s, [...] or [].
      wheel_base: b, distance between the wheels, m, [] (`Body.wheel_base`).
      dt: Δt ≥ 0, s, [] (may be traced: the worlds bisect it to stop at a wall).

    Returns:
      the new pose [x′, y′, θ′], [..., 3], θ′ in (−π, π].

    References:
      Dudek & Jenkin, "Computational Principles of Mobile Robotics", 2nd ed., 2010 (forward
      kinematics of a differential drive).
    """
    dtype = _dtype(pose, v_left, v_right, wheel_base, dt)
    pose = jnp.asarray(pose, dtype)
    if pose.shape[-1:] != (3,):
        raise ValueError(f"pose: expected shape [..., 3] (x, y, θ), got {pose.shape}")
    v_left, v_right = jnp.asarray(v_left, dtype), jnp.asarray(v_right, dtype)
    wheel_base, dt = jnp.asarray(wheel_base, dtype), jnp.asarray(dt, dtype)
    x, y, theta = pose[..., 0], pose[..., 1], pose[..., 2]
    v = 0.5 * (v_left + v_right)
    dtheta = (v_right - v_left) / wheel_base * dt
    half = 0.5 * dtheta
    chord = v * dt * jnp.sinc(half / jnp.pi)  # jnp.sinc(t) = sin(πt)/(πt)
    heading = theta + half
    x_new = x + chord * jnp.cos(heading)
    y_new = y + chord * jnp.sin(heading)
    theta_new = _wrap(theta + dtheta)
    return jnp.stack(jnp.broadcast_arrays(x_new, y_new, theta_new), axis=-1)


def clip_command(command, body: Body) -> jax.Array:
    """A Drive Direct command [left, right] clipped to the body's wheel-speed limit.

        v ← clip(v, −v_max, v_max)   for each wheel

    Args:
      command: requested [v_left, v_right], m/s, [..., 2].
      body: the Create model; `body.max_speed` is v_max.

    Returns:
      the command the Create executes, m/s, [..., 2].

    References:
      iRobot Create OI Specification: Drive Direct (opcode 145), −500 to 500 mm/s a wheel.
    """
    command = jnp.asarray(command, _dtype(command))
    if command.shape[-1:] != (2,):
        raise ValueError(f"command: expected shape [..., 2] (left, right), got {command.shape}")
    return jnp.clip(command, -body.max_speed, body.max_speed)


def wheel_distance_angle(v_left, v_right, *, wheel_base, dt) -> tuple[jax.Array, jax.Array]:
    """What the Create's odometry packets report for one step of constant wheel speeds.

        distance = (v_l + v_r) / 2 · Δt        (packet 19: the mean of the two wheels' travel)
        angle    = (v_r − v_l) / b · Δt        (packet 20: counter-clockwise positive)

    `angle` is the Δθ of `integrate` before wrapping, and `distance` is the length of the arc
    the centre travelled (signed: negative in reverse), not of its chord.

    Args:
      v_left: left wheel speed, m/s, [...] or [].
      v_right: right wheel speed, m/s, [...] or [].
      wheel_base: b, m, [].
      dt: Δt ≥ 0, s, [] (the part of the step the wheels actually turned).

    Returns:
      (distance in m, angle in rad), each [...] (the shell converts the OI's mm and degrees).

    Note:
      The real encoders also count wheel slip; the simulated wheels never slip.

    References:
      iRobot Create OI Specification, packets 19 (Distance) and 20 (Angle).
    """
    dtype = _dtype(v_left, v_right, wheel_base, dt)
    v_left, v_right = jnp.asarray(v_left, dtype), jnp.asarray(v_right, dtype)
    wheel_base, dt = jnp.asarray(wheel_base, dtype), jnp.asarray(dt, dtype)
    distance = 0.5 * (v_left + v_right) * dt
    angle = (v_right - v_left) / wheel_base * dt
    return distance, angle


# --- the battery --------------------------------------------------------------------------------


@struct.dataclass
class BatteryParams:
    """The battery model's constants: curio's estimates for a Create 1 on its 14.4 V NiMH pack.

    A pytree of floats, so a world can vary them per robot (vmap over a batch of params).

    Attributes:
      idle: draw at rest (electronics, OI, sensors), mA.
      drive: extra draw per m/s of forward speed s = |v_l + v_r|/2, mA/(m/s).
      rotate: extra draw per m/s of turning wheel speed r = |v_r − v_l|/2, mA/(m/s).
      drive_payload: relative rise of the drive term per kg of payload, 1/kg.
      rotate_payload: relative rise of the rotate term per kg of payload, 1/kg.
      stall: extra draw per m/s of forward speed pushed against a wall, mA/(m/s) (a wall stops
        the travel, not the turn, so a turn at a wall does not stall the wheels).
      noise_sd: standard deviation of the current reading's noise, mA.
      voltage_noise_sd: standard deviation of the voltage reading's noise, mV (the worlds add it).
      initial_charge: the charge a world resets to, as a fraction of capacity_mah.
      empty_mv: open-circuit voltage at 0 % charge, mV.
      full_mv: open-circuit voltage at 100 % charge, mV.
      resistance_ohm: internal resistance of the pack, Ω (mA · Ω = mV).
      capacity_mah: the pack's capacity, mAh (packet 26).

    Note:
      These are estimates; no measured Create current traces were available. The voltage and
      capacity are the pack's published figures: the Create's Advanced Power System battery is
      12 sub-C NiMH cells, 14.4 V nominal, 3000 mAh, about 16.9 V when charged (1.41 V a cell)
      and cut off near 13 V (1.08 V a cell). The 0.15 Ω internal resistance is an estimate for
      such a pack with its wiring and fuse. The draws are of the right order for a small robot
      (a Create at rest draws 100–200 mA, driving about half an amp), chosen so that the payload
      has the effect the seed paper describes qualitatively: the load raises the current of a
      rotation clearly (wheel scrub: turning on the spot drags the loaded wheels' contact patches
      sideways, and that friction grows with the weight on them) and of a straight drive only
      slightly (rolling resistance grows little), and never changes the wheel speeds.
      rotate_payload = 0.35/kg makes seed A's 2.3 kg load raise a pure rotation's whole draw by
      ≥ 40 % from 0.2 m/s of wheel speed up (+44 % at 0.2 m/s, +60 % at 0.5 m/s), while a
      straight drive rises by at most 3 %.
    """

    idle: float = 150.0
    drive: float = 600.0
    rotate: float = 900.0
    drive_payload: float = 0.02
    rotate_payload: float = 0.35
    stall: float = 1000.0
    noise_sd: float = 20.0
    voltage_noise_sd: float = 5.0
    initial_charge: float = 0.9
    empty_mv: float = 13000.0
    full_mv: float = 16900.0
    resistance_ohm: float = 0.15
    capacity_mah: float = 3000.0


def battery_current(params: BatteryParams, *, v_left, v_right, payload, blocked, noise):
    """The battery current the Open Interface reports for one step, in mA (negative: discharging).

        s       = |v_l + v_r| / 2                     forward speed, m/s
        r       = |v_r − v_l| / 2                     wheel speed of the turn, m/s
        draw    = idle
                + drive  · s · (1 + drive_payload  · m)
                + rotate · r · (1 + rotate_payload · m)
                + stall  · β · s
                + noise_sd · ε
        current = −draw

    with m the payload, β the fraction of the step the wheels pushed against a wall, and ε a
    standard normal draw. The stall term scales with the forward speed pushed into the wall: the
    worlds stop a body's travel at a wall and let it turn (`CreateWorld._sweep`), so the wheels
    of a turn on the spot at a wall, whose travel is only the wheel-speed noise's few mm/s, do
    not stall. With the defaults, the seed's 5 lb (2.3 kg) load raises the rotate
    term by 80.5 %, so a pure rotation's total current by 60 % at 0.5 m/s a wheel (44 % at
    0.2 m/s: idle does not grow), and a straight drive's by at most 3.1 %.

    Args:
      params: BatteryParams (fields [] or matching the other arguments).
      v_left: left wheel speed as executed, m/s, [...].
      v_right: right wheel speed as executed, m/s, [...].
      payload: m ≥ 0, load carried, kg, [...].
      blocked: β in [0, 1], the part of the step the wheels stalled against a wall, [...].
      noise: ε, a standard normal draw from the caller's key, [...].

    Returns:
      the current in mA, [...] (float32 unless the inputs are float64).

    Note:
      The model and every constant are curio's estimates (see BatteryParams): no measured
      Create current traces were available, so the payload's effect follows the seed's
      qualitative description ("a significant effect on the battery current draw, but not
      heavy enough to affect the robot's ability to achieve the requested wheel velocity").
      The payload does not change the wheel speeds; the caller passes the speeds executed.

    References:
      iRobot Create OI Specification, packet 23 (Current: mA, negative while discharging).
      White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, §Experiment.
    """
    dtype = _dtype(v_left, v_right, payload, blocked, noise)
    p = jax.tree.map(lambda f: jnp.asarray(f, dtype), params)
    v_left, v_right = jnp.asarray(v_left, dtype), jnp.asarray(v_right, dtype)
    payload, blocked = jnp.asarray(payload, dtype), jnp.asarray(blocked, dtype)
    noise = jnp.asarray(noise, dtype)
    forward = 0.5 * jnp.abs(v_left + v_right)
    turn = 0.5 * jnp.abs(v_right - v_left)
    draw = (
        p.idle
        + p.drive * forward * (1 + p.drive_payload * payload)
        + p.rotate * turn * (1 + p.rotate_payload * payload)
        + p.stall * blocked * forward
        + p.noise_sd * noise
    )
    return -draw


def battery_voltage(params: BatteryParams, *, charge, current):
    """The pack's terminal voltage, in mV: open-circuit voltage less the internal-resistance drop.

        q = clip(charge / capacity_mah, 0, 1)                  state of charge
        V = empty_mv + (full_mv − empty_mv) · q + R · I

    with I the signed current (negative while discharging, so a larger draw lowers V).

    Args:
      params: BatteryParams.
      charge: the charge left, mAh, [...].
      current: the current, mA (negative while discharging), [...].

    Returns:
      the voltage in mV, [...] (packet 22).

    Note:
      A linear open-circuit curve is an estimate: a NiMH pack's is flat in the middle and falls
      steeply near empty and rises near full; the end points are the pack's published figures.

    References:
      iRobot Create OI Specification, packets 22 (Voltage, mV) and 23 (Current, mA).
    """
    dtype = _dtype(charge, current)
    p = jax.tree.map(lambda f: jnp.asarray(f, dtype), params)
    charge, current = jnp.asarray(charge, dtype), jnp.asarray(current, dtype)
    soc = jnp.clip(charge / p.capacity_mah, 0, 1)
    # mA · Ω = mV
    return p.empty_mv + (p.full_mv - p.empty_mv) * soc + p.resistance_ohm * current


def battery_charge(params: BatteryParams, *, charge, current, dt):
    """The charge after `dt` seconds at a constant current, in mAh, kept within the pack.

        Q′ = clip(Q + I · Δt / 3600, 0, capacity_mah)

    Args:
      params: BatteryParams.
      charge: Q, the charge now, mAh, [...].
      current: I, mA (negative while discharging), [...].
      dt: Δt ≥ 0, s, [].

    Returns:
      Q′, mAh, [...] (packet 25).

    References:
      iRobot Create OI Specification, packets 25 (Battery Charge) and 26 (Battery Capacity).
    """
    dtype = _dtype(charge, current, dt)
    p = jax.tree.map(lambda f: jnp.asarray(f, dtype), params)
    charge, current = jnp.asarray(charge, dtype), jnp.asarray(current, dtype)
    dt = jnp.asarray(dt, dtype)
    return jnp.clip(charge + current * dt / _SECONDS_PER_HOUR, 0, p.capacity_mah)
