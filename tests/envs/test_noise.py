"""Sensor noise: the webcam's pixel noise and gain flicker, the current's 1 mA steps, the wheels."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from curio import envs
from curio.envs import camera as cam
from curio.envs.world import QUIET, quantize

SMALL = cam.Camera(height=12, width=16, channels=3)  # small frames keep the tests fast
NOISY = envs.Pen(camera=SMALL, noise=envs.SensorNoise())
PLAIN = envs.Pen(camera=SMALL)
FIELD = cam.noise_field(SMALL)


def _frames(image, pixel_sd, gain_sd, n=400):
    keys = jax.random.split(jax.random.key(0), n)
    add = jax.jit(
        jax.vmap(lambda k: cam.add_noise(k, image, FIELD, pixel_sd=pixel_sd, gain_sd=gain_sd))
    )
    return np.asarray(add(keys), np.float64)


def test_no_noise_gives_the_frame_itself():
    image = jnp.asarray(np.arange(12 * 16 * 3).reshape(12, 16, 3) % 256, jnp.uint8)
    out = cam.add_noise(jax.random.key(1), image, FIELD, pixel_sd=0.0, gain_sd=0.0)
    np.testing.assert_array_equal(out, image)


def test_pixel_noise_has_the_stated_spread_over_frames_and_none_on_average():
    image = jnp.full((12, 16, 3), 120, jnp.uint8)
    frames = _frames(image, pixel_sd=3.0, gain_sd=0.0)
    per_pixel_sd = frames.std(axis=0, ddof=1)  # over 400 frames, one value a pixel
    # a normal sd of 3 rounded to whole levels: sd √(9 + 1/12) = 3.01; 400 frames give ±4 %
    assert 2.8 < np.median(per_pixel_sd) < 3.2
    # the frames' values come from one field of 2·576 normal draws: its mean is 0 ± 3/√1152
    assert abs(frames.mean() - 120) < 0.3
    # each pixel's values change from frame to frame, and the pixels of one frame differ
    assert np.mean(frames[1] != frames[0]) > 0.5
    assert frames[0].std() > 2


def test_gain_flicker_moves_the_whole_frame_together():
    image = jnp.full((12, 16, 3), 200, jnp.uint8)
    frames = _frames(image, pixel_sd=0.0, gain_sd=0.01)
    means = frames.mean(axis=(1, 2, 3))
    assert 1.6 < means.std(ddof=1) < 2.4  # 1 % of 200 levels, rounded
    np.testing.assert_allclose(frames.std(axis=(1, 2, 3)), 0.0)  # one gain for every pixel


def test_noise_is_clipped_to_the_byte_range():
    frames = _frames(jnp.zeros((12, 16, 3), jnp.uint8), pixel_sd=3.0, gain_sd=0.0, n=8)
    assert frames.min() == 0 and frames.max() <= 255 and frames.mean() > 0.5


def test_a_field_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError, match=r"field: expected shape \(2·H·W·C,\)"):
        cam.add_noise(
            jax.random.key(0), jnp.zeros((12, 16, 3), jnp.uint8), FIELD[:10], pixel_sd=1, gain_sd=0
        )


def test_quantize_rounds_to_the_resolution_and_zero_leaves_values_alone():
    values = jnp.array([-150.4, -150.6, 3.0, 0.2])
    np.testing.assert_allclose(quantize(values, 1.0), [-150.0, -151.0, 3.0, 0.0])
    np.testing.assert_allclose(quantize(values, 5.0), [-150.0, -150.0, 5.0, 0.0])
    np.testing.assert_array_equal(quantize(values, 0.0), values)


def _run(env, command, n=60):
    state = env.reset(jax.random.PRNGKey(3))

    def body(s, _):
        s = env.step(s, command)
        return s, (s.obs["current"], s.obs["distance"], s.obs["image"], s.pipeline_state.pose)

    return jax.lax.scan(body, state, None, length=n)[1]


_run_jit = jax.jit(_run, static_argnums=(0, 2))


def test_a_noisy_world_reads_whole_milliamps_and_a_camera_that_flickers():
    current, _, images, poses = _run_jit(NOISY, jnp.zeros(2), 60)
    current = np.asarray(current)
    np.testing.assert_array_equal(current, np.round(current))  # packet 23: whole mA
    images = np.asarray(images, np.float64)
    assert images.std(axis=0).mean() > 1.5  # a still robot's frames differ
    np.testing.assert_array_equal(poses, np.broadcast_to(poses[0], poses.shape))  # wheels at 0
    plain_current, _, plain_images, _ = _run_jit(PLAIN, jnp.zeros(2), 60)
    assert np.any(np.asarray(plain_current) != np.round(np.asarray(plain_current)))
    assert np.asarray(plain_images, np.float64).std(axis=0).max() == 0.0


def test_wheel_speed_noise_spreads_the_odometry_by_the_stated_amount():
    command = jnp.array([0.1, 0.1])  # 0.1 m/s, slow enough to stay clear of the walls
    _, distance, _, _ = _run_jit(NOISY, command, 60)
    distance = np.asarray(distance)
    # distance = mean of the two wheels' travel: sd = wheel_speed_sd · dt / √2
    expected = envs.SensorNoise().wheel_speed_sd * 0.03 / np.sqrt(2)
    assert 0.7 * expected < distance.std(ddof=1) < 1.3 * expected
    assert abs(distance.mean() - 0.1 * 0.03) < 3 * expected / np.sqrt(60)
    _, plain, _, _ = _run_jit(PLAIN, command, 60)
    np.testing.assert_allclose(plain, 0.1 * 0.03, rtol=1e-5)


def test_quiet_noise_is_all_zeros_and_a_bad_noise_is_refused():
    assert all(v == 0.0 for v in (QUIET.pixel_sd, QUIET.gain_sd, QUIET.wheel_speed_sd))
    with pytest.raises(ValueError, match="noise: expected a SensorNoise or None"):
        envs.Pen(camera=SMALL, noise={"pixel_sd": 3.0})
