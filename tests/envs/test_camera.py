"""The raycasting camera: `cast` against a NumPy ray–segment solver, `render` on scenes whose
images are known (wall heights, colours, left and right, the open floor), batching and errors."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.envs import camera
from curio.envs.camera import PEN_CAMERA, ROOMS_CAMERA, Camera, WallSet
from tests.helpers import assert_compiles_once, x64

# every scene has K walls (padded with walls beyond max_distance), so each jitted call compiles
# once whatever the scene
K = 4
_FAR = [1000.0, -1.0, 1000.0, 1.0]  # 1 km ahead of the origin: never drawn (max_distance is 20 m)
RED, GREEN, BLUE, YELLOW = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.9, 0.8, 0.1)

_cast = jax.jit(camera.cast)
_render_pen = jax.jit(functools.partial(camera.render, PEN_CAMERA))
GREY_CAMERA, COLOUR_64 = ROOMS_CAMERA, Camera(height=64, width=64, channels=3)
_render_grey = jax.jit(functools.partial(camera.render, GREY_CAMERA))
_render_colour_64 = jax.jit(functools.partial(camera.render, COLOUR_64))


def scene(*walls) -> WallSet:
    """A WallSet of K walls from (segment, colour, stripe) triples, padded with far walls."""
    walls = list(walls) + [(_FAR, RED, 0.2)] * (K - len(walls))
    segments, colors, stripe = zip(*walls, strict=True)
    return WallSet(
        segments=np.array(segments, np.float32),
        colors=np.array(colors, np.float32),
        stripe=np.array(stripe, np.float32),
    )


def ahead(distance, colour=RED, stripe=0.2):
    """A wall across the +x axis at `distance`, 20 m wide, running from y = −10 to 10."""
    return ([distance, -10.0, distance, 10.0], colour, stripe)


def pose(x=0.0, y=0.0, theta=0.0):
    return jnp.array([x, y, theta], jnp.float32)


def brightness(cam: Camera, d):
    return 1 / (1 + cam.attenuation * d)


# --- cast against a plain solver -------------------------------------------------------------


def reference_hits(origin, angles, segments):
    """Per ray and segment, (t, s) of o + t·d = a + s·(b − a) by a 2×2 solve; t = inf if missed.

    The plain formulation: solve [d, −e] (t, s)ᵀ = a − o; a singular matrix (parallel) misses;
    a hit needs t > 1e-9 and 0 ≤ s ≤ 1.
    """
    t_all = np.full((len(angles), len(segments)), np.inf)
    s_all = np.zeros((len(angles), len(segments)))
    for r, angle in enumerate(angles):
        d = np.array([math.cos(angle), math.sin(angle)])
        for k, (x0, y0, x1, y1) in enumerate(segments):
            e = np.array([x1 - x0, y1 - y0])
            m = np.stack([d, -e], axis=1)
            if np.linalg.det(m) == 0:
                continue
            t, s = np.linalg.solve(m, np.array([x0, y0]) - origin)
            if t > 1e-9 and 0 <= s <= 1:
                t_all[r, k], s_all[r, k] = t, s
    return t_all, s_all


def random_rays(rng, num_rays, segments):
    """An origin and ray angles, half of them aimed at a random point of a random segment."""
    origin = rng.uniform(-2, 2, 2)
    angles = rng.uniform(-math.pi, math.pi, num_rays)
    for r in range(0, num_rays, 2):
        x0, y0, x1, y1 = segments[rng.integers(len(segments))]
        s = rng.uniform(0.05, 0.95)
        target = np.array([x0 + s * (x1 - x0), y0 + s * (y1 - y0)])
        angles[r] = math.atan2(target[1] - origin[1], target[0] - origin[0])
    return origin, angles


def ill_posed(origin, angle, segments, margin, glancing) -> bool:
    """Whether hit or miss is a rounding away: the ray passes within `margin` metres of a
    segment's end, or meets a segment's line ahead at an angle whose sine is below `glancing`."""
    d = np.array([math.cos(angle), math.sin(angle)])
    for x0, y0, x1, y1 in segments:
        start, e = np.array([x0, y0]), np.array([x1 - x0, y1 - y0])
        length = np.hypot(*e)
        e = e / length
        sine = d[0] * e[1] - d[1] * e[0]
        if sine == 0:
            continue
        w = start - origin
        t_line = (w[0] * e[1] - w[1] * e[0]) / sine  # metres along the ray to the line
        along = float(np.dot(origin + t_line * d - start, e))  # metres along the segment
        near_end = min(abs(along), abs(along - length)) < margin
        if t_line > 0 and (near_end or abs(sine) < glancing):
            return True
    return False


def check_against_reference(hit, origin, angles, segments, *, rtol, atol, margin, glancing):
    """Each ray's distance, wall (either of a tie) and u agree with the reference; rays that are
    `ill_posed` at this precision are skipped. Returns the number of rays checked."""
    hit = jax.tree.map(np.asarray, hit)
    t_ref, s_ref = reference_hits(origin, angles, segments)
    lengths = np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])
    checked = 0
    for r, angle in enumerate(angles):
        if ill_posed(origin, angle, segments, margin, glancing):
            continue
        checked += 1
        best = t_ref[r].min()
        if not np.isfinite(best):
            assert hit.distance[r] == np.inf and hit.wall[r] == -1 and hit.u[r] == 0
            continue
        wall = int(hit.wall[r])
        assert wall >= 0, (r, best)
        assert t_ref[r, wall] <= best * (1 + rtol) + atol, "not the nearest segment"
        np.testing.assert_allclose(hit.distance[r], best, rtol=rtol, atol=atol)
        np.testing.assert_allclose(hit.u[r], s_ref[r, wall] * lengths[wall], rtol=rtol, atol=atol)
    return checked


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), spread=st.sampled_from([0.5, 3.0, 30.0]))
def test_cast_matches_reference_float64(seed, spread):
    rng = np.random.default_rng(seed)
    segments = rng.uniform(-spread, spread, (5, 4))
    origin, angles = random_rays(rng, 8, segments)
    with x64():
        walls = WallSet(jnp.asarray(segments), jnp.zeros((5, 3)), jnp.ones(5))
        hit = jax.tree.map(np.asarray, _cast(jnp.asarray(origin), jnp.asarray(angles), walls))
    assert hit.distance.dtype == np.float64
    checked = check_against_reference(
        hit, origin, angles, segments, rtol=1e-9, atol=1e-9, margin=1e-7, glancing=1e-6
    )
    assert checked >= 6


def test_cast_matches_reference_float32():
    # float32 to a relative 1e-4 (the solve loses digits when a ray meets a wall obliquely)
    rng = np.random.default_rng(0)
    segments = rng.uniform(-3, 3, (24, 4)).astype(np.float32)
    origin, angles = random_rays(rng, 256, segments)
    origin, angles = origin.astype(np.float32), angles.astype(np.float32)
    walls = WallSet(segments, np.zeros((24, 3), np.float32), np.ones(24, np.float32))
    hit = _cast(origin, angles, walls)
    assert hit.distance.dtype == jnp.float32 and hit.wall.dtype == jnp.int32
    as64 = [np.asarray(a, np.float64) for a in (origin, angles, segments)]
    checked = check_against_reference(hit, *as64, rtol=1e-4, atol=1e-4, margin=1e-3, glancing=1e-2)
    assert checked > 200


def test_cast_known_cases():
    walls = scene(
        ([1.0, 0.0, 3.0, 0.0], RED, 0.2),  # on the +x axis: parallel to the ray along it
        ([2.0, 1.0, 2.0, -1.0], GREEN, 0.2),  # across the +x axis, drawn from top to bottom
        ([0.0, -1.0, 0.0, 1.0], BLUE, 0.2),  # through the origin, across the −x/+x rays
        ([1.0, -0.5, 3.0, -0.5], BLUE, 0.2),  # parallel to the +x ray, 0.5 m to its right
    )
    angles = jnp.array([0.0, math.pi / 2, math.pi, -math.pi / 2], jnp.float32)
    hit = _cast(jnp.zeros(2, jnp.float32), angles, walls)
    # +x: the collinear wall 0 and the parallel wall 3 are missed, wall 1 is met at x = 2, 1 m
    # from its (x0, y0) end; the wall through the origin (t = 0) is ignored in every direction
    np.testing.assert_allclose(hit.distance, [2.0, np.inf, np.inf, np.inf])
    np.testing.assert_array_equal(hit.wall, [1, -1, -1, -1])
    np.testing.assert_allclose(hit.u, [1.0, 0.0, 0.0, 0.0], atol=1e-6)
    # from the side, wall 0 is met 1.5 m from its (x0, y0) end
    hit = _cast(jnp.array([2.5, 1.0], jnp.float32), jnp.array([-math.pi / 2], jnp.float32), walls)
    np.testing.assert_allclose([hit.distance[0], hit.u[0]], [1.0, 1.5], rtol=1e-6)
    assert int(hit.wall[0]) == 0


def test_cast_keeps_the_lowest_index_of_walls_at_the_same_distance():
    # the wall index rides in 1/t's lowest bits: the same wall twice, and a wall behind it
    wall = [2.0, -1.0, 2.0, 1.0]
    for order in ([wall, [3.0, -1.0, 3.0, 1.0], wall], [[3.0, -1.0, 3.0, 1.0], wall, wall]):
        walls = scene(*[(w, RED, 0.2) for w in order] + [(_FAR, RED, 0.2)] * 13)  # 16 walls
        for rays in (1, 2):  # one ray unrolls the walls inline, more loop over them
            hit = _cast(jnp.zeros(2, jnp.float32), jnp.zeros(rays, jnp.float32), walls)
            np.testing.assert_array_equal(hit.wall, [order.index(wall)] * rays)
            np.testing.assert_allclose(hit.distance, [2.0] * rays)


def test_cast_against_too_many_walls_says_how_many_it_takes():
    walls = WallSet(np.tile(np.float32(_FAR), (1024, 1)), np.zeros((1024, 3)), np.ones(1024))
    with pytest.raises(ValueError, match=r"at most 1,023 walls.*got 1024"):
        camera.cast(jnp.zeros(2), jnp.zeros(3), walls)


def test_cast_without_walls():
    empty = WallSet(np.zeros((0, 4), np.float32), np.zeros((0, 3), np.float32), np.zeros(0))
    hit = jax.jit(camera.cast)(jnp.zeros(2), jnp.zeros(3), empty)
    np.testing.assert_array_equal(hit.distance, np.full(3, np.inf))
    np.testing.assert_array_equal(hit.wall, [-1, -1, -1])
    image = jax.jit(functools.partial(camera.render, ROOMS_CAMERA))(pose(), empty)
    np.testing.assert_array_equal(image, _render_grey(pose(), scene()))


def test_range_sensor_looks_along_heading_plus_offset():
    walls = scene(([-5.0, 0.0, 5.0, 0.0], RED, 0.2))  # the x axis
    sensor = jax.jit(camera.range_sensor)
    # at (1, 0.4) heading +x, the right-side sensor (−π/2) sees the wall 0.4 m away
    right = sensor(jnp.array([1.0, 0.4]), jnp.float32(0.0), jnp.float32(-math.pi / 2), walls)
    assert right.shape == () and right.dtype == jnp.float32
    np.testing.assert_allclose(right, 0.4, rtol=1e-6)
    # facing −y, the same sensor looks along −x: nothing there
    left = sensor(
        jnp.array([1.0, 0.4]), jnp.float32(-math.pi / 2), jnp.float32(-math.pi / 2), walls
    )
    assert left == np.inf
    # 45° below the heading: the slant distance
    slant = sensor(jnp.array([1.0, 0.4]), jnp.float32(0.0), jnp.float32(-math.pi / 4), walls)
    np.testing.assert_allclose(slant, 0.4 * math.sqrt(2), rtol=1e-5)


# --- what the image shows --------------------------------------------------------------------


def wall_rows(image, colour_mask):
    """Rows of the centre column whose pixel matches the wall's colour."""
    column = np.asarray(image)[:, image.shape[1] // 2]
    return int(np.sum(colour_mask(column)))


def is_red(p):
    return (p[..., 0] > 0) & (p[..., 1] == 0) & (p[..., 2] == 0)


def is_blue(p):
    return (p[..., 0] == 0) & (p[..., 1] == 0) & (p[..., 2] > 0)


@pytest.mark.parametrize("distance", [1.0, 1.5, 3.0])
def test_nearer_wall_is_taller(distance):
    # the centre column's wall strip is f·wall_height/d rows high, within a pixel (the strip
    # fills the image's height at d < 0.93 m, so the nearer wall is at 1 m or more)
    f, height = PEN_CAMERA.focal_length, PEN_CAMERA.wall_height
    near = wall_rows(_render_pen(pose(), scene(ahead(distance))), is_red)
    far = wall_rows(_render_pen(pose(), scene(ahead(2 * distance))), is_red)
    assert abs(near - f * height / distance) <= 1
    assert abs(far - f * height / (2 * distance)) <= 1
    assert near > far
    assert abs(near - 2 * far) <= 2


def test_wall_strip_sits_on_the_horizon():
    # camera 0.1 m up a 0.5 m wall: 1/5 of the strip is below the horizon, 4/5 above it
    f, h = PEN_CAMERA.focal_length, PEN_CAMERA.height
    column = np.asarray(_render_pen(pose(), scene(ahead(1.0))))[:, PEN_CAMERA.width // 2]
    rows = np.flatnonzero(is_red(column))
    np.testing.assert_allclose(rows[0], h / 2 - f * 0.4, atol=1)
    np.testing.assert_allclose(rows[-1] + 1, h / 2 + f * 0.1, atol=1)
    assert np.all(np.diff(rows) == 1)


def test_no_fish_eye():
    # a wall square to the heading is at one perpendicular distance, so equally tall in every
    # column (a fish-eye camera would draw it shorter towards the image's edges)
    image = np.asarray(_render_pen(pose(), scene(ahead(1.5))))
    heights = is_red(image).sum(axis=0)
    assert heights.max() - heights.min() <= 1
    assert abs(heights.mean() - PEN_CAMERA.focal_length * PEN_CAMERA.wall_height / 1.5) <= 1


def test_walls_of_distinct_colours_give_distinct_pixels():
    # a 4 m × 4 m pen, one colour per wall; facing each wall, 2 m away, the centre pixel is the
    # wall's colour × texture (1 or 0.75) × brightness at 2 m
    colours = [RED, GREEN, BLUE, YELLOW]
    walls = scene(
        ([2.0, -2.0, 2.0, 2.0], colours[0], 0.3),  # east
        ([2.0, 2.0, -2.0, 2.0], colours[1], 0.3),  # north
        ([-2.0, 2.0, -2.0, -2.0], colours[2], 0.3),  # west
        ([-2.0, -2.0, 2.0, -2.0], colours[3], 0.3),  # south
    )
    h, w = PEN_CAMERA.height, PEN_CAMERA.width
    centres = []
    for k, colour in enumerate(colours):
        pixel = np.asarray(_render_pen(pose(theta=k * math.pi / 2), walls))[h // 2, w // 2]
        candidates = [
            np.round(255 * np.array(colour) * texture * brightness(PEN_CAMERA, 2.0))
            for texture in (1.0, 0.75)
        ]
        assert any(np.all(np.abs(pixel - c) <= 1) for c in candidates), (k, pixel, candidates)
        centres.append(tuple(pixel))
    assert len(set(centres)) == 4


def stripe_bits(image):
    """Per column of the horizon row, whether it shows a bright stripe (texture 1, not 0.75)."""
    h, w = PEN_CAMERA.height, PEN_CAMERA.width
    red = np.asarray(image)[h // 2, :, 0].astype(float)
    # the wall 1 m ahead is at 1/cos(offset) along column c's ray
    offsets = np.arctan((w / 2 - np.arange(w) - 0.5) / PEN_CAMERA.focal_length)
    bright = 255 * brightness(PEN_CAMERA, 1 / np.cos(offsets))
    return red > 0.875 * bright


def test_turning_shifts_the_stripes():
    # facing a striped wall 1 m ahead, a turn of Δθ counter-clockwise moves the stripes right by
    # about f·Δθ columns: the image shows the heading, and left is counter-clockwise
    walls = scene(ahead(1.0, RED, stripe=0.1))
    turn = 3 / PEN_CAMERA.focal_length  # three columns at the image's centre
    before = _render_pen(pose(theta=0.0), walls)
    after = _render_pen(pose(theta=turn), walls)
    assert not np.array_equal(before, after)
    a, b = stripe_bits(before), stripe_bits(after)
    assert 0.3 < a.mean() < 0.7  # both kinds of stripe are in view

    def mismatch(shift):  # the middle half of the image, where columns are nearly evenly spaced
        return np.mean(b[40 + shift : 120 + shift] != a[40:120])

    best = min(range(-8, 9), key=mismatch)
    assert best == 3, best
    assert mismatch(best) < 0.1


def test_left_of_the_image_is_counter_clockwise():
    # red wall ahead-left (+y), blue wall ahead-right (−y), both within the 60° view
    walls = scene(([2.0, 0.3, 2.0, 1.0], RED, 0.2), ([2.0, -1.0, 2.0, -0.3], BLUE, 0.2))
    image = np.asarray(_render_pen(pose(), walls))
    w = PEN_CAMERA.width
    red_cols = np.flatnonzero(is_red(image).any(axis=0))
    blue_cols = np.flatnonzero(is_blue(image).any(axis=0))
    assert red_cols.size > 10 and blue_cols.size > 10
    assert red_cols.max() < w / 2 <= blue_cols.min()


def test_grey_is_the_luminance_of_colour():
    walls = scene(
        ([2.0, -2.0, 2.0, 2.0], (0.9, 0.3, 0.1), 0.3),
        ([2.0, 2.0, -2.0, 2.0], (0.2, 0.7, 0.4), 0.2),
        ([-2.0, 2.0, -2.0, -2.0], (0.1, 0.2, 0.9), 0.25),
    )
    for theta in (0.5, 1.3, 2.4):
        rgb = np.asarray(_render_colour_64(pose(0.3, -0.4, theta), walls), np.float64)
        grey = np.asarray(_render_grey(pose(0.3, -0.4, theta), walls), np.float64)
        assert grey.shape == (64, 64, 1) and rgb.shape == (64, 64, 3)
        luma = rgb @ np.array([0.299, 0.587, 0.114])
        # each colour byte was rounded once (≤ ½ level) before the luminance, grey once after
        assert np.max(np.abs(grey[..., 0] - luma)) <= 1.0 + 1e-9


def test_open_world_shows_floor_below_and_ceiling_above():
    # no wall within max_distance (one 25 m ahead is too far): every column is the same
    # gradient, ceiling above the horizon, floor below, each shaded by the distance its row sees
    cam = PEN_CAMERA
    image = np.asarray(_render_pen(pose(), scene(ahead(25.0, RED))))
    np.testing.assert_array_equal(image, np.asarray(_render_pen(pose(), scene())))
    assert np.all(image == image[:, :1])
    h, f = cam.height, cam.focal_length
    y = np.arange(h) + 0.5 - h / 2
    with np.errstate(divide="ignore"):
        seen = np.where(
            y > 0, cam.camera_height * f / y, (cam.wall_height - cam.camera_height) * f / -y
        )
    colour = np.where((y > 0)[:, None], cam.floor_color, cam.ceiling_color)
    expected = np.round(255 * colour * brightness(cam, np.minimum(seen, cam.max_distance))[:, None])
    np.testing.assert_allclose(image[:, 0], expected, atol=1)
    floor, ceiling = image[h // 2 :, 0].sum(axis=1), image[: h // 2, 0].sum(axis=1)
    assert np.all(np.diff(floor.astype(int)) >= 0) and floor[-1] > floor[0]  # nearer: brighter
    assert np.all(np.diff(ceiling.astype(int)) <= 0) and ceiling[0] > ceiling[-1]


def test_odd_height_horizon_row():
    # a row centred on the horizon is the mean of floor and ceiling at max_distance, not black
    cam = Camera(height=5, width=4, channels=3, attenuation=0.0)
    image = np.asarray(jax.jit(functools.partial(camera.render, cam))(pose(), scene()))
    expected = np.round(255 * (np.array(cam.floor_color) + cam.ceiling_color) / 2)
    np.testing.assert_allclose(image[2, 0], expected, atol=1)


# --- batching, compiling and errors ----------------------------------------------------------


def test_vmap_over_poses_equals_a_loop_and_compiles_once():
    corners = [[0.0, 0.0], [2.4, 0.0], [2.4, 1.8], [0.0, 1.8]]
    walls = scene(
        *[
            (corners[k] + corners[(k + 1) % 4], colour, 0.2 + 0.05 * k)
            for k, colour in enumerate([RED, GREEN, BLUE, YELLOW])
        ]
    )
    rng = np.random.default_rng(0)

    def poses(n):
        return jnp.asarray(rng.uniform([0.2, 0.2, -math.pi], [2.2, 1.6, math.pi], (n, 3)))

    batched = jax.jit(jax.vmap(lambda p: camera.render(PEN_CAMERA, p, walls)))
    first = poses(6)
    images = np.asarray(batched(first))
    assert images.shape == (6, 120, 160, 3) and images.dtype == np.uint8
    for p, image in zip(first, images, strict=True):
        np.testing.assert_array_equal(image, _render_pen(p, walls))
    assert_compiles_once(batched, ((first,), {}), ((poses(6),), {}), ((poses(6),), {}))
    assert batched._cache_size() == 1


def test_camera_presets_and_hashing():
    assert (PEN_CAMERA.height, PEN_CAMERA.width, PEN_CAMERA.channels) == (120, 160, 3)
    assert (ROOMS_CAMERA.height, ROOMS_CAMERA.width, ROOMS_CAMERA.channels) == (64, 64, 1)
    listed = Camera(floor_color=[0.45, 0.38, 0.30])  # a list is stored as a tuple: hashable
    assert listed == PEN_CAMERA and hash(listed) == hash(PEN_CAMERA)
    np.testing.assert_allclose(PEN_CAMERA.focal_length, 80 / math.tan(1.047 / 2))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"height": 0}, "height"),
        ({"width": 64.0}, "width"),
        ({"height": True}, "height"),
        ({"channels": 2}, "channels"),
        ({"fov": 0.0}, "fov"),
        ({"fov": math.pi}, "fov"),
        ({"camera_height": 0.0}, "camera_height"),
        ({"camera_height": 0.6}, "camera_height"),
        ({"wall_height": -1.0}, "wall_height"),
        ({"max_distance": math.inf}, "max_distance"),
        ({"attenuation": -0.1}, "attenuation"),
        ({"floor_color": (0.5, 0.5)}, "floor_color"),
        ({"ceiling_color": (0.5, 0.5, 1.5)}, "ceiling_color"),
        ({"ceiling_color": "grey"}, "ceiling_color"),
    ],
)
def test_bad_camera_fields_raise(kwargs, field):
    with pytest.raises(ValueError, match=f"Camera.{field} must be"):
        Camera(**kwargs)


def test_bad_arguments_raise_naming_them():
    walls = scene(ahead(1.0))
    good = (jnp.zeros(2), jnp.zeros(3))
    with pytest.raises(ValueError, match="pose"):
        camera.render(PEN_CAMERA, jnp.zeros(2), walls)
    with pytest.raises(ValueError, match="pose"):
        camera.render(PEN_CAMERA, jnp.zeros((3, 1)), walls)
    with pytest.raises(ValueError, match="camera"):
        camera.render((120, 160), pose(), walls)
    with pytest.raises(ValueError, match=r"walls\.segments"):
        camera.cast(*good, walls._replace(segments=np.zeros((K, 3), np.float32)))
    with pytest.raises(ValueError, match=r"walls\.segments"):
        camera.render(PEN_CAMERA, pose(), walls._replace(segments=np.zeros(4, np.float32)))
    with pytest.raises(ValueError, match=r"walls\.colors"):
        camera.render(PEN_CAMERA, pose(), walls._replace(colors=np.zeros((K - 1, 3))))
    with pytest.raises(ValueError, match=r"walls\.colors"):
        camera.render(PEN_CAMERA, pose(), walls._replace(colors=np.full((K, 3), 2.0)))
    with pytest.raises(ValueError, match=r"walls\.stripe"):
        camera.render(PEN_CAMERA, pose(), walls._replace(stripe=np.zeros((K, 1))))
    with pytest.raises(ValueError, match=r"walls\.stripe"):
        camera.render(PEN_CAMERA, pose(), walls._replace(stripe=np.zeros(K)))
    with pytest.raises(ValueError, match="walls"):
        camera.cast(*good, (np.zeros((K, 4)),))
    with pytest.raises(ValueError, match="origin"):
        camera.cast(jnp.zeros(3), jnp.zeros(3), walls)
    with pytest.raises(ValueError, match="angles"):
        camera.cast(jnp.zeros(2), jnp.zeros((3, 1)), walls)
    with pytest.raises(ValueError, match="heading"):
        camera.range_sensor(jnp.zeros(2), jnp.zeros(1), 0.0, walls)
    with pytest.raises(ValueError, match="offset_angle"):
        camera.range_sensor(jnp.zeros(2), 0.0, jnp.zeros(2), walls)
