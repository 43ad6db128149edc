"""The Create's body, kinematics and battery: closed forms against Euler, and the payload effect."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.envs import create
from tests.helpers import assert_compiles_once, x64

B = create.CREATE.wheel_base
V_MAX = create.CREATE.max_speed
DT_MAX = 0.05  # the worlds step 30 ms and bisect inside it
PI32 = float(np.float32(np.pi))  # the float32 π the wrap works with (a little above π)
LOAD = 2.3  # the seed's 5 lb, kg

# XLA on the CPU flushes subnormal floats to zero, so they are left out
fl64 = functools.partial(st.floats, allow_subnormal=False)


def fl(low, high):
    """float32 values (the worlds' type) in [low, high], rounded to float32, no subnormals."""
    return st.floats(
        float(np.float32(low)), float(np.float32(high)), width=32, allow_subnormal=False
    )


integrate = jax.jit(create.integrate)
distance_angle = jax.jit(create.wheel_distance_angle)
current = jax.jit(create.battery_current)
voltage = jax.jit(create.battery_voltage)
charge = jax.jit(create.battery_charge)

speeds = fl(-V_MAX, V_MAX)
angles = fl(-math.pi, math.pi)


def euler(pose, v_left, v_right, *, wheel_base, dt, steps=1000):
    """Forward Euler in float64 NumPy: `steps` substeps of constant heading."""
    x, y, theta = (float(p) for p in pose)
    v = 0.5 * (v_left + v_right)
    omega = (v_right - v_left) / wheel_base
    h = dt / steps
    for _ in range(steps):
        x += v * h * math.cos(theta)
        y += v * h * math.sin(theta)
        theta += omega * h
    return np.array([x, y, theta])


def angle_diff(a, b):
    """a − b as an angle, in [−π, π)."""
    return (np.asarray(a, np.float64) - np.asarray(b, np.float64) + np.pi) % (2 * np.pi) - np.pi


# --- Body ---------------------------------------------------------------------------------------


def test_bodies():
    assert (create.CREATE.name, create.CREATE.wheel_base, create.CREATE.baud) == (
        "create",
        0.258,
        57600,
    )
    assert (create.CREATE2.name, create.CREATE2.wheel_base, create.CREATE2.baud) == (
        "create2",
        0.235,
        115200,
    )
    assert create.CREATE.radius == create.CREATE2.radius == 0.17
    assert create.CREATE.max_speed == create.CREATE2.max_speed == 0.5


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("name", ""),
        ("wheel_base", 0.0),
        ("wheel_base", -0.2),
        ("wheel_base", math.nan),
        ("radius", 0.0),
        ("radius", math.inf),
        ("max_speed", -0.5),
        ("max_speed", True),
        ("baud", 0),
        ("baud", 57600.0),
    ],
)
def test_bad_body_fields_raise(field, value):
    fields = {"wheel_base": 0.258, "radius": 0.17, "baud": 57600}
    name = value if field == "name" else "create"
    if field != "name":
        fields[field] = value
    with pytest.raises(ValueError, match=f"Body.{field}"):
        create.Body(name, **fields)


# --- integrate ----------------------------------------------------------------------------------


@given(x=fl(-3, 3), y=fl(-3, 3), theta=angles, v=speeds, dt=fl(0, DT_MAX))
@settings(max_examples=50, deadline=None)
def test_straight_line_moves_along_the_heading(x, y, theta, v, dt):
    got = integrate(jnp.array([x, y, theta]), v, v, wheel_base=B, dt=dt)
    want = [x + v * dt * math.cos(theta), y + v * dt * math.sin(theta)]
    np.testing.assert_allclose(got[:2], want, atol=1e-6)
    assert abs(angle_diff(got[2], theta)) < 1e-6


@given(x=fl(-3, 3), y=fl(-3, 3), theta=angles, v=speeds, dt=fl(0, DT_MAX))
@settings(max_examples=50, deadline=None)
def test_pure_rotation_turns_on_the_spot(x, y, theta, v, dt):
    pose = jnp.array([x, y, theta])
    got = integrate(pose, -v, v, wheel_base=B, dt=dt)
    np.testing.assert_array_equal(got[:2], pose[:2])  # v = 0: the chord is exactly 0
    assert abs(angle_diff(got[2], theta + 2 * v * dt / B)) < 1e-6


