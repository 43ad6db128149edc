"""Surprise Z (Eq. 1 of the seed) against the reference, and its behaviour on known signals."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.core import surprise
from curio.reference.surprise import surprise_init, surprise_update
from tests.helpers import assert_compiles_once, x64

M, T = 4, 30


@jax.jit
def scan_z(deltas, decay, eps):
    def step(s, d):
        s, z = surprise.update(s, d, decay=decay, eps=eps)
        return s, (s, z)

    return jax.lax.scan(step, surprise.init((M,), deltas.dtype), deltas)[1]


@settings(max_examples=50, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    decay=st.one_of(st.just(0.01), st.just(1.0), st.floats(1e-4, 1.0, allow_subnormal=False)),
    # XLA on the CPU flushes subnormal floats to zero, so they are left out
    eps=st.one_of(st.just(1e-8), st.floats(0.0, 1.0, allow_subnormal=False)),
    scale=st.sampled_from([1e-3, 1.0, 1e3]),
)
def test_matches_reference_float64(seed, decay, eps, scale):
    deltas = np.random.default_rng(seed).normal(size=(T, M)) * scale
    with x64():
        states, zs = scan_z(jnp.asarray(deltas), jnp.float64(decay), jnp.float64(eps))
    # the reference's every step, then one comparison of the whole [T, M] streams (each element
    # within the same tolerances as one by one, in a fraction of the time)
    ref = np.zeros((3, T, M))  # z, mean, var
    for i in range(M):
        s = surprise_init()
        for t in range(T):
            s, ref[0, t, i] = surprise_update(s, deltas[t, i], decay=decay, eps=eps)
            ref[1, t, i], ref[2, t, i] = s["mean"], s["var"]
    both = ~((eps == 0) & (ref[2] == 0))  # where both are 0/0 nothing is compared
    # float64 rounding, relative to the size of the errors (the mean may cancel to ~0)
    np.testing.assert_allclose(np.asarray(zs)[both], ref[0][both], rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(
        np.asarray(states.mean)[both], ref[1][both], rtol=1e-12, atol=1e-13 * scale
    )
    np.testing.assert_allclose(
        np.asarray(states.var)[both], ref[2][both], rtol=1e-10, atol=1e-13 * scale**2
    )


def test_matches_reference_float32():
    deltas = np.random.default_rng(0).normal(size=(T, M))
    _, zs = scan_z(jnp.asarray(deltas, jnp.float32), 0.01, 1e-8)
    ref = [surprise_init() for _ in range(M)]
    for t in range(T):
        for i in range(M):
            ref[i], z = surprise_update(ref[i], deltas[t, i])
            np.testing.assert_allclose(zs[t, i], z, rtol=1e-4)


def test_first_step_value():
    # mean = κδ, var = (1−κ)κδ², so Z = √(κ/(1−κ)) sign δ whatever δ is
    _, z = surprise.update(surprise.init(3), jnp.array([5.0, -0.2, 1e3]), decay=0.01, eps=0.0)
    np.testing.assert_allclose(z, np.array([1, -1, 1]) * math.sqrt(0.01 / 0.99), rtol=1e-5)


def test_unsigned_is_the_absolute_value():
    d = jnp.array([-2.0, 0.5, -0.1])
    s0 = surprise.init(3)
    s1, z = surprise.update(s0, d)
    s2, u = surprise.update(s0, d, unsigned=True)
    np.testing.assert_allclose(u, jnp.abs(z))
    assert all(np.array_equal(a, b) for a, b in zip(s1, s2, strict=True))


def test_noise_is_unsurprising_and_a_shift_is():
    key = jax.random.key(0)
    noise = jax.random.normal(key, (6000,))
    shifted = noise.at[5000:].add(3.0)

    def final_z(deltas):
        def step(s, d):
            return surprise.update(s, d)

        _, z = jax.lax.scan(step, surprise.init(()), deltas)
        return z

    z_noise, z_shift = final_z(noise), final_z(shifted)
    assert float(jnp.max(jnp.abs(z_noise[1000:]))) < 0.6  # the mean of ~100 N(0,1) draws
    assert float(z_shift[5100]) > 1.0  # a persistent shift of 3 sd stands out


def test_vmap_equals_loop_and_compiles_once():
    d = jnp.asarray(np.random.default_rng(1).normal(size=(5, 3)), jnp.float32)
    f = jax.jit(jax.vmap(lambda s, d: surprise.update(s, d)))
    s, z = f(surprise.init((5,)), d[:, 0])
    for i in range(5):
        _, zi = surprise.update(surprise.init(()), d[i, 0])
        np.testing.assert_allclose(z[i], zi, rtol=1e-6)
    assert_compiles_once(f, ((s, d[:, 1]), {}), ((s, d[:, 2]), {}))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(decay=0.0), r"decay must be in \(0.0, 1.0\]"),
        (dict(decay=1.5), r"decay must be in \(0.0, 1.0\]"),
        (dict(eps=-1.0), r"eps must be >= 0.0"),
    ],
)
def test_bad_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        surprise.update(surprise.init(2), jnp.zeros(2), **kwargs)


def test_bad_shapes():
    with pytest.raises(ValueError, match=r"delta: expected shape \(2,\)"):
        surprise.update(surprise.init(2), jnp.zeros(3))
    with pytest.raises(ValueError, match="shape must be"):
        surprise.init((2, -1))
