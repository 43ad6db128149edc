"""The closed-form time of impact against the bisection it replaced, and walls that hold."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from curio import envs
from curio.envs import camera as cam
from curio.envs import create
from tests.helpers import examples

TINY = cam.Camera(height=2, width=2, channels=1)
WORLDS = {"pen": envs.Pen(camera=TINY), "rooms": envs.Rooms(camera=TINY)}
BATCH = 256
BAND = 0.012  # m beyond touching
# the bisection found the contact to 2⁻¹⁰ of the step and the closed form backs off 2⁻¹² from it
AGREE = 2.0**-10 + 2.0**-12


def _distance64(points, segments):
    """Distance from each point [N, 2] to the nearest segment [K, 4], float64 NumPy."""
    a, b = segments[None, :, :2], segments[None, :, 2:]
    ab = b - a
    p = points[:, None, :]
    t = np.clip(np.sum((p - a) * ab, -1) / np.sum(ab * ab, -1), 0, 1)
    return np.sqrt(np.min(np.sum((a + t[..., None] * ab - p) ** 2, -1), axis=1))


def _arc64(pose, v_left, v_right, wheel_base, dt):
    """`create.integrate` in float64 NumPy, batched: the pose after dt of the step."""
    v, dtheta = 0.5 * (v_left + v_right), (v_right - v_left) / wheel_base * dt
    chord = v * dt * np.sinc(0.5 * dtheta / np.pi)
    heading = pose[:, 2] + 0.5 * dtheta
    return pose[:, :2] + chord[:, None] * np.stack([np.cos(heading), np.sin(heading)], 1)


def bisection_reference(env, pose, v_left, v_right, steps=10):
    """The fraction of the step clear of every wall by the 10-step bisection curio used before
    its closed form: (lo, hi) with the body clear at lo and touching at hi, 2⁻¹⁰ apart."""
    segments = np.asarray(env._walls.segments, np.float64)
    r, b = env.body.radius, env.body.wheel_base

    def clear(s):
        return _distance64(_arc64(pose, v_left, v_right, b, s * env.dt), segments) >= r

    lo, hi = np.zeros(len(pose)), np.ones(len(pose))
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        ok = clear(mid)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    free = clear(np.ones(len(pose)))
    return np.where(free, 1.0, lo)


def near_walls(env, seed):
    """BATCH poses clear of the walls, most within 1.2 cm of one, and commands up to full speed."""
    rng = np.random.default_rng(seed)
    segments = np.asarray(env._walls.segments, np.float64)
    r = env.body.radius
    k = rng.integers(0, len(segments), BATCH)
    a, b = segments[k, :2], segments[k, 2:]
    along = a + rng.uniform(0, 1, (BATCH, 1)) * (b - a)
    normal = np.stack([-(b - a)[:, 1], (b - a)[:, 0]], 1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    side = np.where(rng.uniform(size=(BATCH, 1)) < 0.5, -1.0, 1.0)
    xy = along + side * normal * (r + rng.uniform(0.0, BAND, (BATCH, 1)))
    pose = np.concatenate([xy, rng.uniform(-np.pi, np.pi, (BATCH, 1))], 1)
    pose = pose[_distance64(xy, segments) >= r + 1e-4]  # some land nearer another wall
    command = rng.uniform(-0.5, 0.5, (len(pose), 2))
    return pose, command


_sweep = {
    name: jax.jit(jax.vmap(lambda p, c, env=env: env._sweep(p, c[0], c[1])[:2]))
    for name, env in WORLDS.items()
}


def sweep(name, pose, command):
    """The world's closed-form step, padded to one batch shape so each world compiles once."""
    n = len(pose)
    pad = BATCH - n
    p = np.concatenate([pose, np.repeat(pose[:1], pad, 0)]).astype(np.float32)
    c = np.concatenate([command, np.repeat(command[:1], pad, 0)]).astype(np.float32)
    moved, end = _sweep[name](p, c)
    return np.asarray(moved)[:n], np.asarray(end)[:n]


