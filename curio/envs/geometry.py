"""Plane geometry of a round robot among zero-thickness wall segments: clearance, contact, and
the time of impact of a disc swept along an arc."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Contact",
    "arc_point",
    "closest_points",
    "nearest_wall",
    "sweep_disc",
    "wall_distance",
    "wrap_angle",
]


class Contact(NamedTuple):
    """The wall nearest to a point.

    Attributes:
      distance: distance from the point to the nearest segment, m, [].
      point: the nearest point on that segment, [2].
      wall: index of that segment, int32 [].
    """

    distance: jax.Array
    point: jax.Array
    wall: jax.Array


def _dot2(x, v):
    """x · v over a last axis of two, written out: XLA's CPU backend runs a batched dot of
    inner size 2 as a loop of tiny matrix products, many times slower than two multiplies."""
    return x[..., 0] * v[..., 0] + x[..., 1] * v[..., 1]


def closest_points(point, segments) -> tuple[jax.Array, jax.Array]:
    """The nearest point of each segment [K, 4] to `point` [2], and its squared distance.

    Returns:
      (points [K, 2], squared distances [K]).
    """
    a, b = segments[:, :2], segments[:, 2:]
    ab = b - a
    length2 = jnp.maximum(_dot2(ab, ab), 1e-12)
    t = jnp.clip(_dot2(point[None, :] - a, ab) / length2, 0.0, 1.0)
    closest = a + t[:, None] * ab
    offset = closest - point[None, :]
    return closest, _dot2(offset, offset)


def wall_distance(point, segments) -> jax.Array:
    """Distance from `point` [2] to the nearest of the segments [K, 4]: min over `nearest_wall`.

    The same distance as `nearest_wall(...).distance` without finding which wall it is (a
    minimum is much cheaper than an argmin on the CPU), for the many clearance tests of a step.
    """
    return jnp.sqrt(jnp.min(closest_points(point, segments)[1]))


def nearest_wall(point, segments) -> Contact:
    """The nearest point of any segment to `point`.

    For a segment from a to b the nearest point is a + t·(b − a), with
    t = clip((p − a)·(b − a) / |b − a|², 0, 1).

    Args:
      point: [2], metres.
      segments: [K, 4], rows (x0, y0, x1, y1).

    Returns:
      Contact(distance [], point [2], wall int32 []).
    """
    closest, d2 = closest_points(point, segments)
    wall = jnp.argmin(d2).astype(jnp.int32)
    return Contact(distance=jnp.sqrt(d2[wall]), point=closest[wall], wall=wall)


def wrap_angle(angle):
    """Angle wrapped into (−π, π]."""
    return jnp.pi - jnp.mod(jnp.pi - angle, 2 * jnp.pi)


# below this |x| the ratios tan(x)/x and atan(x)/x are their two-term series (float32 exact there)
_SMALL = 1e-3


def _tanc(x):
    """tan(x) / x, 1 at x = 0."""
    safe = jnp.where(jnp.abs(x) < _SMALL, 1.0, x)
    return jnp.where(jnp.abs(x) < _SMALL, 1 + x * x / 3, jnp.tan(safe) / safe)


def _atanc(x):
    """atan(x) / x, 1 at x = 0."""
    safe = jnp.where(jnp.abs(x) < _SMALL, 1.0, x)
    return jnp.where(jnp.abs(x) < _SMALL, 1 - x * x / 3, jnp.arctan(safe) / safe)


def arc_point(t, *, heading, length, turn):
    """The displacement of a point driven along an arc, at the arc's tangent-half parameter t.

    A differential drive at constant wheel speeds moves its centre along a circular arc of
    length L (signed: negative in reverse) while its heading turns by Δθ. With β = Δθ/2,
    T = tan β and q = (L/2)·tan(β)/β, the tangent-half (Weierstrass) parametrisation of the arc,

        P(t) = (2q·t · h + 2q·T·t² · h⊥) / (1 + T²t²),    t ∈ [0, 1],

    with h = (cos θ, sin θ) the start heading and h⊥ = (−sin θ, cos θ), is rational in t, so a
    wall's contact condition along it is a quadratic in t (`sweep_disc`). P(1) is the whole
    step's chord; the step's fraction s reached at t is s = atan(T·t)/β (t itself on a
    straight line), and P(t) = `create.integrate`'s displacement at s·Δt.

    Args:
      t: the parameter, [...].
      heading: θ at the start, rad, [].
      length: L, m, [].
      turn: Δθ, rad, |Δθ| < π, [].

    Returns:
      (displacement [..., 2], the fraction s of the step, [...]).
    """
    beta = 0.5 * turn
    big_t = jnp.tan(beta)
    q = 0.5 * length * _tanc(beta)
    h = jnp.stack([jnp.cos(heading), jnp.sin(heading)])
    h_perp = jnp.stack([-h[1], h[0]])
    t = jnp.asarray(t)
    denom = 1 + big_t * big_t * t * t
    along = (2 * q * t / denom)[..., None]
    across = (2 * q * big_t * t * t / denom)[..., None]
    fraction = t * _tanc(beta) * _atanc(big_t * t)
    return along * h + across * h_perp, fraction


def _entering_root(a, b, c):
    """The least t in [0, 1] at which a·t² + b·t + c, ≥ 0 at t = 0, turns negative; inf if none.

    c is clamped to ≥ 0 (a body that starts a hair inside a wall, by rounding, is treated as
    touching it). The roots are taken in the stable form q = −(b + sign(b)·√(b² − 4ac))/2,
    t = c/q and t = q/a, and a root counts where the quadratic falls through it (slope < 0, or
    slope 0 with a < 0: a tangent start that curves in).
    """
    c = jnp.maximum(c, 0.0)
    disc = b * b - 4 * a * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    q = -0.5 * (b + jnp.where(b >= 0, sq, -sq))
    inf = jnp.asarray(jnp.inf, a.dtype)
    best = inf
    for num, den in ((c, q), (q, a)):
        ok_den = den != 0
        t = num / jnp.where(ok_den, den, 1.0)
        slope = 2 * a * t + b
        falls = (slope < 0) | ((slope == 0) & (a < 0))
        valid = ok_den & (disc >= 0) & (t >= 0) & (t <= 1) & falls
        best = jnp.minimum(best, jnp.where(valid, jnp.maximum(t, 0.0), inf))
    return best


def sweep_disc(center, *, heading, length, turn, radius, segments) -> jax.Array:
    """Where along one step's arc a disc first touches each wall: closed form, per segment.

    The disc's centre moves along `arc_point`'s P(t) from `center`. It touches a segment a–b
    first either on the segment's side, where its distance to the segment's line reaches r with
    the foot of the perpendicular inside the segment, or at an end E, where |p − E| = r. With
    n the unit normal of the line on the centre's side, g₀ = n·(p₀ − a) and d = p₀ − E, and
    multiplying through by 1 + T²t² > 0, both conditions are quadratics in t:

        side:  (g₀ − r)(1 + T²t²) + 2q(n·h)·t + 2qT(n·h⊥)·t² = 0
        end:   (|d|² − r²)(1 + T²t²) + 4q(d·h)·t + 4qT(d·h⊥)·t² + 4q²t² = 0

    and the first contact is the least root in [0, 1] through which the left side falls.

    Args:
      center: the disc's centre at the start, [2].
      heading, length, turn: the step's arc (`arc_point`).
      radius: r, m.
      segments: [K, 4], rows (x0, y0, x1, y1).

    Returns:
      t of first contact for each segment, [K]; inf where the disc stays clear of it all step.
    """
    beta = 0.5 * turn
    big_t = jnp.tan(beta)
    q = 0.5 * length * _tanc(beta)
    h = jnp.stack([jnp.cos(heading), jnp.sin(heading)])
    h_perp = jnp.stack([-h[1], h[0]])
    r2 = radius * radius
    a_pt, b_pt = segments[:, :2], segments[:, 2:]
    ab = b_pt - a_pt
    seg_len = jnp.sqrt(jnp.maximum(_dot2(ab, ab), 1e-24))
    e = ab / seg_len[:, None]
    rel = center[None, :] - a_pt
    cross = e[:, 0] * rel[:, 1] - e[:, 1] * rel[:, 0]
    side = jnp.where(cross >= 0, 1.0, -1.0)
    n = side[:, None] * jnp.stack([-e[:, 1], e[:, 0]], axis=1)  # unit normal towards the centre
    g0 = jnp.abs(cross)
    c = g0 - radius
    t_side = _entering_root(
        c * big_t * big_t + 2 * q * big_t * _dot2(n, h_perp), 2 * q * _dot2(n, h), c
    )
    # the side contact counts only where the foot of the perpendicular lies on the segment
    t_eval = jnp.where(jnp.isfinite(t_side), t_side, 0.0)
    denom = 1 + big_t * big_t * t_eval * t_eval
    moved_along = 2 * q * t_eval * (_dot2(e, h) + big_t * t_eval * _dot2(e, h_perp)) / denom
    foot = _dot2(rel, e) + moved_along
    t_side = jnp.where((foot >= 0) & (foot <= seg_len), t_side, jnp.inf)

    def t_end(end):  # the first contact with each of the points `end` [P, 2], [P]
        d = center[None, :] - end
        c = _dot2(d, d) - r2
        a = c * big_t * big_t + 4 * q * big_t * _dot2(d, h_perp) + 4 * q * q
        return _entering_root(a, 4 * q * _dot2(d, h), c)

    shared = _shared_ends(segments)
    if shared is None:
        return jnp.minimum(t_side, jnp.minimum(t_end(a_pt), t_end(b_pt)))
    # walls that meet share an end: each distinct point is tested once (the rooms' 48 ends are
    # 28 points), by the same arithmetic, so the times are the same to the bit
    points, of_a, of_b = shared
    t_point = t_end(jnp.asarray(points, segments.dtype))
    return jnp.minimum(t_side, jnp.minimum(t_point[of_a], t_point[of_b]))


def _shared_ends(segments):
    """The distinct end points of concrete segments [K, 4] and each segment's two indices into
    them, (points [P, 2], index of a [K], index of b [K]); None for traced segments."""
    try:
        ends = np.asarray(segments)
    except jax.errors.TracerArrayConversionError:
        return None
    ends = np.concatenate([ends[:, :2], ends[:, 2:]])  # [2K, 2]
    points, index = np.unique(ends, axis=0, return_inverse=True)
    index = index.reshape(-1)
    if len(points) == len(ends):
        return None  # no end shared: the plain form
    k = len(segments)
    return points, index[:k], index[k:]
