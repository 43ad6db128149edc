"""Records passed between the robot shell's threads. Plain NumPy and the standard library only."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Frame", "LinkStats", "SensorFrame"]


class SensorFrame(NamedTuple):
    """One complete, checksum-valid sensor stream frame, as the link received it.

    Attributes:
      values: Open Interface packet id -> its integer value (signed where the spec says so).
      t: `time.monotonic()` when the frame's last byte was parsed, s.
      seq: frames received since the link was created (0, 1, 2, ...), across reconnects.
    """

    values: dict[int, int]
    t: float
    seq: int


class Frame(NamedTuple):
    """One camera frame, already resized to what the agent takes.

    Attributes:
      image: uint8 [H, W, C].
      t: `time.monotonic()` when the frame was grabbed, s.
      seq: frames grabbed since the camera was started (0, 1, 2, ...).
    """

    image: np.ndarray
    t: float
    seq: int


class LinkStats(NamedTuple):
    """Counters of a serial link since it was created.

    Attributes:
      frames: checksum-valid frames parsed.
      parse_errors: bad frames (a wrong length byte, packet id, checksum, or a value outside
        its documented range), each counted once.
      reconnects: times the port was reopened after a disconnect.
      bytes_in: bytes read; bytes_out: bytes written.
      connected: whether the port is open now.
      discarded_bytes: bytes dropped while resynchronising (noise, bad frames' bytes).
      out_of_range: checksum-valid frames rejected for a value outside its range.
    """

    frames: int
    parse_errors: int
    reconnects: int
    bytes_in: int
    bytes_out: int
    connected: bool
    discarded_bytes: int = 0
    out_of_range: int = 0
