"""Tile coders: binary features as fixed-length vectors of active indices.

A binary feature vector with a fixed number of ones is stored as the int32 indices of its active
components, `[num_active]`, rather than as a dense `[num_features]` vector of zeros and ones: the
GVFs' updates only touch the active components, and the index form is the same size whatever the
number of features. An index that appears twice means a feature value of 2, so the dense form
(`to_dense`) is a count vector.

Three coders, each a frozen dataclass whose shape-deciding sizes are static, called on one input
and batched with `jax.vmap` at the call site:

- `UniformTiler`: one scalar in [low, high], one or more uniformly displaced tilings. The
  rotation GVF's feature in the surprise experiment is `UniformTiler(0.0, 1.0, 16)` applied to a
  decaying trace (`decaying_trace`) of the normalised (`normalize`) battery current.
- `PixelTiler`: a fixed random choice of pixels and channels of a camera frame, each value tiled
  into non-overlapping tiles (the forward GVF's feature).
- `HashedTiler`: many-dimensional tile coding hashed into a fixed memory, after Sutton's tiles3,
  with a fixed 32-bit integer hash so that it is jittable and exactly reproducible.

References:
  Sutton & Barto, "Reinforcement Learning: An Introduction", 2nd ed., 2018, §9.5.4 (tile coding).
  Sutton, "Tile Coding Software, Version 3" (tiles3.py), http://incompleteideas.net/tiles/.
  White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", AAAI-14 workshop on
    Sequential Decision-Making with Big Data, 2014, section "Experiment".
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from curio.core._checks import check_range, check_scalar, check_shape, concrete

__all__ = [
    "HashedTiler",
    "PixelTiler",
    "UniformTiler",
    "decaying_trace",
    "normalize",
    "to_dense",
]


def _check_int(name: str, value, low: int, high: int | None = None) -> None:
    """Raise ValueError unless `value` is a Python int in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    if value < low or (high is not None and value > high):
        allowed = f"in [{low}, {high}]" if high is not None else f">= {low}"
        raise ValueError(f"{name} must be an int {allowed}, got {value}")


def _as_float(value) -> jax.Array:
    """`value` as a JAX array of a floating dtype (integers become the default float)."""
    value = jnp.asarray(value)
    return value.astype(jnp.promote_types(value.dtype, jnp.float32))


def _check_integer_dtype(name: str, value) -> None:
    dtype = jnp.asarray(value).dtype if not hasattr(value, "dtype") else value.dtype
    if not jnp.issubdtype(dtype, jnp.integer):
        raise ValueError(f"{name}: expected an integer array, got dtype {dtype}")


# --------------------------------------------------------------------------------------------
# Helpers on features and signals.


def to_dense(indices, num_features: int, dtype=jnp.float32) -> jax.Array:
    """The dense count vector of a vector of active indices.

        x[j] = #{k : indices[k] = j},   j = 0 … num_features − 1

    so a binary feature vector with `len(indices)` ones, and 2 where an index repeats.

    Args:
      indices: active feature indices, int [num_active], each in [0, num_features). Checked when
        concrete; a traced index out of range is dropped (JAX scatter semantics), never wrapped.
      num_features: length of the dense vector (static).
      dtype: dtype of the result.

    Returns:
      x: counts, dtype [num_features]. Batch with `jax.vmap(to_dense, in_axes=(0, None))`.

    References:
      Sutton & Barto, "Reinforcement Learning: An Introduction", 2nd ed., 2018, §9.5.4.
    """
    _check_int("num_features", num_features, 1)
    if jnp.ndim(indices) != 1:
        raise ValueError(f"indices: expected shape (num_active,), got {tuple(jnp.shape(indices))}")
    _check_integer_dtype("indices", indices)
    check_range("indices", indices, 0, num_features, closed_high=False)
    indices = jnp.asarray(indices)
    return (
        jnp.zeros((num_features,), dtype)
        .at[indices]
        .add(1, mode="drop", wrap_negative_indices=False)
    )