def _against_euler(x, y, theta, v_left, v_right, wheel_base, dt, dtype):
    pose = np.array([x, y, theta])
    got = integrate(
        jnp.asarray(pose, dtype),
        jnp.asarray(v_left, dtype),
        jnp.asarray(v_right, dtype),
        wheel_base=jnp.asarray(wheel_base, dtype),
        dt=jnp.asarray(dt, dtype),
    )
    assert got.dtype == dtype
    want = euler(pose, v_left, v_right, wheel_base=wheel_base, dt=dt)
    # Euler's error is at most (dt/1000)/2 · v·ω·dt, and v·ω ≤ (0.5 m/s)²/(2b), so ≤ 0.79 µm
    # over these ranges (b ≥ 0.2 m, dt ≤ 50 ms)
    np.testing.assert_allclose(np.asarray(got[:2], np.float64), want[:2], rtol=0, atol=1e-6)
    assert abs(angle_diff(got[2], want[2])) < (1e-12 if dtype == jnp.float64 else 1e-6)


@given(
    x=fl64(-5, 5),
    y=fl64(-5, 5),
    theta=fl64(-math.pi, math.pi),
    v_left=fl64(-V_MAX, V_MAX),
    v_right=fl64(-V_MAX, V_MAX),
    wheel_base=fl64(0.2, 0.3),
    dt=fl64(0, DT_MAX),
)
@settings(max_examples=60, deadline=None)
def test_matches_euler_float64(x, y, theta, v_left, v_right, wheel_base, dt):
    with x64():
        _against_euler(x, y, theta, v_left, v_right, wheel_base, dt, jnp.float64)


@given(
    x=fl(-1, 1),
    y=fl(-1, 1),
    theta=angles,
    v_left=speeds,
    v_right=speeds,
    dt=fl(0, DT_MAX),
)
@settings(max_examples=60, deadline=None)
def test_matches_euler_float32(x, y, theta, v_left, v_right, dt):
    # float32 rounding of |x| ≤ 1 adds about 0.1 µm to Euler's 0.61 µm (b = 0.258 m)
    _against_euler(x, y, theta, v_left, v_right, B, dt, jnp.float32)


@given(theta=fl(-20, 20), v_left=speeds, v_right=speeds, dt=fl(0, 30))
@settings(max_examples=60, deadline=None)
def test_heading_is_wrapped(theta, v_left, v_right, dt):
    got = float(integrate(jnp.array([0.0, 0.0, theta]), v_left, v_right, wheel_base=B, dt=dt)[2])
    assert -PI32 < got <= PI32
    turned = theta + (v_right - v_left) / B * dt
    assert abs(angle_diff(got, turned)) < 1e-5 * max(1.0, abs(turned))


@pytest.mark.parametrize("theta", [-PI32, -np.pi, np.pi, PI32, 3 * np.pi])
def test_wrap_edges_land_on_plus_pi(theta):
    got = integrate(jnp.array([0.0, 0.0, theta], jnp.float32), 0.0, 0.0, wheel_base=B, dt=0.03)
    assert -PI32 < float(got[2]) <= PI32
    assert abs(angle_diff(got[2], np.pi)) < 1e-6


@given(x=fl(-3, 3), y=fl(-3, 3), theta=angles, v_left=speeds, v_right=speeds)
@settings(max_examples=30, deadline=None)
def test_zero_dt_is_the_identity(x, y, theta, v_left, v_right):
    pose = jnp.array([x, y, theta])
    theta32 = float(pose[2])
    if theta32 <= -PI32:
        return  # −π itself wraps to +π
    got = integrate(pose, v_left, v_right, wheel_base=B, dt=0.0)
    np.testing.assert_array_equal(got, pose)


def test_vmap_equals_loop_and_compiles_once():
    rng = np.random.default_rng(0)
    n = 16
    poses = rng.uniform([-2, -2, -np.pi], [2, 2, np.pi], size=(n, 3)).astype(np.float32)
    v = rng.uniform(-V_MAX, V_MAX, size=(2, n)).astype(np.float32)
    dts = rng.uniform(0, DT_MAX, size=n).astype(np.float32)
    batched = jax.jit(jax.vmap(lambda p, l, r, t: create.integrate(p, l, r, wheel_base=B, dt=t)))
    got = batched(poses, v[0], v[1], dts)
    assert got.shape == (n, 3) and got.dtype == jnp.float32
    for i in range(n):
        one = integrate(poses[i], v[0, i], v[1, i], wheel_base=B, dt=dts[i])
        np.testing.assert_allclose(got[i], one, rtol=1e-6, atol=1e-7)
    assert_compiles_once(
        batched, ((poses, v[0], v[1], dts), {}), ((poses[::-1], v[1], v[0], dts * 0.5), {})
    )


