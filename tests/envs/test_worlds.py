"""The pen and the rooms: brax API, walls that hold, bumps, the payload, rooms bookkeeping."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio import envs
from curio.envs import camera as cam
from curio.envs.geometry import nearest_wall

SMALL = cam.Camera(height=24, width=32, channels=3)  # small frames keep the tests fast


def _training():
    """brax's training wrappers, imported by the tests that use them: an import of brax costs
    each of the suite's processes seconds, and only the one that runs this module needs it."""
    from brax.envs.wrappers import training

    return training


PEN = envs.Pen(camera=SMALL)
ROOMS = envs.Rooms(camera=cam.Camera(height=16, width=16, channels=1))
KEY = jax.random.PRNGKey(0)

reset_pen = jax.jit(PEN.reset)
# a world's reset, jitted: run eagerly, every one of its hundreds of operations is a compile
_reset = jax.jit(lambda env, key: env.reset(key), static_argnums=0)
step_pen = jax.jit(PEN.step)


def drive(env, state, commands):
    """Scan the world under a sequence of [left, right] commands; returns the states."""

    def body(s, a):
        s = env.step(s, a)
        return s, s

    return jax.lax.scan(body, state, jnp.asarray(commands, jnp.float32))[1]


_drive_pen = jax.jit(lambda s, c: drive(PEN, s, c))
# a world (hashed by identity) and its commands as arguments: one compile per world and command
# count (a new closure over the commands would be a new program for every call)
_drive = jax.jit(drive, static_argnums=0)
PEN2 = envs.Pen(camera=SMALL, body=envs.CREATE2)


# --- API ------------------------------------------------------------------------------------------


def _primitives(jaxpr, found=None):
    """Every primitive of a jaxpr and its sub-jaxprs, with the loops' carried values."""
    found = [] if found is None else found
    for eqn in jaxpr.eqns:
        found.append((eqn.primitive.name, [str(v.aval) for v in eqn.outvars]))
        for param in eqn.params.values():
            inner = getattr(param, "jaxpr", None)
            if inner is not None:
                _primitives(getattr(inner, "jaxpr", inner), found)
    return found


@pytest.mark.parametrize("world", [envs.Pen, envs.Rooms])
def test_the_step_keeps_off_what_xla_runs_slowly_on_a_cpu(world):
    # BENCHMARKS.md, "the step without XLA's slow CPU paths": a batched dot product of two
    # numbers ran as a loop of tiny matrix products, an arctangent a wall cost the bumpers 25 ×
    # their cross products, and each value the cast's loop carried was a fusion that redid its test
    env = world()
    keys = jax.ShapeDtypeStruct((4, 2), jnp.uint32)
    state = jax.eval_shape(jax.vmap(env.reset), keys)  # traced only: nothing is compiled
    action = jax.ShapeDtypeStruct((4, 2), jnp.float32)
    found = _primitives(jax.make_jaxpr(jax.vmap(env.step))(state, action).jaxpr)
    names = {name for name, _ in found}
    assert not names & {"dot_general", "atan2"}, names & {"dot_general", "atan2"}
    loops = [outs for name, outs in found if name == "scan"]
    assert loops, "the cast loops over the walls"
    for outs in loops:  # the loop's index and one number a ray
        assert len(outs) == 2 and outs[1] == f"int32[4,{env.camera.width}]", outs


def test_brax_registry_and_sizes():
    import brax.envs

    env = brax.envs.get_environment("curio_pen", camera=SMALL)
    assert isinstance(env, envs.Pen) and env.action_size == 2 and env.backend == "curio"
    sizes = env.observation_size
    assert sizes["image"] == (24, 32, 3) and sizes["bump"] == (2,) and sizes["current"] == ()
    assert set(sizes) == {
        "image",
        "bump",
        "wall",
        "distance",
        "angle",
        "current",
        "voltage",
        "charge",
        "velocity",
    }
    assert isinstance(brax.envs.get_environment("curio_rooms"), envs.Rooms)
    assert envs.Rooms().observation_size["image"] == (64, 64, 1)
    assert envs.Pen().observation_size["image"] == (120, 160, 3)


def test_pipeline_state_fields():
    ps = reset_pen(KEY).pipeline_state
    assert ps.pose.shape == (3,) and ps.wheel_velocity.shape == (2,)
    assert ps.payload.shape == () and ps.charge.shape == () and ps.key.shape == (2,)
    assert ps.key.dtype == jnp.uint32


