"""Off-policy TD(λ) against the NumPy reference, under jit and vmap."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

from curio.core import td
from curio.reference.gtd import td_init, td_update
from tests.core.test_gtd import GOOD, N, T, streams
from tests.helpers import assert_compiles_once, x64

KEYS = ("x", "x_next", "cumulant", "gamma", "gamma_next", "rho")


@jax.jit
def scan_td(init, xs, alpha, lam):
    def step(state, inputs):
        state, delta = td.update(state, alpha=alpha, lam=lam, **inputs)
        return state, (state, delta)

    return jax.lax.scan(step, init, xs)[1]


@settings(max_examples=40, deadline=None)
@given(streams())
def test_matches_reference_float64_under_jit(stream):
    with x64():
        xs = {k: jnp.asarray(stream[k]) for k in KEYS}
        states, deltas = scan_td(td.init(N, jnp.float64), xs, stream["alpha"], stream["lam"])
    ref = td_init(N)
    for t in range(T):
        step = {k: stream[k][t] for k in KEYS}
        ref, d = td_update(ref, alpha=stream["alpha"], lam=stream["lam"], **step)
        np.testing.assert_allclose(states.w[t], ref["w"], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(states.e[t], ref["e"], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(deltas[t], d, rtol=1e-12, atol=1e-12)


def test_vmap_equals_loop_and_compiles_once():
    rng = np.random.default_rng(3)
    m = 4
    state = td.TDState(*(jnp.asarray(rng.normal(size=(m, N)), jnp.float32) for _ in range(2)))
    x = jnp.asarray(rng.normal(size=(m, N)), jnp.float32)
    rho = jnp.asarray(rng.uniform(0, 2, m), jnp.float32)

    def one(s, x, rho):
        return td.update(
            s,
            x=x,
            x_next=x[::-1],
            cumulant=1.0,
            gamma=0.9,
            gamma_next=0.8,
            rho=rho,
            alpha=0.1,
            lam=0.7,
        )

    batched = jax.jit(jax.vmap(one))
    got, deltas = batched(state, x, rho)
    for i in range(m):
        s_i, d_i = jax.jit(one)(jax.tree.map(lambda v, i=i: v[i], state), x[i], rho[i])
        np.testing.assert_allclose(got.w[i], s_i.w, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(deltas[i], d_i, rtol=1e-6)
    assert_compiles_once(batched, ((state, x, rho), {}), ((got, -x, rho / 2), {}))


def test_bad_input():
    good = {k: v for k, v in GOOD.items() if k != "beta"}
    with pytest.raises(ValueError, match="lam must be in"):
        td.update(td.init(3), **dict(good, lam=-0.5))
    with pytest.raises(ValueError, match=r"x: expected shape \(3,\)"):
        td.update(td.init(3), **dict(good, x=np.ones(2)))
    with pytest.raises(TypeError):
        td.update(td.init(3), **GOOD)  # TD has no β
