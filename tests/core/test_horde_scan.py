"""The replay engines against a lax.scan of Horde.update on the same known stream:
horde_scan.scan (JAX) and horde_compiled.run (the compiled loop, where Numba is installed)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.core import horde_compiled, horde_scan
from tests.core.test_horde import HORDE, T, _diverge, make_stream
from tests.helpers import typed, x64

NEEDS_NUMBA = pytest.mark.skipif(not horde_compiled.available(), reason="needs numba")
ENGINES = pytest.mark.parametrize("engine", ["scan", pytest.param("compiled", marks=NEEDS_NUMBA)])


def rows(stream):
    """make_stream's transitions as the T + 1 rows that horde_scan takes."""
    return dict(
        x={g: np.concatenate([v, stream["x_next"][g][-1:]]) for g, v in stream["x"].items()},
        signals=np.concatenate([stream["signals"], stream["signals_next"][-1:]]),
        action=stream["action"],
        mu=stream["mu"],
    )


@jax.jit
def by_update(state, stream):
    def step(s, inputs):
        s, info = HORDE.update(s, **inputs)
        return s, info.delta

    return jax.lax.scan(step, state, stream)


@jax.jit
def by_scan(state, stream, pi):
    return horde_scan.scan(HORDE, state, stream, pi)


def both(stream, dtype, state=None, unroll=4, engine="scan"):
    stream = typed(stream, dtype)
    state = HORDE.init(dtype) if state is None else state
    want = jax.device_get(by_update(state, stream))
    flat = rows(stream)
    if engine == "compiled":
        got = horde_compiled.run(HORDE, state, flat, stream["pi"])
    elif unroll == 4:  # the default, compiled once for every example
        got = by_scan(state, flat, stream["pi"])
    else:
        got = horde_scan.scan(HORDE, state, flat, stream["pi"], unroll=unroll)
    got = jax.device_get(got)
    return got, want


def assert_same(got, want, rtol):
    (g_state, g_delta), (w_state, w_delta) = got, want
    np.testing.assert_array_equal(np.isnan(g_delta), np.isnan(w_delta))
    scale = 1 + np.nanmax(np.abs(np.where(np.isfinite(w_delta), w_delta, 0)))
    np.testing.assert_allclose(g_delta, w_delta, rtol=rtol, atol=rtol * scale)
    for a, b in zip(jax.tree.leaves(g_state), jax.tree.leaves(w_state), strict=True):
        if np.asarray(b).dtype.kind == "f":
            finite = np.abs(np.where(np.isfinite(b), b, 0))
            atol = rtol * (1 + (finite.max() if finite.size else 0))
            np.testing.assert_allclose(a, b, rtol=rtol, atol=atol)
        else:
            np.testing.assert_array_equal(a, b)


@ENGINES
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), stochastic=st.booleans(), bad=st.booleans())
def test_equals_horde_update_float64(engine, seed, stochastic, bad):
    # per-step target policies, repeated indices, bumps (γ = 0), ρ = 0 steps that cut traces, and
    # with `bad` a non-finite reading and a μ of 0 that must be skipped
    stream = make_stream(seed, stochastic=stochastic, bad=bad)
    with x64():
        assert_same(*both(stream, jnp.float64, engine=engine), 1e-10)


@ENGINES
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), bad=st.booleans())
def test_equals_horde_update_float32(engine, seed, bad):
    assert_same(*both(make_stream(seed, bad=bad), jnp.float32, engine=engine), 1e-4)


@pytest.mark.parametrize("unroll", [1, 2, 4, 5])
def test_any_unroll_gives_the_same_steps(unroll):
    # T = 6 transitions: unrolls that do not divide it leave a remainder
    with x64():
        assert_same(*both(make_stream(3), jnp.float64, unroll=unroll), 1e-10)