def test_brax_training_wrappers():
    training = _training()
    env = training.AutoResetWrapper(
        training.VmapWrapper(training.EpisodeWrapper(PEN, episode_length=5, action_repeat=1))
    )
    keys = jax.random.split(KEY, 3)
    state = jax.jit(env.reset)(keys)
    step = jax.jit(env.step)
    action = jnp.tile(jnp.array([0.3, 0.3]), (3, 1))
    for _ in range(5):
        state = step(state, action)
    assert state.obs["image"].shape == (3, 24, 32, 3)
    np.testing.assert_array_equal(state.done, 1.0)  # the episode wrapper ended the episodes
    state = step(state, action)  # ... and the auto-reset put every robot back at its start
    first = jax.jit(jax.vmap(PEN.reset))(keys).pipeline_state.pose
    moved = jax.jit(jax.vmap(lambda ps: PEN.step(PEN.reset(ps), jnp.array([0.3, 0.3]))))
    np.testing.assert_allclose(
        state.pipeline_state.pose, moved(keys).pipeline_state.pose, atol=1e-5
    )
    assert not np.allclose(state.pipeline_state.pose, first)


def test_typed_keys_work_and_bad_keys_are_refused():
    a = reset_pen(jax.random.key(3)).pipeline_state.pose
    b = reset_pen(jax.random.PRNGKey(3)).pipeline_state.pose
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="rng: expected a PRNG key"):
        PEN.reset(jnp.zeros(3))


def test_same_key_same_trajectory_and_vmap_equals_loop():
    commands = jax.random.uniform(jax.random.PRNGKey(1), (40, 2), minval=-0.5, maxval=0.5)
    keys = jax.random.split(KEY, 4)
    batched = jax.jit(jax.vmap(lambda k: drive(PEN, PEN.reset(k), commands)))(keys)
    for i, k in enumerate(keys):
        one = _drive_pen(reset_pen(k), commands)
        again = _drive_pen(reset_pen(k), commands)
        leaves = zip(*(jax.tree.leaves(t) for t in (one, again, batched)), strict=True)
        for a, b, c in leaves:
            np.testing.assert_array_equal(a, b)
            np.testing.assert_allclose(
                np.asarray(c[i], np.float64), np.asarray(a, np.float64), rtol=1e-5, atol=1e-5
            )


def test_commands_are_clipped_to_the_creates_limits():
    s = step_pen(reset_pen(KEY), jnp.array([3.0, -7.0]))
    np.testing.assert_allclose(s.obs["velocity"], [0.5, -0.5])


# --- Walls ----------------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), bias=st.floats(-0.5, 0.5))
def test_no_wall_penetration(seed, bias):
    key = jax.random.PRNGKey(seed)
    commands = jax.random.uniform(key, (300, 2), minval=-0.5, maxval=0.5) + bias
    states = _drive_pen(reset_pen(key), commands)
    poses = np.asarray(states.pipeline_state.pose)
    clearance = jax.vmap(lambda p: nearest_wall(p[:2], PEN._walls.segments).distance)(poses)
    assert float(jnp.min(clearance)) >= PEN.body.radius - 1e-4
    width, depth = PEN.layout.size
    inside = (poses[:, 0] > 0) & (poses[:, 0] < width) & (poses[:, 1] > 0) & (poses[:, 1] < depth)
    assert np.all(inside)


def facing_wall_state(env, *, x, y, theta):
    s = _reset(env, KEY)
    return s.replace(pipeline_state=s.pipeline_state.replace(pose=jnp.array([x, y, theta])))


def test_pushing_against_a_wall_stays_put_and_bumps():
    width = PEN.layout.size[0]
    s = facing_wall_state(PEN, x=width - 0.5, y=0.9, theta=0.0)  # facing the east wall
    states = _drive_pen(s, jnp.tile(jnp.array([0.3, 0.3]), (120, 1)))
    x = np.asarray(states.pipeline_state.pose[:, 0])
    assert x.max() <= width - PEN.body.radius + 1e-4
    assert abs(x[-1] - (width - PEN.body.radius)) < 1e-3  # it got right up to the wall ...
    np.testing.assert_allclose(x[-10:], x[-1], atol=1e-6)  # ... and stays there
    bump = np.asarray(states.obs["bump"])
    assert not bump[0].any() and bump[-1].all()  # head on: both switches
    assert np.all(np.asarray(states.obs["distance"][-10:]) < 1e-4)