@examples(full=12, ci=4)
@given(seed=st.integers(0, 2**31 - 1), name=st.sampled_from(sorted(WORLDS)))
def test_closed_form_agrees_with_the_bisection_and_no_disc_ends_inside_a_wall(seed, name):
    env = WORLDS[name]
    pose, command = near_walls(env, seed)
    moved, end = sweep(name, pose, command)
    lo = bisection_reference(env, pose, command[:, 0], command[:, 1])
    segments = np.asarray(env._walls.segments, np.float64)
    # the same stop to within the bisection's own resolution and the back-off: never earlier,
    # and later only at a grazing contact, whose time float32 positions (1 µm at 12 m) cannot
    # pin down, and then still within 1 µm of touching
    assert np.all(moved >= lo - AGREE)
    late = moved > lo + AGREE
    xy = _arc64(pose, command[:, 0], command[:, 1], env.body.wheel_base, moved * env.dt)
    gap = _distance64(xy, segments) - env.body.radius
    assert np.all(np.abs(gap[late]) < 1e-6), (moved[late], lo[late], gap[late])
    assert np.mean(late) < 0.02
    assert np.mean(lo < 1) > 0.05  # the batch does run into walls
    # no disc ends inside a wall (float32 rounding of the pose aside) ...
    assert _distance64(np.asarray(end[:, :2], np.float64), segments).min() >= env.body.radius - 1e-5
    # ... nor passes through one on the way: the arc up to the stop, at 64 points, stays clear
    for s in np.linspace(0, 1, 64):
        xy = _arc64(pose, command[:, 0], command[:, 1], env.body.wheel_base, s * moved * env.dt)
        assert _distance64(xy, segments).min() >= env.body.radius - 1e-5

    # and the stop is where the float32 arc puts it, turned the whole step's angle: a wall
    # stops the travel, not the turn
    def arc(dt):
        args = (pose, command[:, 0], command[:, 1])
        f32 = [np.asarray(a, np.float32) for a in args]
        return np.asarray(create.integrate(*f32, wheel_base=env.body.wheel_base, dt=dt))

    np.testing.assert_allclose(
        end[:, :2], arc((moved * env.dt).astype(np.float32))[:, :2], atol=1e-5
    )
    np.testing.assert_allclose(end[:, 2], arc(np.float32(env.dt))[:, 2], atol=1e-5)


def test_a_known_head_on_stop():
    # the pen's east wall at x = 2.4, the body 1 cm from touching it, full speed ahead: it stops
    # after 1 cm of the step's 1.5 cm, less the 2⁻¹² back-off
    env = WORLDS["pen"]
    r = env.body.radius
    pose = np.array([[2.4 - r - 0.01, 0.9, 0.0]])
    moved, end = sweep("pen", pose, np.array([[0.5, 0.5]]))
    np.testing.assert_allclose(moved[0], 0.01 / 0.015 - 2.0**-12, atol=1e-5)
    np.testing.assert_allclose(end[0, 0], 2.4 - r - 0.015 * 2.0**-12, atol=1e-5)
    # the same body turning on the spot is not blocked
    moved, _ = sweep("pen", pose, np.array([[-0.5, 0.5]]))
    assert moved[0] == 1.0


def test_geometry_sweep_disc_hits_the_segment_side_and_its_end():
    from curio.envs.geometry import sweep_disc

    # a disc of radius 0.1 at the origin moving 1 m along +x, no turn
    wall = jnp.array([[0.6, -1.0, 0.6, 1.0]])  # across the path: contact at x = 0.5, t = 0.5
    t = sweep_disc(jnp.zeros(2), heading=0.0, length=1.0, turn=0.0, radius=0.1, segments=wall)
    np.testing.assert_allclose(np.asarray(t), [0.5], atol=1e-6)
    # a segment ending 0.05 m beside the path: its end is met where |p − E| = 0.1
    end = jnp.array([[0.6, 0.05, 0.6, 1.0]])
    t = sweep_disc(jnp.zeros(2), heading=0.0, length=1.0, turn=0.0, radius=0.1, segments=end)
    np.testing.assert_allclose(np.asarray(t), [0.6 - np.sqrt(0.1**2 - 0.05**2)], atol=1e-6)
    # one beside the path, parallel to it: never met
    side = jnp.array([[0.0, 0.2, 1.0, 0.2]])
    t = sweep_disc(jnp.zeros(2), heading=0.0, length=1.0, turn=0.0, radius=0.1, segments=side)
    assert np.isinf(np.asarray(t)).all()


def test_geometry_sweep_disc_tests_each_shared_end_once_to_the_same_bit():
    from curio.envs.geometry import _shared_ends, sweep_disc

    # the rooms' walls meet at corners: 48 ends, 28 distinct points, each tested once; traced
    # segments (whose ends cannot be compared while tracing) take the plain form
    segments = envs.Rooms()._walls.segments
    points, of_a, of_b = _shared_ends(segments)
    assert len(points) == 28
    np.testing.assert_array_equal(points[of_a], np.asarray(segments)[:, :2])
    np.testing.assert_array_equal(points[of_b], np.asarray(segments)[:, 2:])
    rng = np.random.default_rng(0)
    starts = jnp.asarray(rng.uniform([0, -3, -np.pi], [12, 3, np.pi], (4096, 3)), jnp.float32)
    steps = jnp.asarray(rng.uniform([-3, -0.3], [3, 0.3], (4096, 2)), jnp.float32)

    def sweep(segs):
        return jax.vmap(
            lambda q, s: sweep_disc(
                q[:2], heading=q[2], length=s[0], turn=s[1], radius=0.17, segments=segs
            )
        )(starts, steps)

    shared = np.asarray(jax.jit(lambda: sweep(segments))())
    plain = np.asarray(jax.jit(sweep)(segments))
    assert np.isfinite(shared).sum() > 1000  # contacts, not only misses
    np.testing.assert_array_equal(shared, plain)
