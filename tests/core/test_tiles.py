"""Tile coders: jitted `curio.core.tiles` against the NumPy reference, index for index."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from curio.core import tiles
from curio.reference import tiles as ref

SETTINGS = settings(max_examples=50, deadline=None)

# One jitted entry point per coder: tilers are pytrees, so each distinct configuration (static
# fields) compiles once and is reused across examples.
_call = jax.jit(lambda tiler, x: tiler(x))
_call_ints = jax.jit(lambda tiler, x, ints: tiler(x, ints))
_batch = jax.jit(lambda tiler, xs: jax.vmap(tiler)(xs))
_to_dense = jax.jit(tiles.to_dense, static_argnums=(1,))
_normalize = jax.jit(functools.partial(tiles.normalize, low=-2.0, high=3.0))
_trace = jax.jit(functools.partial(tiles.decaying_trace, decay=0.9))

# XLA flushes subnormal floats to zero (so −1e-43 · 8 floors to 0, not −1), NumPy does not: the
# exact comparisons draw normal floats only. The coders' docstrings note this.
float32s = functools.partial(
    st.floats, width=32, allow_nan=False, allow_infinity=False, allow_subnormal=False
)
float64s = functools.partial(
    st.floats, allow_nan=False, allow_infinity=False, allow_subnormal=False
)


def _cache_size_after_two_calls(f, first, second) -> int:
    """Call a fresh jitted `f` on two argument tuples of the same shapes; its cache size."""
    jitted = jax.jit(f)
    jax.block_until_ready(jitted(*first))
    jax.block_until_ready(jitted(*second))
    return jitted._cache_size()


# --------------------------------------------------------------------------------------------
# to_dense, normalize, decaying_trace.

NUM_FEATURES = 20


@SETTINGS
@given(st.lists(st.integers(0, NUM_FEATURES - 1), min_size=10, max_size=10))
def test_to_dense_matches_reference_and_sums_to_num_active(indices):
    dense = np.asarray(_to_dense(jnp.array(indices, jnp.int32), NUM_FEATURES))
    assert dense.dtype == np.float32
    assert dense.sum() == len(indices)
    np.testing.assert_array_equal(dense, ref.to_dense(indices, NUM_FEATURES))


def test_to_dense_counts_duplicates():
    dense = _to_dense(jnp.array([3, 3, 5, 3, 0, 19, 5, 1, 2, 4], jnp.int32), NUM_FEATURES)
    assert dense[3] == 3 and dense[5] == 2 and dense[0] == 1 and dense[19] == 1
    assert dense[6] == 0


def test_to_dense_vmaps():
    batch = np.random.default_rng(0).integers(0, NUM_FEATURES, (4, 10)).astype(np.int32)
    dense = jax.jit(jax.vmap(functools.partial(tiles.to_dense, num_features=NUM_FEATURES)))(batch)
    for row, indices in zip(np.asarray(dense), batch, strict=True):
        np.testing.assert_array_equal(row, ref.to_dense(indices, NUM_FEATURES))


@SETTINGS
@given(st.lists(float64s(-10.0, 10.0), min_size=5, max_size=5))
def test_normalize_matches_reference(values):
    expected = ref.normalize(values, -2.0, 3.0)
    got32 = _normalize(jnp.array(values, jnp.float32))
    np.testing.assert_allclose(got32, expected, rtol=1e-6, atol=1e-6)  # float32
    assert np.all((np.asarray(got32) >= 0) & (np.asarray(got32) <= 1))
    with jax.enable_x64(True):
        got64 = _normalize(jnp.array(values, jnp.float64))
        np.testing.assert_allclose(got64, expected, rtol=1e-14, atol=0)


@SETTINGS
@given(
    st.lists(float64s(-10.0, 10.0), min_size=5, max_size=5),
    st.lists(float64s(-10.0, 10.0), min_size=5, max_size=5),
)
def test_decaying_trace_matches_reference(trace, value):
    expected = ref.decaying_trace(trace, value, 0.9)
    got32 = _trace(jnp.array(trace, jnp.float32), jnp.array(value, jnp.float32))
    np.testing.assert_allclose(got32, expected, rtol=1e-5, atol=1e-5)  # float32
    with jax.enable_x64(True):
        got64 = _trace(jnp.array(trace, jnp.float64), jnp.array(value, jnp.float64))
        np.testing.assert_allclose(got64, expected, rtol=1e-14, atol=1e-14)


def test_decaying_trace_converges_to_a_constant_signal():
    trace = jnp.zeros(())
    for _ in range(200):
        trace = _trace(trace, jnp.ones(()))
    np.testing.assert_allclose(trace, 1.0, atol=1e-6)


# --------------------------------------------------------------------------------------------
# UniformTiler.

ROTATION = tiles.UniformTiler(0.0, 1.0, 16)  # the paper's rotation-GVF feature
OFFSET = tiles.UniformTiler(0.0, 1.0, 8, num_tilings=4)  # power-of-two width: float32 is exact
ODD = tiles.UniformTiler(-2.5, 3.7, 10, num_tilings=3)  # exact under x64 only


def test_uniform_known_answers():
    assert ROTATION.num_features == 16 and ROTATION.num_active == 1
    for value, tile in [(0.5, 8), (1.0, 15), (-3.0, 0), (2.0, 15), (0.0624, 0), (0.0625, 1)]:
        assert _call(ROTATION, jnp.float32(value)).tolist() == [tile]
    two = tiles.UniformTiler(0.0, 1.0, 2, num_tilings=2)  # tiling 1 starts at −1/4
    assert two.num_features == 6
    assert _call(two, jnp.float32(0.2)).tolist() == [0, 3]
    assert _call(two, jnp.float32(0.3)).tolist() == [0, 4]
    assert _call(two, jnp.float32(1.0)).tolist() == [2, 5]


@SETTINGS
@given(float32s(-0.5, 1.5))
@example(0.0)
@example(1.0)
@example(0.0625)
def test_uniform_matches_reference_float32(value):
    for tiler in (ROTATION, OFFSET):
        got = np.asarray(_call(tiler, jnp.float32(value)))
        expected = ref.uniform_tiles(
            value, tiler.low, tiler.high, tiler.num_tiles, tiler.num_tilings
        )
        assert got.dtype == np.int32 and got.shape == (tiler.num_active,)
        np.testing.assert_array_equal(got, expected)
        assert np.all((got >= 0) & (got < tiler.num_features))


@SETTINGS
@given(float64s(-5.0, 6.0))
@example(-2.5)
@example(3.7)
def test_uniform_matches_reference_float64(value):
    with jax.enable_x64(True):
        got = np.asarray(_call(ODD, jnp.float64(value)))
    expected = ref.uniform_tiles(value, ODD.low, ODD.high, ODD.num_tiles, ODD.num_tilings)
    np.testing.assert_array_equal(got, expected)
    # One tile per tiling, in that tiling's block.
    np.testing.assert_array_equal(got // (ODD.num_tiles + 1), np.arange(ODD.num_tilings))


@SETTINGS
@given(st.lists(float32s(-0.5, 1.5), min_size=8, max_size=8))
def test_uniform_vmap_equals_loop(values):
    got = np.asarray(_batch(OFFSET, jnp.array(values, jnp.float32)))
    for row, value in zip(got, values, strict=True):
        np.testing.assert_array_equal(row, ref.uniform_tiles(value, 0.0, 1.0, 8, 4))


def test_uniform_compiles_once():
    assert jax.tree.leaves(ROTATION) == []
    size = _cache_size_after_two_calls(
        lambda tiler, x: tiler(x), (OFFSET, jnp.float32(0.3)), (OFFSET, jnp.float32(0.9))
    )
    assert size == 1


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(low=0.0, high=1.0, num_tiles=0), "num_tiles"),
        (dict(low=0.0, high=1.0, num_tiles=4, num_tilings=0), "num_tilings"),
        (dict(low=1.0, high=1.0, num_tiles=4), "low"),
        (dict(low=0.0, high=1.0, num_tiles=2.5), "num_tiles"),
    ],
)
def test_uniform_rejects_bad_config(kwargs, name):
    with pytest.raises(ValueError, match=name):
        tiles.UniformTiler(**kwargs)


def test_uniform_rejects_non_scalar():
    with pytest.raises(ValueError, match="value"):
        ROTATION(jnp.zeros(2))


# --------------------------------------------------------------------------------------------
# PixelTiler.

DEFAULT = tiles.PixelTiler.create(jax.random.key(0))
SMALL = tiles.PixelTiler.create(
    jax.random.key(1), height=6, width=7, num_pixels=42, num_tiles=4, tile_width=64
)
GREY = tiles.PixelTiler.create(jax.random.key(2), height=6, width=7, num_channels=1, num_pixels=9)


def _random_image(seed: int, shape) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


def _pixel_reference(tiler, image) -> np.ndarray:
    return ref.pixel_tiles(
        image, tiler.rows, tiler.cols, tiler.channels, tiler.num_tiles, tiler.tile_width
    )


def _check_blocks(tiler, indices) -> None:
    """Every index in range, and exactly one active tile in each pixel's block."""
    indices = np.asarray(indices)
    assert indices.dtype == np.int32 and indices.shape == (tiler.num_active,)
    assert np.all((indices >= 0) & (indices < tiler.num_features))
    np.testing.assert_array_equal(indices // tiler.num_tiles, np.arange(tiler.num_pixels))


def test_pixel_sizes_follow_the_arithmetic():
    assert (DEFAULT.num_pixels, DEFAULT.num_active, DEFAULT.num_features) == (100, 100, 1600)
    assert len(jax.tree.leaves(DEFAULT)) == 3


def test_pixel_draw_distinct_deterministic_and_key_dependent():
    positions = np.asarray(DEFAULT.rows) * 160 + np.asarray(DEFAULT.cols)
    assert len(np.unique(positions)) == 100
    assert np.all((np.asarray(DEFAULT.rows) < 120) & (np.asarray(DEFAULT.cols) < 160))
    # Without replacement: asking for every pixel gives each one once.
    positions = np.asarray(SMALL.rows) * 7 + np.asarray(SMALL.cols)
    np.testing.assert_array_equal(np.sort(positions), np.arange(42))
    # All four channels occur, and nothing else.
    assert set(np.asarray(DEFAULT.channels).tolist()) == {0, 1, 2, 3}
    assert set(np.asarray(GREY.channels).tolist()) == {0}
    again = tiles.PixelTiler.create(jax.random.key(0))
    for a, b in zip(jax.tree.leaves(DEFAULT), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(a, b)
    other = tiles.PixelTiler.create(jax.random.key(1))
    assert not np.array_equal(other.rows * 160 + other.cols, DEFAULT.rows * 160 + DEFAULT.cols)


@SETTINGS
@given(st.integers(0, 2**32 - 1))
def test_pixel_matches_reference(seed):
    for tiler in (DEFAULT, SMALL):
        image = _random_image(seed, (tiler.height, tiler.width, 3))
        got = _call(tiler, jnp.asarray(image))
        _check_blocks(tiler, got)
        np.testing.assert_array_equal(got, _pixel_reference(tiler, image))


def test_pixel_extreme_images_and_luminance():
    for level, tile in [(0, 0), (255, 15), (16, 1), (15, 0)]:
        image = np.full((120, 160, 3), level, np.uint8)
        got = np.asarray(_call(DEFAULT, jnp.asarray(image)))
        np.testing.assert_array_equal(got % 16, tile)  # grey: luminance equals each channel
    assert ref.luminance(255, 255, 255) == 255 and ref.luminance(255, 0, 0) == 76


@SETTINGS
@given(st.integers(0, 2**32 - 1))
def test_pixel_greyscale_both_shapes(seed):
    image = _random_image(seed, (6, 7))
    expected = _pixel_reference(GREY, image)
    flat = _call(GREY, jnp.asarray(image))
    _check_blocks(GREY, flat)
    np.testing.assert_array_equal(flat, expected)
    np.testing.assert_array_equal(_call(GREY, jnp.asarray(image[:, :, None])), expected)


def test_pixel_vmap_equals_loop():
    images = _random_image(3, (5, 6, 7, 3))
    got = np.asarray(_batch(SMALL, jnp.asarray(images)))
    for row, image in zip(got, images, strict=True):
        np.testing.assert_array_equal(row, _pixel_reference(SMALL, image))


def test_pixel_compiles_once_for_new_images_and_new_draws():
    other = tiles.PixelTiler.create(
        jax.random.key(9), height=6, width=7, num_pixels=42, num_tiles=4, tile_width=64
    )
    size = _cache_size_after_two_calls(
        lambda tiler, image: tiler(image),
        (SMALL, jnp.asarray(_random_image(0, (6, 7, 3)))),
        (other, jnp.asarray(_random_image(1, (6, 7, 3)))),
    )
    assert size == 1


def test_pixel_rejects_bad_inputs():
    with pytest.raises(ValueError, match=r"image.*\(120, 160, 3\)"):
        DEFAULT(jnp.zeros((160, 120, 3), jnp.uint8))
    with pytest.raises(ValueError, match="image"):
        DEFAULT(jnp.zeros((120, 160), jnp.uint8))
    with pytest.raises(ValueError, match="image"):
        DEFAULT(jnp.zeros((120, 160, 3), jnp.float32))
    with pytest.raises(ValueError, match=r"image.*\(6, 7, 1\)"):
        GREY(jnp.zeros((6, 7, 3), jnp.uint8))
    with pytest.raises(ValueError, match="num_pixels"):
        tiles.PixelTiler.create(jax.random.key(0), height=4, width=4, num_pixels=17)
    with pytest.raises(ValueError, match="num_channels"):
        tiles.PixelTiler.create(jax.random.key(0), num_channels=2)
    with pytest.raises(ValueError, match="tile_width"):
        tiles.PixelTiler.create(jax.random.key(0), tile_width=0)


# --------------------------------------------------------------------------------------------
# HashedTiler.

HASHED = tiles.HashedTiler(num_tilings=8, memory_size=4096, num_inputs=2)
HASHED_ODD = tiles.HashedTiler(num_tilings=5, memory_size=1000, num_inputs=3)  # exact under x64


def test_reference_hash_known_answers():
    # FNV-1a test vectors (Fowler, Noll & Vo) and murmur3_32("", seed) = fmix32(seed).
    assert ref.fnv1a_32(b"") == 0x811C9DC5
    assert ref.fnv1a_32(b"a") == 0xE40C292C
    assert ref.fnv1a_32(b"foobar") == 0xBF9CF968
    assert ref.fmix32(0) == 0
    assert ref.fmix32(1) == 0x514E28B7
    assert ref.fmix32(0xFFFFFFFF) == 0x81F16F39


@SETTINGS
@given(st.lists(st.integers(-(2**31), 2**31 - 1), min_size=3, max_size=3))
def test_core_hash_matches_reference(words):
    bits = jax.lax.bitcast_convert_type(jnp.array(words, jnp.int32), jnp.uint32)
    got = int(jax.jit(tiles._hash32)(bits[None, :])[0])
    assert got == ref.hash_words(words)


@SETTINGS
@given(st.lists(float32s(-20.0, 20.0), min_size=2, max_size=2), st.integers(-5, 5))
def test_hashed_matches_reference_float32(values, action):
    # num_tilings = 8 is a power of two, so values · 8 is exact in float32.
    got = np.asarray(_call(HASHED, jnp.array(values, jnp.float32)))
    assert got.dtype == np.int32 and got.shape == (8,)
    assert np.all((got >= 0) & (got < 4096))
    np.testing.assert_array_equal(got, ref.hashed_tiles(values, 8, 4096))
    got = _call_ints(HASHED, jnp.array(values, jnp.float32), jnp.array([action], jnp.int32))
    np.testing.assert_array_equal(got, ref.hashed_tiles(values, 8, 4096, ints=[action]))


@SETTINGS
@given(st.lists(float64s(-50.0, 50.0), min_size=3, max_size=3))
def test_hashed_matches_reference_float64(values):
    with jax.enable_x64(True):
        got = np.asarray(_call(HASHED_ODD, jnp.array(values, jnp.float64)))
    assert np.all((got >= 0) & (got < 1000))
    np.testing.assert_array_equal(got, ref.hashed_tiles(values, 5, 1000))


@SETTINGS
@given(st.lists(st.lists(float32s(-20.0, 20.0), min_size=2, max_size=2), min_size=6, max_size=6))
def test_hashed_vmap_equals_loop(batch):
    got = np.asarray(_batch(HASHED, jnp.array(batch, jnp.float32)))
    for row, values in zip(got, batch, strict=True):
        np.testing.assert_array_equal(row, ref.hashed_tiles(values, 8, 4096))


@SETTINGS
@given(
    st.lists(float32s(-20.0, 20.0), min_size=2, max_size=2),
    st.integers(0, 1),
    st.integers(0, 7),
    float32s(1.0, 5.0),
)
def test_hashed_generalises_to_near_and_not_far(values, dim, k, far):
    """Moving k/T tile widths along one input changes exactly k tilings' tiles (k < T)."""
    x = np.array(values, np.float32)
    near = x.copy()
    near[dim] = np.float32(np.floor(x[dim] * 8) + k) / np.float32(8)  # k steps of 1/T from ⌊x⌋
    base = x.copy()
    base[dim] = np.float32(np.floor(x[dim] * 8)) / np.float32(8)
    a, b = (np.asarray(_call(HASHED, jnp.asarray(v))) for v in (base, near))
    # Unchanged coordinates give the same index; changed ones coincide only by a hash collision.
    assert np.sum(a == b) >= 8 - k
    assert np.sum(a == b) <= 8 - k + 2
    distant = x.copy()
    distant[dim] = x[dim] + far  # at least one tile width: every tiling moves
    c = np.asarray(_call(HASHED, jnp.asarray(distant)))
    assert len(set(a.tolist()) & set(c.tolist())) <= 2


def test_hashed_ints_change_the_hash():
    x = jnp.array([0.3, -1.2], jnp.float32)
    a = np.asarray(_call_ints(HASHED, x, jnp.array([0], jnp.int32)))
    b = np.asarray(_call_ints(HASHED, x, jnp.array([1], jnp.int32)))
    plain = np.asarray(_call(HASHED, x))
    assert np.sum(a == b) <= 2 and np.sum(a == plain) <= 2


def test_hashed_compiles_once():
    size = _cache_size_after_two_calls(
        lambda tiler, x: tiler(x),
        (HASHED, jnp.array([0.1, 0.2], jnp.float32)),
        (HASHED, jnp.array([-7.5, 3.0], jnp.float32)),
    )
    assert size == 1


def test_hashed_rejects_bad_inputs():
    with pytest.raises(ValueError, match="values"):
        HASHED(jnp.zeros(3))
    with pytest.raises(ValueError, match="ints"):
        HASHED(jnp.zeros(2), jnp.zeros((1, 1), jnp.int32))
    with pytest.raises(ValueError, match="ints"):
        HASHED(jnp.zeros(2), jnp.zeros(1, jnp.float32))
    with pytest.raises(ValueError, match="memory_size"):
        tiles.HashedTiler(num_tilings=8, memory_size=0, num_inputs=2)
    with pytest.raises(ValueError, match="memory_size"):
        tiles.HashedTiler(num_tilings=8, memory_size=2**32, num_inputs=2)
    with pytest.raises(ValueError, match="num_tilings"):
        tiles.HashedTiler(num_tilings=0, memory_size=16, num_inputs=2)


# --------------------------------------------------------------------------------------------
# Argument checks of the helpers.


def test_helpers_reject_bad_inputs():
    with pytest.raises(ValueError, match="indices"):
        tiles.to_dense(jnp.array([0, 20], jnp.int32), NUM_FEATURES)
    with pytest.raises(ValueError, match="indices"):
        tiles.to_dense(jnp.array([-1], jnp.int32), NUM_FEATURES)
    with pytest.raises(ValueError, match="indices"):
        tiles.to_dense(jnp.zeros((2, 2), jnp.int32), NUM_FEATURES)
    with pytest.raises(ValueError, match="indices"):
        tiles.to_dense(jnp.zeros(2, jnp.float32), NUM_FEATURES)
    with pytest.raises(ValueError, match="num_features"):
        tiles.to_dense(jnp.zeros(2, jnp.int32), 0)
    with pytest.raises(ValueError, match="low"):
        tiles.normalize(0.5, low=1.0, high=0.0)
    with pytest.raises(ValueError, match="decay"):
        tiles.decaying_trace(jnp.zeros(3), jnp.zeros(3), decay=1.5)
    with pytest.raises(ValueError, match="value"):
        tiles.decaying_trace(jnp.zeros(3), jnp.zeros(2), decay=0.5)
