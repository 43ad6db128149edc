"""A pinhole raycasting webcam for the 2D worlds: walls drawn as flat-shaded, striped strips.

The worlds are floor plans of zero-thickness wall segments (`WallSet`). `cast` finds where rays
from a point first meet a wall; `render` casts one ray per image column and draws, per column,
the ceiling, the wall strip and the floor, as a Wolfenstein-style raycaster does; `range_sensor`
is one ray, for the Create's side-looking wall sensor.

Example:
    >>> import jax.numpy as jnp
    >>> from curio.envs import camera
    >>> walls = camera.WallSet(
    ...     segments=jnp.array([[1.0, -1.0, 1.0, 1.0]]),  # a wall 1 m ahead, across the x axis
    ...     colors=jnp.array([[0.9, 0.1, 0.1]]),
    ...     stripe=jnp.array([0.2]),
    ... )
    >>> hit = camera.cast(jnp.zeros(2), jnp.array([0.0, jnp.pi]), walls)
    >>> hit.distance.tolist(), hit.wall.tolist(), hit.u.tolist()
    ([1.0, inf], [0, -1], [1.0, 0.0])
    >>> image = camera.render(camera.ROOMS_CAMERA, jnp.array([0.0, 0.0, 0.0]), walls)
    >>> image.shape, image.dtype
    ((64, 64, 1), dtype('uint8'))
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from curio.core._checks import concrete

__all__ = [
    "PEN_CAMERA",
    "ROOMS_CAMERA",
    "Camera",
    "Hit",
    "WallSet",
    "add_noise",
    "cast",
    "noise_field",
    "range_sensor",
    "render",
]

# Hits this close to a ray's origin are ignored, so a ray leaving a wall does not hit that wall.
_MIN_T = 1e-9
# Rec. 601 luma weights of R, G, B.
_LUMA = (0.299, 0.587, 0.114)


class WallSet(NamedTuple):
    """A world's walls: K zero-thickness vertical segments, each with a colour and a stripe period.

    Attributes:
      segments: float32 [K, 4], rows (x0, y0, x1, y1) in metres.
      colors: float32 [K, 3], the base RGB colour of each segment, in [0, 1].
      stripe: float32 [K], the period in metres of each segment's vertical stripes, > 0.
    """

    segments: jax.Array
    colors: jax.Array
    stripe: jax.Array


class Hit(NamedTuple):
    """Where each ray first meets a wall.

    Attributes:
      distance: metres along the ray to the nearest segment, [R]; inf where the ray hits nothing.
      wall: int32 [R], the index of that segment; -1 where the ray hits nothing.
      u: metres from the segment's (x0, y0) end to the hit point, along the segment, [R]; 0 where
        the ray hits nothing.
    """

    distance: jax.Array
    wall: jax.Array
    u: jax.Array


@dataclasses.dataclass(frozen=True)
class Camera:
    """Static settings of the webcam: they decide the image's shape, so jit hashes them.

    Attributes:
      height, width: image size in pixels, H and W.
      channels: 3 for RGB, 1 for grey (Rec. 601 luminance).
      fov: horizontal field of view in radians, in (0, π); pixels are square, so the vertical
        field of view is 2·atan((H/2)/f) with f the focal length.
      camera_height: height of the lens above the floor, metres, in (0, wall_height).
      wall_height: height of every wall, metres.
      max_distance: walls farther than this are not drawn, and the floor and ceiling are shaded as
        if no farther than this, metres.
      floor_color, ceiling_color: RGB in [0, 1].
      attenuation: a, per metre: something at distance d is drawn with brightness 1/(1 + a·d).
    """

    height: int = 120
    width: int = 160
    channels: int = 3
    fov: float = 1.047
    camera_height: float = 0.10
    wall_height: float = 0.5
    max_distance: float = 20.0
    floor_color: tuple = (0.45, 0.38, 0.30)
    ceiling_color: tuple = (0.80, 0.82, 0.85)
    attenuation: float = 0.25

    def __post_init__(self):
        for name in ("height", "width"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
                raise ValueError(f"Camera.{name} must be a positive int, got {value!r}")
            object.__setattr__(self, name, int(value))
        if isinstance(self.channels, bool) or self.channels not in (1, 3):
            raise ValueError(f"Camera.channels must be 1 (grey) or 3 (RGB), got {self.channels!r}")
        object.__setattr__(self, "channels", int(self.channels))
        self._set_real("fov", 0.0, math.pi, "in (0, π)")
        self._set_real("wall_height", 0.0, math.inf, "> 0 and finite")
        self._set_real(
            "camera_height", 0.0, self.wall_height, f"in (0, wall_height = {self.wall_height})"
        )
        self._set_real("max_distance", 0.0, math.inf, "> 0 and finite")
        self._set_real("attenuation", 0.0, math.inf, ">= 0 and finite", closed_low=True)
        for name in ("floor_color", "ceiling_color"):
            value = getattr(self, name)
            try:
                rgb = tuple(value)
            except TypeError:
                rgb = ()
            if len(rgb) != 3 or not all(_is_real(v) and 0.0 <= v <= 1.0 for v in rgb):
                raise ValueError(
                    f"Camera.{name} must be three numbers (R, G, B) in [0, 1], got {value!r}"
                )
            object.__setattr__(self, name, tuple(float(v) for v in rgb))

    def _set_real(self, name, low, high, allowed, closed_low=False):
        value = getattr(self, name)
        ok = _is_real(value) and (low <= value if closed_low else low < value) and value < high
        if not ok:
            raise ValueError(f"Camera.{name} must be a number {allowed}, got {value!r}")
        object.__setattr__(self, name, float(value))

    @property
    def focal_length(self) -> float:
        """f = (W/2) / tan(fov/2), in pixels (square pixels: the same f serves both axes)."""
        return (self.width / 2) / math.tan(self.fov / 2)


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


# Seed A's webcam on top of the Create: 120×160 colour.
PEN_CAMERA = Camera()
# Seed B's autoencoder input: 64×64 grey.
ROOMS_CAMERA = Camera(height=64, width=64, channels=1)


def cast(origin, angles, walls: WallSet) -> Hit:
    """Cast rays from one point and find the first wall each meets.

    A ray o + t·d, d = (cos α, sin α), t > 0, meets the segment a + s·e, e = b − a, s ∈ [0, 1],
    where t·d − s·e = a − o = w; with the 2D cross product p × q = pₓq_y − p_yqₓ,

        t = (w × e) / (d × e),    s = (w × d) / (d × e).

    A ray exactly parallel to a segment (d × e = 0) misses it, and hits at t ≤ 1e-9 are ignored.
    Each ray keeps the segment of least t, compared as 1/t = (d × e)·(1/(w × e)) to within
    2^(b − 23) of t in float32 (2^(b − 52) in float64), b = bit_length(K) (4e-6 for 24 walls:
    the lowest index among those), and u = s·|e|; t and s of the segment kept are the
    divisions above.

    Args:
      origin: the rays' common start (x, y), metres, [2].
      angles: the rays' world-frame directions, radians counter-clockwise from +x, [R].
      walls: WallSet of K segments; only `segments` [K, 4] enters the result.

    Returns:
      Hit(distance [R], wall int32 [R], u [R]). Computed in float32 (float64 if the arguments
      are float64 and x64 is enabled).

    Note:
      All R × K pairs are tested, in a loop over the K walls: fine for tens of walls, not for
      thousands (at most 1,023).
    """
    _check_shape("origin", origin, (2,), "(x, y)")
    if np.ndim(angles) != 1:
        raise ValueError(f"angles: expected shape (R,), got {np.shape(angles)}")
    _check_walls(walls)
    dtype = jnp.promote_types(jnp.result_type(origin, angles, walls.segments), jnp.float32)
    angles = jnp.asarray(angles, dtype)
    hit, _ = _cast(
        jnp.asarray(origin, dtype),
        jnp.cos(angles),
        jnp.sin(angles),
        jnp.asarray(walls.segments, dtype),
    )
    return hit


def _cast(origin, dx, dy, segments, table=None) -> tuple[Hit, jax.Array]:
    """`cast` with the directions (dx, dy), each [R], given as unit vectors.

    `table` [K, 4 + C] is the segments with C more numbers a wall (default: the segments); its
    row for each ray's wall (row 0 where none is hit) comes back beside the hit, [R, 4 + C],
    from the one gather the cast makes anyway.
    """
    (num_rays,), num_walls = dx.shape, segments.shape[0]
    table = segments if table is None else table
    if num_walls == 0:
        hit = Hit(
            distance=jnp.full((num_rays,), jnp.inf, dx.dtype),
            wall=jnp.full((num_rays,), -1, jnp.int32),
            u=jnp.zeros((num_rays,), dx.dtype),
        )
        return hit, jnp.zeros((num_rays, table.shape[1]), table.dtype)

    # One ray against one wall at a time, a loop over the K walls: each wall's test is
    # elementwise over the rays (and over the worlds under vmap), one loop XLA vectorises, where
    # a reduction over a [R, K] array is a scalar loop on a CPU; and the loop's results are made
    # once, where an unrolled chain would be fused into (and redone by) each of its consumers,
    # a per-pixel loop among them. With n = w × e (one number per wall) and m = d × e, t = n/m;
    # the loop keeps the largest 1/t = m · (1/n), one multiply a ray (the division is the
    # wall's), with s = (w × d)/m in [0, 1] tested as a fraction. XLA's CPU backend makes each
    # value a loop carries in a fusion of its own that redoes the whole test, so the loop
    # carries one: 1/t's bits (a positive float's bits order as an integer's) with the wall's
    # index in place of the lowest b = bit_length(K) bits of its mantissa, as K − 1 − k so that
    # a tie keeps the lowest index. Walls nearer by less than 2^(b − 23) of t (4e-6 for 24
    # walls in float32) count as a tie. t and s are computed after the loop, for the wall
    # found, by the textbook's divisions.
    bits = num_walls.bit_length()
    if bits > 10:
        raise ValueError(f"segments: at most 1,023 walls can be cast against, got {num_walls}")
    int_type = jnp.int64 if dx.dtype == jnp.float64 else jnp.int32
    low = (1 << bits) - 1

    def terms(x0, y0, x1, y1):
        ex, ey = x1 - x0, y1 - y0
        wx, wy = x0 - origin[0], y0 - origin[1]
        # e, d × e [R], w × e, w × d [R]
        return ex, ey, dx * ey - dy * ex, wx * ey - wy * ex, wx * dy - wy * dx

    def one_wall(k, best):
        _, _, m, n, n_s = terms(segments[k, 0], segments[k, 1], segments[k, 2], segments[k, 3])
        inverse_t = m * (1 / n)  # 0 for a parallel ray; inf or nan for an origin on the line
        on_segment = jnp.where(m > 0, (n_s >= 0) & (n_s <= m), (n_s <= 0) & (n_s >= m))
        key = (jax.lax.bitcast_convert_type(inverse_t, int_type) & ~low) | (low - k)
        nearer = on_segment & (inverse_t > 0) & (inverse_t < 1 / _MIN_T) & (key > best)
        return jnp.where(nearer, key, best)

    no_hit = jnp.zeros((num_rays,), int_type)
    if num_rays == 1:  # one ray (the wall sensor) has one consumer: the walls unrolled inline
        best = no_hit
        for k in range(num_walls):
            best = one_wall(k, best)
    else:  # unrolled by 4 where that leaves ≥ 2 trips (one trip would be inlined)
        unroll = 4 if num_walls >= 8 else 1
        best = jax.lax.fori_loop(0, num_walls, one_wall, no_hit, unroll=unroll)
    wall = jnp.where(best > 0, low - (best & low), -1).astype(jnp.int32)
    hit = wall >= 0
    found = table[jnp.maximum(wall, 0)]  # [R, 4 + C]
    ex, ey, m, n, n_s = terms(found[:, 0], found[:, 1], found[:, 2], found[:, 3])
    safe = jnp.where(hit, m, 1)
    distance = jnp.where(hit, n / safe, jnp.inf)
    u = jnp.where(hit, n_s / safe * jnp.sqrt(ex * ex + ey * ey), 0)
    return Hit(distance=distance, wall=wall, u=u), found


def render(camera: Camera, pose, walls: WallSet) -> jax.Array:
    """The webcam's image from a pose: one ray per column, then ceiling, wall strip and floor.

    With f = (W/2) / tan(fov/2) the focal length in pixels, column c (0 at the left, which is
    counter-clockwise of the heading θ) looks along

        α_c = θ + atan((W/2 − c − 0.5) / f).

    If its ray meets a wall at distance d ≤ max_distance, the perpendicular distance is
    d⊥ = d·cos(α_c − θ) (no fish-eye), and the wall covers the rows whose centres y + 0.5 lie in

        [H/2 − f·(wall_height − camera_height)/d⊥,  H/2 + f·camera_height/d⊥),

    coloured base · texture(u) · b(d), with texture = 1 on the first half of each stripe period
    (frac(u / stripe) < 0.5) and 0.75 on the second, and brightness b(d) = 1/(1 + a·d). Rows above
    the strip show the ceiling, rows below it the floor. Row y below the horizon (y + 0.5 > H/2)
    sees the floor at distance camera_height·f / (y + 0.5 − H/2), a row above it sees the ceiling
    at (wall_height − camera_height)·f / (H/2 − y − 0.5), both capped at max_distance and shaded
    by b of that distance; a row centred on the horizon (odd H) is their mean at max_distance.
    Grey images are the Rec. 601 luminance 0.299 R + 0.587 G + 0.114 B. Each value v in [0, 1]
    is stored as round(255·clip(v, 0, 1)).

    Args:
      camera: static settings (hashable; pass it by closure or as a static argument under jit).
      pose: (x, y, θ), metres and radians counter-clockwise from +x, [3].
      walls: WallSet of K segments.

    Returns:
      The image, uint8 [H, W, C].

    Note:
      A flat-shaded raycaster, not a photograph: no lens distortion, exposure, shadows or
      perspective-correct texture; the floor and ceiling are untextured gradients; walls are
      all the same height and a ray stops at the first one it meets. Enough that pixels carry the
      heading (stripes and colours), the distance to walls (strip height, brightness) and the
      wall in view (colour), which is what the seeds' learners read from a webcam. Sensor noise
      is `add_noise`'s, applied by the world to the rendered frame. Colours are
      computed once per column and per row and chosen per pixel with a comparison, so the cost
      per pixel is one select.
    """
    if not isinstance(camera, Camera):
        raise ValueError(f"camera: expected a Camera, got {type(camera).__name__}")
    _check_shape("pose", pose, (3,), "(x, y, θ)")
    _check_walls(walls)
    f32 = jnp.float32
    pose = jnp.asarray(pose, f32)
    h, w, f = camera.height, camera.width, camera.focal_length

    # per column, static: the ray's angle from the heading
    offset = np.arctan((w / 2 - np.arange(w) - 0.5) / f)
    cos_off, sin_off = jnp.asarray(np.cos(offset), f32), jnp.asarray(np.sin(offset), f32)
    cos_h, sin_h = jnp.cos(pose[2]), jnp.sin(pose[2])
    # each wall's colour and stripe period ride in the cast's one gather (a gather is a loop
    # of its own on a CPU)
    segments = jnp.asarray(walls.segments, f32)
    colors, stripe = jnp.asarray(walls.colors, f32), jnp.asarray(walls.stripe, f32)
    table = jnp.concatenate([segments, colors, stripe[:, None]], axis=1)  # [K, 8]
    hit, found = _cast(
        pose[:2],
        cos_h * cos_off - sin_h * sin_off,  # cos(θ + offset)
        sin_h * cos_off + cos_h * sin_off,  # sin(θ + offset)
        segments,
        table,
    )
    seen = hit.distance <= camera.max_distance  # [W]; false where nothing is hit
    distance = jnp.where(seen, hit.distance, 0)
    inverse = jnp.where(seen, 1 / jnp.where(seen, distance * cos_off, 1), 0)  # 1/d⊥, 0 if unseen
    top = h / 2 - (f * (camera.wall_height - camera.camera_height)) * inverse
    bottom = h / 2 + (f * camera.camera_height) * inverse

    # per column: the wall's colour (a period of 1 where no wall is hit, an empty WallSet's too)
    colors, stripe = found[:, 4:7], jnp.where(hit.wall >= 0, found[:, 7], 1.0)  # [W, 3], [W]
    phase = hit.u / stripe
    texture = jnp.where(phase - jnp.floor(phase) < 0.5, 1.0, 0.75)
    shade = texture / (1 + camera.attenuation * distance)
    wall_color = _to_uint8(_channels(camera, colors * shade[:, None]))  # [W, C]

    # per row, static: the ceiling's or the floor's colour
    sky = _to_uint8(_channels(camera, jnp.asarray(_background(camera), f32)))  # [H, C]

    return _compose(h, w, camera.channels, top, bottom, wall_color, sky)


def _compose(h, w, c, top, bottom, wall_color, sky):
    """Each pixel the wall's colour if its row centre lies in [top, bottom), else the row's colour.

    For RGB the three bytes of a pixel are chosen as one uint32 (a fourth byte padding them) and
    the padding is sliced off afterwards: XLA's CPU loop over [H, W] words runs about 2.5 times
    faster than its loop over [H, W, 3] bytes.
    """
    rows = jnp.asarray(np.arange(h) + 0.5, jnp.float32)[:, None]  # pixel centres, [H, 1]
    on_wall = (rows >= top[None, :]) & (rows < bottom[None, :])  # [H, W]
    if c == 1:
        return jnp.where(on_wall[:, :, None], wall_color[None, :, :], sky[:, None, :])
    wall_word = _pack(wall_color)  # [W]
    sky_word = _pack(sky)  # [H]
    image = jnp.where(on_wall, wall_word[None, :], sky_word[:, None])  # uint32 [H, W]
    return jax.lax.bitcast_convert_type(image, jnp.uint8)[:, :, :c]


def _pack(rgb):
    """uint8 [N, 3] as uint32 [N], a zero byte after the three."""
    padded = jnp.concatenate([rgb, jnp.zeros((rgb.shape[0], 1), jnp.uint8)], axis=1)
    return jax.lax.bitcast_convert_type(padded, jnp.uint32)


def _background(camera: Camera) -> np.ndarray:
    """The ceiling and floor colour of each row, before luminance and rounding, [H, 3]."""
    h, f = camera.height, camera.focal_length
    below = np.arange(h) + 0.5 - h / 2  # > 0 for floor rows, < 0 for ceiling rows
    with np.errstate(divide="ignore"):
        floor = camera.camera_height * f / below
        ceiling = (camera.wall_height - camera.camera_height) * f / -below
    distance = np.minimum(np.where(below > 0, floor, ceiling), camera.max_distance)
    distance = np.where(below == 0, camera.max_distance, distance)
    floor_rgb, ceiling_rgb = np.array(camera.floor_color), np.array(camera.ceiling_color)
    rgb = np.where(
        (below > 0)[:, None],
        floor_rgb[None, :],
        np.where(
            (below < 0)[:, None], ceiling_rgb[None, :], (floor_rgb + ceiling_rgb)[None, :] / 2
        ),
    )
    return rgb / (1 + camera.attenuation * distance)[:, None]


def _channels(camera: Camera, rgb):
    """RGB [..., 3] as the camera's channels: itself, or its luminance [..., 1]."""
    if camera.channels == 3:
        return rgb
    luma = jnp.asarray(_LUMA, rgb.dtype)
    return jnp.sum(rgb * luma[None, :], axis=-1, keepdims=True)


