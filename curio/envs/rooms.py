"""Seed B's world: a corridor with six similar rooms off it, all doors open, seen in grey."""

from __future__ import annotations

import numpy as np

from curio.envs import camera as cam
from curio.envs.world import CreateWorld, Layout

__all__ = ["NUM_ROOMS", "Rooms", "rooms_layout"]

NUM_ROOMS = 6
CORRIDOR_LENGTH = 12.0
CORRIDOR_HALF_WIDTH = 0.6  # a 1.2 m corridor
ROOM_DEPTH = 2.4
DOOR_WIDTH = 0.8

_GREY = (0.62, 0.62, 0.60)
_SIDE = (0.78, 0.72, 0.62)
# each room's back wall has its own tint (rooms 0–2 north, west to east; 3–5 south)
_ROOM_COLORS = (
    (0.80, 0.30, 0.25),
    (0.30, 0.65, 0.35),
    (0.30, 0.40, 0.80),
    (0.95, 0.85, 0.35),
    (0.65, 0.35, 0.70),
    (0.25, 0.70, 0.75),
)


def rooms_layout(radius: float = 0.17) -> Layout:
    """The corridor along x from 0 to 12 m (y in ±0.6 m), three 4 m × 2.4 m rooms on each side.

    Each room's door is 0.8 m wide, centred on the room's corridor wall. A robot is "in" a room
    once its centre is past the doorway by its own radius, so the whole body is inside.
    """
    w, y0, depth, door = CORRIDOR_LENGTH, CORRIDOR_HALF_WIDTH, ROOM_DEPTH, DOOR_WIDTH
    room_width = w / 3
    segments, colors, stripe, rooms = [], [], [], []

    def wall(x0, y0_, x1, y1, color, period):
        segments.append((x0, y0_, x1, y1))
        colors.append(color)
        stripe.append(period)

    for side in (1.0, -1.0):  # north, then south
        y_door, y_back = side * y0, side * (y0 + depth)
        # the corridor wall on this side, with a door into each room
        edges = [0.0]
        for k in range(3):
            centre = (k + 0.5) * room_width
            edges += [centre - door / 2, centre + door / 2]
        edges.append(w)
        for a, b in zip(edges[0::2], edges[1::2], strict=True):
            wall(a, y_door, b, y_door, _GREY, 0.5)
        for k in range(3):
            x_a, x_b = k * room_width, (k + 1) * room_width
            wall(x_a, y_back, x_b, y_back, _ROOM_COLORS[len(rooms)], 0.25 + 0.05 * len(rooms))
            lo, hi = sorted((y_door + side * radius, y_back))
            rooms.append((x_a, lo, x_b, hi))
        for x in (0.0, room_width, 2 * room_width, w):  # side walls between and beside rooms
            wall(x, y_door, x, y_back, _SIDE, 0.4)
    wall(0.0, -y0, 0.0, y0, _GREY, 0.5)  # the corridor's ends
    wall(w, -y0, w, y0, _GREY, 0.5)
    margin = radius + 0.08
    return Layout(
        walls=cam.WallSet(
            segments=np.array(segments, np.float32),
            colors=np.array(colors, np.float32),
            stripe=np.array(stripe, np.float32),
        ),
        start_box=(margin, -y0 + margin, w - margin, y0 - margin),
        start_pose=(0.5, 0.0, 0.0),
        rooms=np.array(rooms, np.float32),
        size=(w, 2 * (y0 + depth)),
    )


class Rooms(CreateWorld):
    """The Create in seed B's corridor with six rooms, with a 64×64 grey webcam.

    `state.pipeline_state.room` is the room the robot is in (−1 in the corridor) and
    `rooms_entered` the rooms entered since the reset. Rooms 0–2 open north of the corridor from
    west to east, 3–5 south. With `fixed_start=True` every reset starts at (0.5, 0, 0): the west
    end of the corridor facing east, as the evaluation runs do.

    Args:
      camera: camera settings (default `camera.ROOMS_CAMERA`, 64×64×1).
      **kwargs: passed to `CreateWorld` (body, battery, dt, fixed_start).
    """

    def __init__(self, camera: cam.Camera = cam.ROOMS_CAMERA, **kwargs):
        body = kwargs.get("body")
        super().__init__(rooms_layout(body.radius if body is not None else 0.17), camera, **kwargs)