@given(theta=angles, v_left=speeds, v_right=speeds, dt=fl(0, DT_MAX))
@settings(max_examples=50, deadline=None)
def test_wheel_distance_angle_agrees_with_integrate(theta, v_left, v_right, dt):
    pose = jnp.array([1.0, -0.5, theta])
    new = integrate(pose, v_left, v_right, wheel_base=B, dt=dt)
    distance, angle = distance_angle(v_left, v_right, wheel_base=B, dt=dt)
    np.testing.assert_allclose(distance, 0.5 * (v_left + v_right) * dt, atol=1e-7)
    # the heading moves by the reported angle, counter-clockwise positive
    assert abs(angle_diff(new[2], pose[2] + angle)) < 1e-6
    assert float(angle) * (v_right - v_left) >= 0
    # the centre's chord is the reported arc length times sinc(Δθ/2)
    chord = np.hypot(*np.asarray(new[:2] - pose[:2], np.float64))
    np.testing.assert_allclose(chord, abs(distance * np.sinc(angle / 2 / np.pi)), atol=1e-6)


def test_clip_command():
    got = create.clip_command(jnp.array([[0.7, -0.2], [-3.0, 0.5]]), create.CREATE)
    np.testing.assert_array_equal(got, np.array([[0.5, -0.2], [-0.5, 0.5]], np.float32))
    assert got.dtype == jnp.float32
    with pytest.raises(ValueError, match="command"):
        create.clip_command(jnp.zeros(3), create.CREATE)
    with pytest.raises(ValueError, match="pose"):
        create.integrate(jnp.zeros(2), 0.0, 0.0, wheel_base=B, dt=0.03)


# --- battery ------------------------------------------------------------------------------------

P = create.BatteryParams()


def amps(v_left, v_right, payload=0.0, blocked=0.0, noise=0.0, params=P):
    """The draw in mA (positive), noise-free by default."""
    return -float(
        current(
            params, v_left=v_left, v_right=v_right, payload=payload, blocked=blocked, noise=noise
        )
    )


def test_known_values():
    assert amps(0.0, 0.0) == pytest.approx(150.0)
    assert amps(0.5, 0.5) == pytest.approx(150 + 600 * 0.5)
    assert amps(-0.5, 0.5) == pytest.approx(150 + 900 * 0.5)
    assert amps(0.5, 0.5, blocked=1.0) == pytest.approx(150 + 600 * 0.5 + 1000 * 0.5)
    v = voltage(P, charge=3000.0, current=-150.0)
    assert float(v) == pytest.approx(16900 - 0.15 * 150)
    assert float(voltage(P, charge=0.0, current=0.0)) == pytest.approx(13000)


def test_payload_raises_rotation_current_clearly_and_forward_current_slightly():
    for v in (V_MAX, -V_MAX):  # ccw and cw
        rise = amps(-v, v, payload=LOAD) / amps(-v, v) - 1
        assert rise >= 0.40, rise
    for v in (V_MAX, -V_MAX):  # forward and reverse
        rise = amps(v, v, payload=LOAD) / amps(v, v) - 1
        assert 0 < rise < 0.10, rise


@given(v=fl(0.01, V_MAX), payload=fl(0, 5))
@settings(max_examples=50, deadline=None)
def test_payload_never_lowers_the_current_and_hits_rotation_hardest(v, payload):
    straight = amps(v, v, payload) / amps(v, v)
    spin = amps(-v, v, payload) / amps(-v, v)
    assert 1 <= straight <= 1 + 0.021 * payload
    assert spin >= straight - 1e-6


@given(
    v_left=speeds,
    v_right=speeds,
    payload=fl(0, 5),
    blocked=fl(0, 1),
)
@settings(max_examples=50, deadline=None)
def test_current_is_negative(v_left, v_right, payload, blocked):
    assert amps(v_left, v_right, payload, blocked) > 0