def _to_uint8(value):
    return jnp.round(255 * jnp.clip(value, 0, 1)).astype(jnp.uint8)


def noise_field(camera: Camera, seed: int = 0) -> np.ndarray:
    """A fixed run of standard normal draws, float32 [2·H·W·C], that `add_noise` reads from.

    Drawn once with NumPy from `seed` (a world draws it when it is made): each frame's noise is
    a stretch of it at an offset drawn for that frame (see `add_noise`).
    """
    if not isinstance(camera, Camera):
        raise ValueError(f"camera: expected a Camera, got {type(camera).__name__}")
    size = 2 * camera.height * camera.width * camera.channels
    return np.random.default_rng(seed).standard_normal(size).astype(np.float32)


def add_noise(key, image, field, *, pixel_sd, gain_sd) -> jax.Array:
    """A rendered frame as a cheap webcam delivers it: per-frame gain flicker, per-pixel noise.

        g   = 1 + gain_sd · ε,   ε ~ N(0, 1), one draw a frame      (auto-exposure, gain flicker)
        n   = field[o : o + N] as [H, W, C],   N = H·W·C,  o uniform in [0, N) a frame
        out = round(clip(g · image + pixel_sd · n, 0, 255))            as uint8

    Args:
      key: a `jax.random` key, one a frame.
      image: the rendered frame, uint8 [H, W, C].
      field: `noise_field(camera)`, float32 [2·H·W·C].
      pixel_sd: standard deviation of each pixel's temporal noise, grey levels of 255, [].
      gain_sd: standard deviation of the frame's relative gain, [].

    Returns:
      The noisy frame, uint8 [H, W, C]; with pixel_sd = gain_sd = 0, the frame itself.

    Note:
      Drawing H·W·C normal numbers a frame costs about 30 times as much as rendering the frame
      on a CPU, so the per-pixel noise is a stretch of one fixed normal sequence at an offset
      drawn a frame (about as cheap as the render). Within a frame the values are independent
      across pixels, and each pixel sees a fresh value on every frame (two frames share an
      offset with probability 1/N); what is lost is the independence of two frames' whole
      patterns, a shift of each other, which no learner here can read. Noise that stays fixed
      from frame to frame (fixed-pattern noise) is not modelled: to a learner it is part of the
      scene.

    References:
      European Machine Vision Association, "EMVA Standard 1288", release 3.1, 2016 (temporal
      noise of image sensors, in digital numbers). A machine-vision camera's grey values vary by
      "four or five" of 256 levels from frame to frame of a still scene (Machine Vision for
      Users, "Why camera noise matters", 2013): a standard deviation of about 1.5. A cheap
      webcam's smaller pixels and automatic gain give more; curio's defaults, 3 grey levels a
      pixel and a 1 % gain flicker a frame, are estimates in that range, not measurements of the
      seed's camera.
    """
    shape = np.shape(image)
    size = int(np.prod(shape))
    if len(shape) != 3 or np.shape(field) != (2 * size,):
        raise ValueError(
            f"field: expected shape (2·H·W·C,) = ({2 * size},) for an image of shape {shape} "
            f"[H, W, C], got {np.shape(field)}"
        )
    k_gain, k_offset = jax.random.split(key)
    gain = 1 + jnp.asarray(gain_sd, jnp.float32) * jax.random.normal(k_gain, ())
    offset = jax.random.randint(k_offset, (), 0, size)
    noise = jax.lax.dynamic_slice(jnp.asarray(field, jnp.float32), (offset,), (size,))
    value = gain * jnp.asarray(image).astype(jnp.float32) + pixel_sd * noise.reshape(shape)
    return jnp.round(jnp.clip(value, 0, 255)).astype(jnp.uint8)