def test_a_wall_stops_the_travel_not_the_turn():
    """A body against a wall turns on the spot as in free space, under the wheels' noise too:
    it turns every step and its wheels do not draw the stall current (a wall used to halt the
    whole step, the turn with it, whenever the noise nudged the body towards the wall, and
    charged the stall current on the turning wheels' speed)."""
    noisy = envs.Pen(camera=SMALL, noise=envs.SensorNoise())
    width = noisy.layout.size[0]
    at_wall = facing_wall_state(noisy, x=width - noisy.body.radius - 1e-5, y=0.9, theta=0.0)
    free = facing_wall_state(noisy, x=1.2, y=0.9, theta=0.0)
    spin = jnp.tile(jnp.array([-0.2, 0.2]), (60, 1))
    turns = {}
    for name, s in (("wall", at_wall), ("free", free)):
        states = _drive(noisy, s, spin)
        turns[name] = (np.asarray(states.obs["angle"]), np.asarray(states.obs["current"]))
    angle, current = turns["wall"]
    expected = 0.4 / noisy.body.wheel_base * noisy.dt  # rad a step, less the noise's few mm/s
    assert np.all(np.abs(angle - expected) < 0.1 * expected)
    # the same draw as the free turn's: no stall spikes (the stall adds 1,000 mA per m/s pushed)
    free_current = turns["free"][1]
    assert current.min() > free_current.min() - 40 and abs(np.median(current - free_current)) < 10
    # and pushing into the wall still stalls: forward speed pushed, 1,000 mA per m/s
    push = _drive(noisy, at_wall, jnp.tile(jnp.array([0.3, 0.3]), (60, 1)))  # one compile
    assert np.median(np.asarray(push.obs["current"])) < np.median(free_current) - 200


def test_the_bump_is_on_the_side_of_contact():
    width = PEN.layout.size[0]
    right = facing_wall_state(
        PEN, x=width - 0.5, y=0.9, theta=np.deg2rad(40.0)
    )  # wall on the right
    left = facing_wall_state(PEN, x=width - 0.5, y=0.9, theta=np.deg2rad(-40.0))
    forward = jnp.tile(jnp.array([0.3, 0.3]), (100, 1))
    bump_r = np.asarray(_drive_pen(right, forward).obs["bump"][-1])
    bump_l = np.asarray(_drive_pen(left, forward).obs["bump"][-1])
    np.testing.assert_array_equal(bump_r, [False, True])
    np.testing.assert_array_equal(bump_l, [True, False])


def test_reversing_into_a_wall_stops_without_a_bump():
    s = facing_wall_state(PEN, x=0.5, y=0.9, theta=0.0)  # the west wall is behind
    states = _drive_pen(s, jnp.tile(jnp.array([-0.3, -0.3]), (80, 1)))
    assert float(states.pipeline_state.pose[-1, 0]) >= PEN.body.radius - 1e-4
    assert not np.asarray(states.obs["bump"]).any()


def test_wall_sensor_sees_a_wall_on_the_right():
    s = facing_wall_state(PEN, x=1.2, y=PEN.body.radius + 0.02, theta=0.0)  # south wall right
    assert bool(step_pen(s, jnp.zeros(2)).obs["wall"])
    s = facing_wall_state(PEN, x=1.2, y=0.9, theta=0.0)
    assert not bool(step_pen(s, jnp.zeros(2)).obs["wall"])


# --- Battery and payload --------------------------------------------------------------------------


def mean_current(env, commands, payload):
    s = env.with_payload(facing_wall_state(env, x=1.2, y=0.9, theta=0.0), payload)
    states = _drive(env, s, commands)
    return float(jnp.mean(states.obs["current"])), states