def normalize(value, *, low, high) -> jax.Array:
    """Scale a signal from [low, high] to [0, 1], clipping values outside.

        y = clip((value − low) / (high − low), 0, 1)

    Args:
      value: the signal, any shape [...] (integers are converted to the default float).
      low: value mapped to 0, scalar or the shape of `value`.
      high: value mapped to 1, scalar or the shape of `value`; must exceed `low` (checked when
        both are concrete).

    Returns:
      y: the scaled signal in [0, 1], [...].

    References:
      White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, section
        "Experiment" (the battery current is tiled on [0, 1] with tiles of width 1/16).
    """
    low_c, high_c = concrete(low), concrete(high)
    if low_c is not None and high_c is not None and np.any(low_c >= high_c):
        raise ValueError(f"low must be < high, got low={low_c} and high={high_c}")
    value = _as_float(value)
    return jnp.clip((value - low) / (high - low), 0.0, 1.0)


def decaying_trace(trace, value, *, decay) -> jax.Array:
    """One step of an exponentially decaying trace of a signal.

        trace ← decay · trace + (1 − decay) · value

    so that a constant signal is reached at the rate 1 − decay, and decay = 0 is the signal
    itself.

    Args:
      trace: the trace at t − 1, [...].
      value: the signal at t, the shape of `trace`.
      decay: in [0, 1] (checked when concrete), scalar or the shape of `trace`.

    Returns:
      trace: the trace at t, [...].

    References:
      White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, section
        "Experiment" (the rotation GVF's feature is "a decaying trace of the observed battery
        current").

    Note:
      The paper does not give the trace's decay rate or form; this is the usual exponentially
      weighted average, and the decay is a parameter.
    """
    check_shape("value", value, jnp.shape(trace), "the shape of trace")
    check_range("decay", decay, 0.0, 1.0)
    return decay * trace + (1 - decay) * value


