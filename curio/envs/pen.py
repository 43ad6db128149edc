"""Seed A's pen: a walled rectangle a few robot lengths across, seen by a colour webcam."""

from __future__ import annotations

import numpy as np

from curio.envs import camera as cam
from curio.envs.world import CreateWorld, Layout

__all__ = ["PEN_SIZE", "Pen", "pen_layout"]

# 2.4 m × 1.8 m: seven by five Create diameters, "a few robot lengths across" (seed A, Figure 1)
PEN_SIZE = (2.4, 1.8)


def pen_layout(width: float = PEN_SIZE[0], depth: float = PEN_SIZE[1], radius: float = 0.17):
    """Four walls, each its own colour and stripe period, so the camera can tell them apart."""
    if not (width > 4 * radius and depth > 4 * radius):
        raise ValueError(f"pen of {width} × {depth} m is too small for a robot of radius {radius}")
    segments = np.array(
        [
            [0.0, 0.0, width, 0.0],  # south
            [width, 0.0, width, depth],  # east
            [width, depth, 0.0, depth],  # north
            [0.0, depth, 0.0, 0.0],  # west
        ],
        np.float32,
    )
    colors = np.array(
        [[0.80, 0.20, 0.18], [0.20, 0.65, 0.30], [0.20, 0.30, 0.80], [0.85, 0.78, 0.20]],
        np.float32,
    )
    stripe = np.array([0.20, 0.30, 0.25, 0.35], np.float32)
    margin = radius + 0.05
    return Layout(
        walls=cam.WallSet(segments=segments, colors=colors, stripe=stripe),
        start_box=(margin, margin, width - margin, depth - margin),
        start_pose=(width / 2, depth / 2, 0.0),
        rooms=np.zeros((0, 4), np.float32),
        size=(width, depth),
    )


class Pen(CreateWorld):
    """The Create in seed A's pen with a 120×160 colour webcam; the start pose comes from the key.

    Args:
      camera: the camera settings (default `camera.PEN_CAMERA`, 120×160×3).
      width, depth: the pen's inside size in metres (default 2.4 × 1.8).
      **kwargs: passed to `CreateWorld` (body, battery, dt, fixed_start).
    """

    def __init__(
        self,
        camera: cam.Camera = cam.PEN_CAMERA,
        *,
        width: float = PEN_SIZE[0],
        depth: float = PEN_SIZE[1],
        **kwargs,
    ):
        body = kwargs.get("body")
        radius = body.radius if body is not None else 0.17
        super().__init__(pen_layout(width, depth, radius), camera, **kwargs)