def range_sensor(origin, heading, offset_angle, walls: WallSet) -> jax.Array:
    """Distance to the first wall along one ray, at angle heading + offset_angle.

    Args:
      origin: the sensor's position (x, y), metres, [2].
      heading: the robot's heading θ, radians, [].
      offset_angle: the sensor's direction relative to the heading (e.g. −π/2 looks right), [].
      walls: WallSet of K segments.

    Returns:
      float32 [], metres; inf if the ray meets no wall.
    """
    _check_shape("heading", heading, (), "a scalar")
    _check_shape("offset_angle", offset_angle, (), "a scalar")
    angle = jnp.asarray(heading, jnp.float32) + jnp.asarray(offset_angle, jnp.float32)
    return cast(origin, angle[None], walls).distance[0]


def _check_shape(name, value, expected, what):
    got = np.shape(value)
    if len(got) != len(expected) or any(
        e is not None and g != e for g, e in zip(got, expected, strict=True)
    ):
        dims = ["K" if e is None else str(e) for e in expected]
        shown = "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"
        raise ValueError(f"{name}: expected shape {shown} {what}, got {got}")


def _check_walls(walls) -> None:
    """Shapes of a WallSet always; its values when they are known at trace time."""
    if not all(hasattr(walls, name) for name in WallSet._fields):
        raise ValueError(f"walls: expected a WallSet, got {type(walls).__name__}")
    _check_shape("walls.segments", walls.segments, (None, 4), "rows (x0, y0, x1, y1)")
    k = np.shape(walls.segments)[0]
    _check_shape("walls.colors", walls.colors, (k, 3), "one RGB row per segment")
    _check_shape("walls.stripe", walls.stripe, (k,), "one period per segment")
    stripe, colors = concrete(walls.stripe), concrete(walls.colors)
    if stripe is not None and not np.all(stripe > 0):
        raise ValueError(f"walls.stripe must be > 0 m, got {stripe[~(stripe > 0)][0]}")
    if colors is not None and not np.all((colors >= 0) & (colors <= 1)):
        raise ValueError("walls.colors must be RGB in [0, 1]")