# --------------------------------------------------------------------------------------------
# Uniform tile coding of one scalar.


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=[],
    meta_fields=["low", "high", "num_tiles", "num_tilings"],
)
@dataclasses.dataclass(frozen=True)
class UniformTiler:
    """Tile coding of one scalar on [low, high] with uniformly displaced tilings.

    With one tiling (the default), w = (high − low) / num_tiles and

        index = clip(⌊(v − low) / w⌋, 0, num_tiles − 1),   num_features = num_tiles.

    With T = num_tilings > 1, tiling t = 0 … T − 1 is displaced by t·w/T (its tiles start at
    low − t·w/T), so it needs num_tiles + 1 tiles to cover [low, high]:

        u     = clip((v − low) / w, 0, num_tiles)
        tileₜ = ⌊u + t/T⌋ = (⌊T·u⌋ + t) div T             (integer floor division)
        indexₜ = t·(num_tiles + 1) + tileₜ,   num_features = T·(num_tiles + 1).

    Values outside [low, high] fall in the end tiles. The rotation GVF's feature in the surprise
    experiment is `UniformTiler(0.0, 1.0, 16)` on a decaying trace of the normalised battery
    current: one tiling, width 1/16.

    Example:
      >>> tiler = UniformTiler(0.0, 1.0, 16)
      >>> tiler(0.5), tiler.num_features
      (Array([8], dtype=int32), 16)

    Attributes:
      low: lower end of the tiled range (static).
      high: upper end of the tiled range, > low (static).
      num_tiles: tiles per tiling across [low, high], >= 1 (static).
      num_tilings: number of displaced tilings, >= 1 (static).

    References:
      Sutton & Barto, "Reinforcement Learning: An Introduction", 2nd ed., 2018, §9.5.4
        (uniformly offset tilings, Figure 9.11).
      White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, section
        "Experiment".

    Note:
      ⌊u + t/T⌋ is computed as (⌊T·u⌋ + t) div T, which is equal in exact arithmetic and avoids a
      rounding in u + t/T; the floor of T·u is the only floating-point step. In float32 a value
      within a rounding error of a tile boundary can land one tile over from the float64
      reference (for widths that are not powers of two); that is an inherent property of
      tiling in finite precision, not a bias. A NaN value gives an unspecified index, still in
      range.
    """

    low: float
    high: float
    num_tiles: int
    num_tilings: int = 1

    def __post_init__(self):
        _check_int("num_tiles", self.num_tiles, 1)
        _check_int("num_tilings", self.num_tilings, 1)
        for name in ("low", "high"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise ValueError(f"{name} must be a Python float, got {type(value).__name__}")
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        if not self.low < self.high:
            raise ValueError(f"low must be < high, got low={self.low} and high={self.high}")

    @property
    def num_features(self) -> int:
        """Length of the dense feature vector."""
        if self.num_tilings == 1:
            return self.num_tiles
        return self.num_tilings * (self.num_tiles + 1)

    @property
    def num_active(self) -> int:
        """Number of active indices per input (one per tiling)."""
        return self.num_tilings

    def __call__(self, value) -> jax.Array:
        """The active tile of each tiling.

        Args:
          value: the scalar to code, [] (integers are converted to the default float).

        Returns:
          indices: int32 [num_tilings], in [0, num_features).
        """
        check_scalar("value", value)
        value = _as_float(value)
        T = self.num_tilings
        width = (self.high - self.low) / self.num_tiles
        u = jnp.clip((value - self.low) / width, 0.0, self.num_tiles)
        q = jnp.floor(u * T).astype(jnp.int32)
        t = jnp.arange(T, dtype=jnp.int32)
        last = self.num_tiles - 1 if T == 1 else self.num_tiles
        tile = jnp.clip((q + t) // T, 0, last)
        return t * (last + 1) + tile


# --------------------------------------------------------------------------------------------
# Tiles of randomly chosen pixels.


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _draw_pixels(key, height: int, width: int, num_channels: int, num_pixels: int):
    """`PixelTiler.create`'s draw, one compiled program (integers only: the same draw as op by
    op, which compiled a program for each of its dozen operations, about a second in all)."""
    key_pixels, key_channels = jax.random.split(key)
    positions = jax.random.choice(key_pixels, height * width, (num_pixels,), replace=False).astype(
        jnp.int32
    )
    if num_channels == 1:
        channels = jnp.zeros((num_pixels,), jnp.int32)
    else:
        channels = jax.random.randint(key_channels, (num_pixels,), 0, num_channels + 1)
    return positions // width, positions % width, channels.astype(jnp.int32)


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["rows", "cols", "channels"],
    meta_fields=["height", "width", "num_channels", "num_tiles", "tile_width"],
)
@dataclasses.dataclass(frozen=True)
class PixelTiler:
    """Tiles of a fixed random choice of pixels and channels of a camera frame.

    For pixel p at (rowsₚ, colsₚ) with channel cₚ ∈ {0 = luminance, 1 = R, 2 = G, 3 = B}:

        Y      = (299·R + 587·G + 114·B) div 1000           (integer Rec. 601 luma)
        valueₚ = Y if cₚ = 0 else the image's channel cₚ − 1 at (rowsₚ, colsₚ)
        indexₚ = p·num_tiles + min(valueₚ div tile_width, num_tiles − 1)

    so each pixel has its own block of num_tiles non-overlapping tiles and exactly one of them is
    active. For a greyscale camera (num_channels = 1) the only channel is 0, the grey value.
    Build with `PixelTiler.create(key, ...)`; the pixels are data fields, so tilers with
    different draws but the same sizes share one compiled function and can be vmapped.

    Example:
      >>> tiler = PixelTiler.create(jax.random.key(0))
      >>> frame = jnp.zeros((120, 160, 3), jnp.uint8)   # a black camera frame
      >>> active = tiler(frame)                         # int32 [100]
      >>> active.shape, tiler.num_features, bool(jnp.all(active % 16 == 0))
      ((100,), 1600, True)

    Attributes:
      rows: row of each chosen pixel, int32 [num_pixels].
      cols: column of each chosen pixel, int32 [num_pixels].
      channels: channel of each chosen pixel, int32 [num_pixels], in [0, num_channels] for
        colour and 0 for greyscale.
      height: image height in pixels (static).
      width: image width in pixels (static).
      num_channels: 3 (RGB) or 1 (grey) (static).
      num_tiles: tiles per pixel (static).
      tile_width: width of each tile in intensity levels (static).

    References:
      White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, section
        "Experiment" (the forward GVF's features: 100 random pixels of a 120×160 image, luminance
        or a colour channel chosen at random, 16 tiles of width 16).
      Sutton & Barto, "Reinforcement Learning: An Introduction", 2nd ed., 2018, §9.5.4.
      ITU-R Recommendation BT.601 (luma weights 0.299, 0.587, 0.114).

    Note:
      The paper prints 16,000 components with 100 active, but 100 pixels × 16 tiles of width 16
      gives 1,600, so the sizes are parameters and the default follows the arithmetic:
      num_features = num_pixels · num_tiles = 1,600.
      The paper does not say how luminance is computed; this is Rec. 601 luma in exact integer
      arithmetic (int32), so that the code and the reference agree bit for bit. A value below 0
      (possible only for signed integer images) is clipped into the pixel's first tile.
    """

    rows: jax.Array
    cols: jax.Array
    channels: jax.Array
    height: int
    width: int
    num_channels: int
    num_tiles: int
    tile_width: int

    def __post_init__(self):
        # Only the static fields: the data fields may be tracers or placeholders here, since
        # JAX rebuilds the dataclass through its constructor when it unflattens it.
        _check_positive_sizes(
            height=self.height,
            width=self.width,
            num_tiles=self.num_tiles,
            tile_width=self.tile_width,
        )
        if self.num_channels not in (1, 3) or isinstance(self.num_channels, bool):
            raise ValueError(f"num_channels must be 1 (grey) or 3 (RGB), got {self.num_channels}")

    @classmethod
    def create(
        cls,
        key,
        *,
        height: int = 120,
        width: int = 160,
        num_channels: int = 3,
        num_pixels: int = 100,
        num_tiles: int = 16,
        tile_width: int = 16,
    ) -> PixelTiler:
        """Draw the pixels and channels once.

            positions ~ num_pixels of {0 … height·width − 1}, uniformly without replacement
            rowsₚ = positionₚ div width,  colsₚ = positionₚ mod width
            channelsₚ ~ uniform on {0, 1, 2, 3}  (0 for num_channels = 1)

        Args:
          key: a JAX random key.
          height: image height, >= 1.
          width: image width, >= 1.
          num_channels: 3 for RGB frames, 1 for greyscale.
          num_pixels: number of pixels to choose, in [1, height·width].
          num_tiles: tiles per pixel, >= 1.
          tile_width: tile width in intensity levels, >= 1.

        Returns:
          A PixelTiler with num_features = num_pixels · num_tiles, num_active = num_pixels.

        References:
          White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, section
            "Experiment".
        """
        _check_positive_sizes(
            height=height, width=width, num_tiles=num_tiles, tile_width=tile_width
        )
        if num_channels not in (1, 3) or isinstance(num_channels, bool):
            raise ValueError(f"num_channels must be 1 (grey) or 3 (RGB), got {num_channels}")
        _check_int("num_pixels", num_pixels, 1, height * width)
        rows, cols, channels = _draw_pixels(key, height, width, num_channels, num_pixels)
        return cls(
            rows=rows,
            cols=cols,
            channels=channels,
            height=height,
            width=width,
            num_channels=num_channels,
            num_tiles=num_tiles,
            tile_width=tile_width,
        )

    @property
    def num_pixels(self) -> int:
        """Number of chosen pixels."""
        return self.rows.shape[-1]

    @property
    def num_features(self) -> int:
        """Length of the dense feature vector: num_pixels · num_tiles."""
        return self.num_pixels * self.num_tiles

    @property
    def num_active(self) -> int:
        """Number of active indices per frame: one per pixel."""
        return self.num_pixels

    def __call__(self, image) -> jax.Array:
        """The active tile of each chosen pixel.

        Args:
          image: uint8 (any integer dtype) [height, width, num_channels]; [height, width] is also
            accepted when num_channels = 1.

        Returns:
          indices: int32 [num_pixels], index p in [p·num_tiles, (p + 1)·num_tiles).
        """
        shape = tuple(jnp.shape(image))
        full = (self.height, self.width, self.num_channels)
        if self.num_channels == 1:
            if shape not in (full, full[:2]):
                raise ValueError(f"image: expected shape {full} or {full[:2]}, got {shape}")
        elif shape != full:
            raise ValueError(f"image: expected shape {full} (height, width, RGB), got {shape}")
        _check_integer_dtype("image", image)
        image = jnp.asarray(image).astype(jnp.int32)
        if image.ndim == 2:
            image = image[:, :, None]
        pixels = image[self.rows, self.cols]  # [num_pixels, num_channels]
        if self.num_channels == 1:
            value = pixels[:, 0]
        else:
            luma = (299 * pixels[:, 0] + 587 * pixels[:, 1] + 114 * pixels[:, 2]) // 1000
            table = jnp.concatenate([luma[:, None], pixels], axis=1)  # [num_pixels, 4]
            value = jnp.take_along_axis(table, self.channels[:, None], axis=1)[:, 0]
        tile = jnp.clip(value // self.tile_width, 0, self.num_tiles - 1)
        offset = jnp.arange(self.num_pixels, dtype=jnp.int32) * self.num_tiles
        return offset + tile


def _check_positive_sizes(**sizes) -> None:
    for name, value in sizes.items():
        _check_int(name, value, 1)


# --------------------------------------------------------------------------------------------
# Hashed tile coding (tiles3).

_FNV_OFFSET = np.uint32(2166136261)
_FNV_PRIME = np.uint32(16777619)
_FMIX_1 = np.uint32(0x85EBCA6B)
_FMIX_2 = np.uint32(0xC2B2AE35)


def _fmix32(h: jax.Array) -> jax.Array:
    """murmur3's 32-bit finaliser, uint32 [...] -> uint32 [...]."""
    h = h ^ (h >> 16)
    h = h * _FMIX_1
    h = h ^ (h >> 13)
    h = h * _FMIX_2
    return h ^ (h >> 16)


def _hash32(words: jax.Array) -> jax.Array:
    """FNV-1a over the little-endian bytes of 32-bit words, then fmix32; uint32 [..., n] -> [...].

    Arithmetic is modulo 2³² (uint32 wrap-around). Identical to `curio.reference.tiles.hash_words`.
    """
    h = jnp.full(words.shape[:-1], _FNV_OFFSET, jnp.uint32)
    for j in range(words.shape[-1]):  # static and short: one word per coordinate
        word = words[..., j]
        for shift in (0, 8, 16, 24):
            h = (h ^ ((word >> shift) & np.uint32(0xFF))) * _FNV_PRIME
    return _fmix32(h)


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=[],
    meta_fields=["num_tilings", "memory_size", "num_inputs"],
)
@dataclasses.dataclass(frozen=True)
class HashedTiler:
    """Hashed tile coding of several inputs, after Sutton's tiles3, jittable.

    Inputs are scaled by the caller so that one unit is one tile width. With T = num_tilings,
    for tiling t = 0 … T − 1 and input i = 0 … d − 1:

        qᵢ          = ⌊valuesᵢ · T⌋
        coordinateᵢ = (qᵢ + t·(1 + 2i)) div T               (integer floor division)
        indexₜ      = H(t, coordinate₀, …, coordinate_{d−1}, ints…) mod memory_size

    the asymmetric displacement (1, 3, 5, …) of tiles3. H is a fixed 32-bit hash: FNV-1a over
    the little-endian bytes of each coordinate as a 32-bit two's-complement word (offset basis
    2166136261, prime 16777619), followed by murmur3's fmix32 finaliser, all in uint32
    arithmetic with wrap-around. The same tuple always gives the same index, so nearby inputs
    share tiles; distinct tuples collide only by chance (≈ 1 / memory_size).

    Example:
      >>> tiler = HashedTiler(num_tilings=8, memory_size=4096, num_inputs=2)
      >>> x, y = 0.3, -1.2                              # tiles of width 0.25 in each input
      >>> tiler(jnp.array([x / 0.25, y / 0.25])).shape  # int32 [8], one index per tiling
      (8,)

    Attributes:
      num_tilings: T, >= 1; a power of two gives the best displacements (static).
      memory_size: number of features, in [1, 2³¹] (static).
      num_inputs: d, the length of `values`, >= 0 (static).

    References:
      Sutton, "Tile Coding Software, Version 3" (tiles3.py, function `tiles`),
        http://incompleteideas.net/tiles/tiles3.html.
      Sutton & Barto, "Reinforcement Learning: An Introduction", 2nd ed., 2018, §9.5.4
        (hashing, and asymmetric offsets (1, 3, 5, …)).
      Fowler, Noll & Vo, FNV hash; Appleby, MurmurHash3 (fmix32).

    Note:
      tiles3 hashes with a Python dict (an index table that grows until full) or Python's
      `hash`; neither can run under `jit`, and Python's `hash` of a tuple is not stable across
      versions. A fixed integer hash is used instead, so indices differ from tiles3's while the
      tiling is the same. Requires |valuesᵢ · T| < 2³¹. XLA flushes subnormal floats to zero,
      so a negative input smaller in magnitude than the least normal float (≈ 1e-38 in float32)
      gets coordinate 0 rather than −1, unlike plain NumPy or Python.
    """

    num_tilings: int
    memory_size: int
    num_inputs: int

    def __post_init__(self):
        _check_int("num_tilings", self.num_tilings, 1)
        _check_int("memory_size", self.memory_size, 1, 2**31)
        _check_int("num_inputs", self.num_inputs, 0)

    @property
    def num_features(self) -> int:
        """Length of the dense feature vector: memory_size."""
        return self.memory_size

    @property
    def num_active(self) -> int:
        """Number of active indices per input (one per tiling)."""
        return self.num_tilings

    def __call__(self, values, ints=None) -> jax.Array:
        """The hashed active tile of each tiling.

        Args:
          values: the inputs in tile widths, float [num_inputs].
          ints: optional extra integers hashed with every tiling (an action, say), int [k].

        Returns:
          indices: int32 [num_tilings], in [0, memory_size).
        """
        check_shape("values", values, (self.num_inputs,), "num_inputs")
        values = _as_float(values)
        T = self.num_tilings
        d = self.num_inputs
        q = jnp.floor(values * T).astype(jnp.int32)  # [d]
        t = jnp.arange(T, dtype=jnp.int32)[:, None]  # [T, 1]
        displacement = t * (1 + 2 * jnp.arange(d, dtype=jnp.int32))[None, :]  # [T, d]
        coordinates = (q[None, :] + displacement) // T  # [T, d]
        columns = [t, coordinates]
        if ints is not None:
            if jnp.ndim(ints) != 1:
                raise ValueError(f"ints: expected shape (k,), got {tuple(jnp.shape(ints))}")
            _check_integer_dtype("ints", ints)
            ints = jnp.asarray(ints).astype(jnp.int32)
            columns.append(jnp.broadcast_to(ints[None, :], (T, ints.shape[0])))
        words = jax.lax.bitcast_convert_type(jnp.concatenate(columns, axis=1), jnp.uint32)
        return (_hash32(words) % np.uint32(self.memory_size)).astype(jnp.int32)