@ENGINES
def test_a_nan_mu_is_skipped_and_cuts_the_traces(engine):
    stream = make_stream(4)
    stream["mu"] = stream["mu"].copy()
    stream["mu"][2] = np.nan  # the log marks a transition not to learn from with a NaN μ
    with x64():
        got, want = both(stream, jnp.float64, engine=engine)
    assert_same(got, want, 1e-10)
    with x64():
        (learned, _), _ = both(make_stream(4), jnp.float64, engine=engine)
    # the skip changed what was learned (δ itself does not depend on μ, so it is still reported)
    assert np.all(np.isfinite(got[1][2]))
    assert not np.allclose(got[0].groups[0].learner.w, learned.groups[0].learner.w)


@ENGINES
def test_a_diverged_learner_stays_diverged_and_untouched(engine):
    stream = make_stream(12)
    state = _diverge(HORDE.init(), HORDE.names.index("rot"))
    got, want = both(stream, jnp.float32, state=state, engine=engine)
    assert_same(got, want, 1e-4)
    flags = np.concatenate([gs.diverged for gs in got[0].groups])
    assert flags.sum() == 1  # only "rot", and every other learner learned on


@ENGINES
def test_a_learner_that_overflows_is_flagged_on_its_next_step(engine):
    stream = make_stream(13)
    state = HORDE.init()
    group = state.groups[0]
    w = group.learner.w.at[0, 5].set(jnp.inf)  # as if the step before had overflowed
    state = state._replace(
        groups=(group._replace(learner=group.learner._replace(w=w)), *state.groups[1:])
    )
    got, want = both(stream, jnp.float32, state=state, engine=engine)
    assert_same(got, want, 1e-4)
    assert bool(got[0].groups[0].diverged[0])


@NEEDS_NUMBA
def test_the_compiled_loop_leaves_the_callers_state_as_it_was():
    state = jax.device_get(HORDE.init())
    before = [np.array(leaf) for leaf in jax.tree.leaves(state)]
    both(make_stream(5), np.float32, state=state, engine="compiled")
    for a, b in zip(before, jax.tree.leaves(state), strict=True):
        np.testing.assert_array_equal(a, b)


def test_bad_streams_name_what_is_wrong():
    flat = jax.tree.map(jnp.asarray, rows(make_stream(0)))
    state, pi = HORDE.init(), jnp.ones((3, 5)) / 5
    short = dict(flat, mu=flat["mu"][:-1])
    with pytest.raises(ValueError, match=r"stream\['mu'\]"):
        horde_scan.scan(HORDE, state, short, pi)
    rowless = dict(flat, x={g: v[:-1] for g, v in flat["x"].items()})
    with pytest.raises(ValueError, match="one row more than"):
        horde_scan.scan(HORDE, state, rowless, pi)
    with pytest.raises(ValueError, match="pi: expected shape"):
        horde_scan.scan(HORDE, state, flat, jnp.ones((2, 5)))
    with pytest.raises(ValueError, match="action"):
        horde_scan.scan(HORDE, state, dict(flat, action=flat["action"][:0]), pi)
    assert T == flat["action"].shape[0]


def test_vmap_over_streams_equals_a_loop():
    # one stream per seed, replayed side by side
    streams = [rows(make_stream(seed)) for seed in (20, 21)]
    pis = np.stack([make_stream(seed)["pi"] for seed in (20, 21)])
    stacked = jax.tree.map(lambda *v: jnp.asarray(np.stack(v), jnp.float32), *streams)
    stacked["x"] = {g: jnp.asarray(np.stack([s["x"][g] for s in streams])) for g in streams[0]["x"]}
    stacked["action"] = jnp.asarray(np.stack([s["action"] for s in streams]))
    state = HORDE.init()
    run = jax.vmap(lambda st, pi: horde_scan.scan(HORDE, state, st, pi))
    _, deltas = jax.jit(run)(stacked, jnp.asarray(pis, jnp.float32))
    for k, stream in enumerate(streams):
        flat = jax.tree.map(jnp.asarray, stream)
        _, alone = by_scan(state, flat, jnp.asarray(pis[k], jnp.float32))
        np.testing.assert_allclose(deltas[k], alone, rtol=1e-6, atol=1e-4)
