"""Plane geometry of a round robot among zero-thickness wall segments: clearance and contact."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["Contact", "closest_points", "nearest_wall", "wall_distance", "wrap_angle"]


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


def closest_points(point, segments) -> tuple[jax.Array, jax.Array]:
    """The nearest point of each segment [K, 4] to `point` [2], and its squared distance.

    Returns:
      (points [K, 2], squared distances [K]).
    """
    a, b = segments[:, :2], segments[:, 2:]
    ab = b - a
    length2 = jnp.maximum(jnp.sum(ab * ab, axis=1), 1e-12)
    t = jnp.clip(jnp.sum((point[None, :] - a) * ab, axis=1) / length2, 0.0, 1.0)
    closest = a + t[:, None] * ab
    return closest, jnp.sum(jnp.square(closest - point[None, :]), axis=1)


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