def test_payload_raises_rotation_current_and_leaves_forward_travel():
    spin = jnp.tile(jnp.array([-0.2, 0.2]), (200, 1))  # rotate counter-clockwise in place
    ahead = jnp.tile(jnp.array([0.15, 0.15]), (30, 1))  # 0.135 m straight ahead, clear of walls
    spin_empty, _ = mean_current(PEN, spin, 0.0)
    spin_loaded, _ = mean_current(PEN, spin, 2.3)
    ahead_empty, s0 = mean_current(PEN, ahead, 0.0)
    ahead_loaded, s1 = mean_current(PEN, ahead, 2.3)
    assert spin_empty < 0 and ahead_empty < 0  # discharging reads negative
    assert spin_loaded < 1.4 * spin_empty  # the load clearly raises the rotation draw
    assert abs(ahead_loaded - ahead_empty) < 0.1 * abs(ahead_empty)  # and the forward draw little
    np.testing.assert_allclose(s0.pipeline_state.pose, s1.pipeline_state.pose, atol=1e-6)
    np.testing.assert_allclose(s0.obs["distance"], s1.obs["distance"], atol=1e-7)


def test_charge_falls_and_voltage_follows():
    _, states = mean_current(PEN, jnp.tile(jnp.array([0.3, 0.3]), (200, 1)), 0.0)
    charge = np.asarray(states.obs["charge"])
    assert np.all(np.diff(charge) < 0)
    assert 13_000 < float(states.obs["voltage"][-1]) < 17_000


# --- Camera ---------------------------------------------------------------------------------------


def test_a_nearer_wall_is_taller_in_the_image():
    env = envs.Pen()  # the paper's 120×160 camera
    width = env.layout.size[0]
    step, render = jax.jit(env.step), jax.jit(cam.render, static_argnums=0)
    # the same view with no wall in sight: only the floor and the ceiling
    far = cam.WallSet(
        segments=jnp.array([[-50.0, -50.0, -50.0, -49.0]]),
        colors=jnp.ones((1, 3)),
        stripe=jnp.ones(1),
    )

    def wall_rows(distance):
        s = facing_wall_state(env, x=width - distance, y=0.9, theta=0.0)
        s = step(s, jnp.zeros(2))
        image = np.asarray(s.obs["image"]).astype(int)
        empty = np.asarray(render(env.camera, s.pipeline_state.pose, far)).astype(int)
        centre = env.camera.width // 2
        return int(np.sum(np.any(image[:, centre] != empty[:, centre], axis=-1)))

    rows = [wall_rows(d) for d in (0.8, 1.5, 2.0)]
    assert rows[0] > rows[1] > rows[2] > 0, rows
    assert rows[0] < env.camera.height  # the nearest wall still leaves floor and ceiling


# --- Rooms ----------------------------------------------------------------------------------------


def test_rooms_layout_and_fixed_start():
    layout = ROOMS.layout
    assert layout.rooms.shape == (6, 4) and layout.walls.segments.shape == (24, 4)
    env = envs.Rooms(camera=ROOMS.camera, fixed_start=True)
    a = _reset(env, jax.random.PRNGKey(1)).pipeline_state
    b = _reset(env, jax.random.PRNGKey(2)).pipeline_state
    np.testing.assert_array_equal(a.pose, b.pose)
    assert int(a.room) == -1 and not bool(a.rooms_entered.any())


def _route():
    """Waypoints from the west end of the corridor into each room and back out, in turn."""
    points = []
    for k in range(3):
        x = 2.0 + 4.0 * k
        points += [(x, 0.0), (x, 1.5), (x, 0.0), (x, -1.5), (x, 0.0)]
    return points


def _steer(pose, target):
    """A waypoint follower: turn on the spot towards the target, then drive to it."""
    dx, dy = target[0] - pose[0], target[1] - pose[1]
    bearing = jnp.arctan2(dy, dx)
    error = jnp.mod(bearing - pose[2] + jnp.pi, 2 * jnp.pi) - jnp.pi
    turn = jnp.clip(2.0 * error, -0.3, 0.3)
    ahead = jnp.where(jnp.abs(error) < 0.05, jnp.clip(jnp.hypot(dx, dy), 0.0, 0.3), 0.0)
    return jnp.stack([ahead - turn, ahead + turn])


