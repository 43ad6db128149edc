"""RUPEE and the online MSPBE estimate against the reference, and on a learning problem."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.core import gtd, progress
from curio.reference.progress import progress_init, progress_update
from tests.helpers import assert_compiles_once, x64

N, T = 5, 12


@jax.jit
def scan_progress(deltas, es, hs, decay):
    def step(p, inputs):
        d, e, h = inputs
        p, info = progress.update(p, delta=d, e=e, h=h, decay=decay)
        return p, (p, info)

    return jax.lax.scan(step, progress.init(N, deltas.dtype), (deltas, es, hs))[1]


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), decay=st.one_of(st.just(0.001), st.floats(1e-4, 1.0)))
def test_matches_reference_float64(seed, decay):
    rng = np.random.default_rng(seed)
    deltas, es, hs = rng.normal(size=T), rng.normal(size=(T, N)), rng.normal(size=(T, N))
    with x64():
        states, info = scan_progress(*map(jnp.asarray, (deltas, es, hs)), jnp.float64(decay))
    ref = progress_init(N)
    for t in range(T):
        ref, rupee, mspbe = progress_update(ref, delta=deltas[t], e=es[t], h=hs[t], decay=decay)
        np.testing.assert_allclose(states.dex[t], ref["dex"], rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(info.mspbe[t], mspbe, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(info.rupee[t], rupee, rtol=1e-9, atol=1e-12)


def test_bias_correction_makes_the_first_average_exact():
    p, info = progress.update(progress.init(3), delta=2.0, e=jnp.array([1.0, 0, -1]), h=jnp.ones(3))
    np.testing.assert_allclose(p.dex, [2.0, 0, -2.0])
    np.testing.assert_allclose(info.mspbe, 0.0, atol=1e-7)
    np.testing.assert_allclose(info.rupee, np.sqrt(np.abs(info.mspbe)))


def test_rupee_falls_as_a_learner_converges():
    # on-policy TD(0)-like prediction of a constant cumulant 1 with γ = 0.5 on one feature
    def step(carry, _):
        s, p = carry
        x = jnp.ones(1)
        s, d = gtd.update(
            s,
            x=x,
            x_next=x,
            cumulant=1.0,
            gamma=0.5,
            gamma_next=0.5,
            rho=1.0,
            alpha=0.05,
            beta=0.05,
            lam=0.0,
        )
        p, info = progress.update(p, delta=d, e=s.e, h=s.h, decay=0.01)
        return (s, p), info.rupee

    _, rupee = jax.lax.scan(step, (gtd.init(1), progress.init(1)), None, length=2000)
    assert float(rupee[-1]) < 0.05 * float(jnp.max(rupee[:200]))


def test_bad_input():
    p = progress.init(3)
    with pytest.raises(ValueError, match=r"e: expected shape \(3,\)"):
        progress.update(p, delta=1.0, e=jnp.ones(2), h=jnp.ones(3))
    with pytest.raises(ValueError, match=r"delta: expected shape \(\)"):
        progress.update(p, delta=jnp.ones(3), e=jnp.ones(3), h=jnp.ones(3))
    with pytest.raises(ValueError, match=r"decay must be in \(0.0, 1.0\]"):
        progress.update(p, delta=1.0, e=jnp.ones(3), h=jnp.ones(3), decay=0.0)


def test_vmap_equals_loop_and_compiles_once():
    rng = np.random.default_rng(5)
    m = 4
    state = progress.init(N)
    state = jax.tree.map(lambda v: jnp.broadcast_to(v, (m, *v.shape)), state)
    deltas = jnp.asarray(rng.normal(size=m), jnp.float32)
    es = jnp.asarray(rng.normal(size=(m, N)), jnp.float32)
    hs = jnp.asarray(rng.normal(size=(m, N)), jnp.float32)
    f = jax.jit(jax.vmap(lambda p, d, e, h: progress.update(p, delta=d, e=e, h=h)))
    got, info = f(state, deltas, es, hs)
    for i in range(m):
        p_i, info_i = progress.update(progress.init(N), delta=deltas[i], e=es[i], h=hs[i])
        np.testing.assert_allclose(got.dex[i], p_i.dex, rtol=1e-6)
        np.testing.assert_allclose(info.rupee[i], info_i.rupee, rtol=1e-5)
    assert_compiles_once(f, ((state, deltas, es, hs), {}), ((got, -deltas, hs, es), {}))
