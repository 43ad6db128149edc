"""Tile coders, the executable specification: plain Python and NumPy, float64, one input at a time.

Binary features are lists of active indices (returned as int64 NumPy arrays); a repeated index
means a feature value of 2. `curio.core.tiles` agrees with these functions index for index given
the same floating-point inputs: exactly in float64, and in float32 wherever the scaled input is
not within a rounding error of a tile boundary (there float32 may land one tile over; the tests
use power-of-two widths in float32 for that reason). The hashed coder uses the same 32-bit hash,
written here with Python integers masked to 32 bits.

References:
  Sutton & Barto, "Reinforcement Learning: An Introduction", 2nd ed., 2018, §9.5.4 (tile coding).
  Sutton, "Tile Coding Software, Version 3" (tiles3.py), http://incompleteideas.net/tiles/.
  White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, section
    "Experiment".
"""

from __future__ import annotations

import math

import numpy as np

MASK32 = 0xFFFFFFFF
FNV_OFFSET = 2166136261
FNV_PRIME = 16777619


def to_dense(indices, num_features: int) -> np.ndarray:
    """x[j] = number of times j appears in `indices`; float64 [num_features]."""
    x = np.zeros(num_features)
    for j in indices:
        x[int(j)] += 1.0
    return x


def normalize(value, low, high) -> np.ndarray:
    """y = clip((value − low) / (high − low), 0, 1)."""
    if not np.all(np.asarray(low) < np.asarray(high)):
        raise ValueError(f"low must be < high, got low={low} and high={high}")
    value = np.asarray(value, dtype=np.float64)
    return np.clip((value - low) / (high - low), 0.0, 1.0)


def decaying_trace(trace, value, decay) -> np.ndarray:
    """trace ← decay · trace + (1 − decay) · value."""
    trace = np.asarray(trace, dtype=np.float64)
    value = np.asarray(value, dtype=np.float64)
    return decay * trace + (1 - decay) * value


def uniform_tiles(value: float, low: float, high: float, num_tiles: int, num_tilings: int = 1):
    """Active tile of each of `num_tilings` uniformly displaced tilings of [low, high].

    One tiling: width w = (high − low) / num_tiles, tile = clip(⌊(v − low) / w⌋, 0, num_tiles − 1).
    T tilings: tiling t starts at low − t·w/T and has num_tiles + 1 tiles; its index is
    t·(num_tiles + 1) + ⌊u + t/T⌋ with u = clip((v − low) / w, 0, num_tiles).
    """
    width = (high - low) / num_tiles
    u = (float(value) - low) / width  # position in tile widths from low
    u = min(max(u, 0.0), float(num_tiles))  # values outside [low, high] go to the end tiles
    if num_tilings == 1:
        return np.array([min(math.floor(u), num_tiles - 1)], dtype=np.int64)
    indices = []
    for t in range(num_tilings):
        # ⌊u + t/T⌋, computed as (⌊T·u⌋ + t) // T: equal in exact arithmetic, and the floor of
        # T·u is then the only floating-point step (u + t/T would round).
        q = math.floor(u * num_tilings)
        tile = (q + t) // num_tilings
        indices.append(t * (num_tiles + 1) + tile)
    return np.array(indices, dtype=np.int64)


def luminance(r: int, g: int, b: int) -> int:
    """Rec. 601 luma in integers: (299·R + 587·G + 114·B) // 1000."""
    return (299 * int(r) + 587 * int(g) + 114 * int(b)) // 1000


def pixel_tiles(image, rows, cols, channels, num_tiles: int, tile_width: int) -> np.ndarray:
    """Active tile of each chosen pixel: p·num_tiles + min(value_p // tile_width, num_tiles − 1).

    Args:
      image: integer [height, width, 3] (RGB), [height, width, 1] or [height, width] (grey).
      rows, cols: pixel coordinates, [num_pixels].
      channels: 0 = luminance (or the grey value), 1 = R, 2 = G, 3 = B, [num_pixels].
      num_tiles, tile_width: tiles per pixel and their width in intensity levels.
    """
    image = np.asarray(image)
    indices = []
    for p, (r, c, ch) in enumerate(zip(rows, cols, channels, strict=True)):
        pixel = image[int(r), int(c)]
        if image.ndim == 2:
            value = int(pixel)
        elif image.shape[2] == 1:
            value = int(pixel[0])
        elif ch == 0:
            value = luminance(pixel[0], pixel[1], pixel[2])
        else:
            value = int(pixel[int(ch) - 1])
        tile = min(max(value // tile_width, 0), num_tiles - 1)
        indices.append(p * num_tiles + tile)
    return np.array(indices, dtype=np.int64)


def fnv1a_32(data: bytes) -> int:
    """32-bit FNV-1a of a byte string."""
    h = FNV_OFFSET
    for byte in data:
        h = ((h ^ byte) * FNV_PRIME) & MASK32
    return h


def fmix32(h: int) -> int:
    """murmur3's 32-bit finaliser."""
    h ^= h >> 16
    h = (h * 0x85EBCA6B) & MASK32
    h ^= h >> 13
    h = (h * 0xC2B2AE35) & MASK32
    h ^= h >> 16
    return h


def hash_words(words) -> int:
    """fmix32(FNV-1a(little-endian bytes of each word as 32-bit two's complement))."""
    data = b"".join((int(w) & MASK32).to_bytes(4, "little") for w in words)
    return fmix32(fnv1a_32(data))


def hashed_tiles(values, num_tilings: int, memory_size: int, ints=()) -> np.ndarray:
    """tiles3's tile coding with the fixed hash: one index in [0, memory_size) per tiling.

    For tiling t and input i, with q_i = ⌊values_i · T⌋, the coordinate is
    (q_i + t·(1 + 2i)) // T; the tuple (t, coordinates…, ints…) is hashed with `hash_words`.
    """
    qs = [math.floor(float(v) * num_tilings) for v in values]
    indices = []
    for t in range(num_tilings):
        coordinates = [t]
        for i, q in enumerate(qs):
            coordinates.append((q + t * (1 + 2 * i)) // num_tilings)
        coordinates.extend(int(n) for n in ints)
        indices.append(hash_words(coordinates) % memory_size)
    return np.array(indices, dtype=np.int64)