def test_room_bookkeeping_along_a_route_through_all_six_rooms():
    env = envs.Rooms(camera=ROOMS.camera, fixed_start=True)
    targets = jnp.asarray(_route(), jnp.float32)

    def body(carry, _):
        s, i = carry
        pose = s.pipeline_state.pose
        target = targets[i]
        reached = jnp.hypot(target[0] - pose[0], target[1] - pose[1]) < 0.05
        i = jnp.minimum(i + reached, targets.shape[0] - 1)
        s = env.step(s, _steer(pose, targets[i]))
        return (s, i), (s.pipeline_state.room, s.pipeline_state.rooms_entered, i)

    (_, i), (room, entered, _) = jax.jit(
        lambda s: jax.lax.scan(body, (s, jnp.int32(0)), None, length=6000)
    )(_reset(env, KEY))
    assert int(i) == targets.shape[0] - 1, "the route was not finished"
    room = np.asarray(room)
    # rooms are visited in the order north 0, south 3, north 1, south 4, north 2, south 5
    visits = [r for j, r in enumerate(room) if r >= 0 and (j == 0 or room[j - 1] != r)]
    assert visits == [0, 3, 1, 4, 2, 5]
    assert bool(np.asarray(entered[-1]).all())
    assert int(room[-1]) == -1  # back in the corridor at the end
    counts = np.asarray(entered).sum(axis=1)
    assert np.all(np.diff(counts) >= 0) and counts[-1] == 6


def test_create2_body_turns_faster_on_its_shorter_wheel_base():
    spin = jnp.tile(jnp.array([-0.2, 0.2]), (10, 1))
    turned = {}
    for body in (envs.CREATE, envs.CREATE2):
        env = envs.Pen(camera=SMALL, body=body)
        s = facing_wall_state(env, x=1.2, y=0.9, theta=0.0)
        states = _drive(env, s, spin)
        turned[body.name] = float(jnp.sum(states.obs["angle"]))
    np.testing.assert_allclose(turned["create"], 10 * 0.4 / 0.258 * 0.03, rtol=1e-5)
    np.testing.assert_allclose(turned["create2"], 10 * 0.4 / 0.235 * 0.03, rtol=1e-5)


# --- Bumps from the wall that stopped the robot, batches, limits ----------------------------------


def test_bump_comes_from_the_wall_that_stopped_the_robot():
    width = PEN.layout.size[0]
    r = PEN.body.radius
    # touching the south wall while reversing into the west wall: stopped, no bump
    s = facing_wall_state(PEN, x=r + 0.05, y=r, theta=0.0)
    states = _drive_pen(s, jnp.tile(jnp.array([-0.3, -0.3]), (20, 1)))
    assert not np.asarray(states.obs["bump"]).any()
    # touching the south wall while driving head-on into the east wall: both switches
    s = facing_wall_state(PEN, x=width - r - 0.05, y=r, theta=0.0)
    bump = np.asarray(_drive_pen(s, jnp.tile(jnp.array([0.3, 0.3]), (20, 1))).obs["bump"][-1])
    np.testing.assert_array_equal(bump, [True, True])
    # head-on into the north-east corner at 45°: both switches
    depth = PEN.layout.size[1]
    s = facing_wall_state(PEN, x=width - 0.6, y=depth - 0.6, theta=np.pi / 4)
    bump = np.asarray(_drive_pen(s, jnp.tile(jnp.array([0.3, 0.3]), (120, 1))).obs["bump"][-1])
    np.testing.assert_array_equal(bump, [True, True])


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_no_wall_penetration_in_the_rooms_and_with_a_create2(seed):
    key = jax.random.PRNGKey(seed)
    commands = jax.random.uniform(key, (400, 2), minval=-0.2, maxval=0.5)
    for env in (ROOMS, PEN2):
        states = _drive(env, _reset(env, key), commands)
        poses = states.pipeline_state.pose
        clearance = jax.vmap(lambda p, env=env: nearest_wall(p[:2], env._walls.segments).distance)(
            poses
        )
        assert float(jnp.min(clearance)) >= env.body.radius - 1e-4


def test_payload_on_a_wrapped_batch_survives_auto_reset():
    # the wrappers, episode length and batch of test_brax_training_wrappers: the same programs
    training = _training()
    env = training.AutoResetWrapper(
        training.VmapWrapper(training.EpisodeWrapper(PEN, episode_length=5, action_repeat=1))
    )
    state = jax.jit(env.reset)(jax.random.split(KEY, 3))
    state = PEN.with_payload(state, 2.3)
    step = jax.jit(env.step)
    for _ in range(6):  # past an episode end and its reset
        state = step(state, jnp.zeros((3, 2)))
    np.testing.assert_allclose(state.pipeline_state.payload, [2.3, 2.3, 2.3])
    kg = jnp.array([0.0, 1.0, 2.3])
    np.testing.assert_array_equal(PEN.with_payload(state, kg).pipeline_state.payload, kg)