@pytest.mark.parametrize("payload", [0.0, LOAD])
def test_current_grows_with_speed(payload):
    grid = np.linspace(0, V_MAX, 11)
    straight = [amps(v, v, payload) for v in grid]
    spin = [amps(-v, v, payload) for v in grid]
    reverse = [amps(-v, -v, payload) for v in grid]
    for series in (straight, spin, reverse):
        assert np.all(np.diff(series) > 0)
    assert straight == pytest.approx(reverse)


@given(v_left=speeds, v_right=speeds, blocked=fl(0, 1))
@settings(max_examples=30, deadline=None)
def test_stall_adds_current(v_left, v_right, blocked):
    extra = amps(v_left, v_right, blocked=blocked) - amps(v_left, v_right)
    # the forward speed pushed into the wall: a turn at a wall does not stall the wheels
    expected = 1000 * blocked * 0.5 * abs(v_left + v_right)
    assert extra == pytest.approx(expected, abs=1e-3)
    assert extra >= 0


def test_noise_term_has_sd_noise_sd():
    normals = np.random.default_rng(1).standard_normal(100_000).astype(np.float32)
    n = normals.shape[0]
    kw = dict(v_left=jnp.full(n, 0.2), v_right=jnp.full(n, -0.1), payload=jnp.full(n, LOAD))
    noisy = current(P, **kw, blocked=jnp.zeros(n), noise=normals)
    clean = current(P, **kw, blocked=jnp.zeros(n), noise=jnp.zeros(n))
    np.testing.assert_allclose(noisy - clean, -P.noise_sd * normals, atol=1e-3)
    assert float(jnp.std(noisy)) == pytest.approx(P.noise_sd, rel=0.01)


def test_voltage_falls_with_lower_charge_and_higher_draw():
    charges = np.linspace(0, 3000, 7)
    v = np.asarray(voltage(P, charge=charges, current=np.full(7, -500.0)))
    assert np.all(np.diff(v) > 0)
    draws = np.linspace(0, 2000, 5)
    v = np.asarray(voltage(P, charge=np.full(5, 1500.0), current=-draws))
    assert np.all(np.diff(v) < 0)
    np.testing.assert_allclose(v[0] - v[-1], 0.15 * 2000, rtol=1e-5)


@given(
    q=fl(0, 3000),
    i=fl(-5000, 5000),
    dt=fl(0, 7200),
)
@settings(max_examples=60, deadline=None)
def test_charge_stays_in_the_pack(q, i, dt):
    new = float(charge(P, charge=q, current=i, dt=dt))
    assert 0 <= new <= 3000
    assert new == pytest.approx(min(max(q + i * dt / 3600, 0), 3000), abs=1e-3)
    if q > 0 and i * dt / 3600 < -1e-3:  # a loss float32 can resolve at 3000 mAh
        assert new < q


def test_charge_decreases_while_discharging():
    q = jnp.float32(2700.0)
    for _ in range(100):
        i = current(P, v_left=0.3, v_right=0.3, payload=0.0, blocked=0.0, noise=0.0)
        new = charge(P, charge=q, current=i, dt=10.0)
        assert new < q
        q = new
    np.testing.assert_allclose(2700 - q, 100 * 10 * (150 + 600 * 0.3) / 3600, rtol=1e-3)


def test_params_vmap_and_compile_once():
    n = 5
    params = jax.tree.map(lambda f: jnp.full(n, f, jnp.float32), P)
    params = params.replace(rotate_payload=jnp.linspace(0.0, 0.4, n))
    kw = dict(v_left=-0.5, v_right=0.5, payload=LOAD, blocked=0.0, noise=0.0)
    batched = jax.jit(jax.vmap(lambda p: create.battery_current(p, **kw)))
    got = batched(params)
    assert got.shape == (n,) and got.dtype == jnp.float32
    for k in range(n):
        one = jax.tree.map(lambda f, k=k: f[k], params)
        assert float(got[k]) == pytest.approx(-amps(-0.5, 0.5, LOAD, params=one), rel=1e-6)
    assert_compiles_once(
        batched, ((params,), {}), ((params.replace(idle=jnp.full(n, 1.0, jnp.float32)),), {})
    )