def test_noise_comes_from_the_worlds_key():
    s = facing_wall_state(PEN, x=1.2, y=0.9, theta=0.0)
    other = s.replace(pipeline_state=s.pipeline_state.replace(key=jax.random.PRNGKey(99)))
    a = _drive_pen(s, jnp.zeros((5, 2))).obs["current"]
    b = _drive_pen(other, jnp.zeros((5, 2))).obs["current"]
    assert not np.allclose(a, b)
    np.testing.assert_allclose(np.mean(a), -PEN.battery.idle, atol=4 * PEN.battery.noise_sd)


def test_too_long_a_step_is_refused():
    with pytest.raises(ValueError, match=r"dt must be in \(0, 0.085\] s for the create"):
        envs.Pen(camera=SMALL, dt=0.5)


# --- world parameters as a pytree -----------------------------------------------------------------


def test_world_params_default_to_the_worlds_own_and_a_step_vmaps_over_them():
    state = reset_pen(KEY)
    spin = jnp.array([-0.2, 0.2], jnp.float32)
    p = PEN.default_params
    assert p.radius == PEN.body.radius and p.battery == PEN.battery and p.noise is None
    # given explicitly (as constants) they are the same program's numbers
    same = jax.jit(lambda s, a: PEN.step(s, a, PEN.default_params))(state, spin)
    for a, b in zip(jax.tree.leaves(same), jax.tree.leaves(step_pen(state, spin)), strict=True):
        np.testing.assert_array_equal(a, b)
    # three bodies and three batteries in one vmapped step: the odometry's angle is
    # (v_r − v_l) / b · dt for each wheel base, the spin's current the battery's rotate draw
    bases = np.array([0.20, 0.26, 0.30], np.float32)
    rotate = np.array([500.0, 900.0, 1300.0], np.float32)
    batch = PEN.params(
        wheel_base=bases, battery=PEN.battery.replace(rotate=rotate, noise_sd=np.zeros(3))
    )
    out = jax.jit(jax.vmap(PEN.step, in_axes=(None, None, 0)))(state, spin, batch)
    np.testing.assert_allclose(out.obs["angle"], 0.4 / bases * PEN.dt, rtol=1e-5)
    for i, r in enumerate(rotate):  # the battery model's current for each battery's draw
        quiet = PEN.battery.replace(rotate=float(r), noise_sd=0.0)
        want = envs.create.battery_current(
            quiet, v_left=-0.2, v_right=0.2, payload=0.0, blocked=0.0, noise=0.0
        )
        np.testing.assert_allclose(out.obs["current"][i], want, rtol=1e-6)
    assert np.all(np.diff(np.asarray(out.obs["current"])) < 0)  # more draw: more negative
    # a lower speed limit clips the command
    slow = PEN.params(max_speed=0.1)
    fast = jax.jit(lambda s, a, q: PEN.step(s, a, q))(state, jnp.array([0.5, 0.5]), slow)
    np.testing.assert_allclose(fast.obs["velocity"], [0.1, 0.1])


def test_world_params_that_would_break_the_world_are_refused_with_what_is_allowed():
    with pytest.raises(ValueError, match=r"unknown world parameters \['mass'\]; allowed"):
        PEN.params(mass=3.0)
    with pytest.raises(ValueError, match="could cross a wall in one step"):
        PEN.params(max_speed=np.array([0.5, 2.0]))  # 4 · 2 m/s · 30 ms > the 0.17 m radius
    with pytest.raises(ValueError, match="must be positive"):
        PEN.params(wheel_base=0.0)
    with pytest.raises(ValueError, match="built without sensor noise"):
        PEN.params(noise=envs.SensorNoise())
    noisy = envs.Pen(camera=SMALL, noise=envs.SensorNoise())
    assert noisy.params(noise=envs.SensorNoise(pixel_sd=0.0)).noise.pixel_sd == 0.0
    with pytest.raises(ValueError, match="built with it"):
        noisy.params(noise=None)
