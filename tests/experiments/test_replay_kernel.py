"""replay_kernel's compiled loop against a lax.scan of Horde.update on the same stream."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.experiments import replay_kernel
from tests.core.test_horde import HORDE, _diverge, make_stream
from tests.core.test_horde_scan import assert_same, by_update, rows
from tests.helpers import x64

pytestmark = pytest.mark.skipif(not replay_kernel.available(), reason="needs numba")


def both(stream, dtype, state=None):
    stream = jax.tree.map(
        lambda v: np.asarray(v, np.int32 if v.dtype.kind == "i" else dtype), stream
    )
    state = HORDE.init(dtype) if state is None else state
    want = jax.device_get(by_update(state, jax.tree.map(jnp.asarray, stream)))
    got_state, got_delta = replay_kernel.run(HORDE, state, rows(stream), stream["pi"])
    return (jax.device_get(got_state), got_delta), want


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), stochastic=st.booleans(), bad=st.booleans())
def test_equals_horde_update_float64(seed, stochastic, bad):
    with x64():
        assert_same(*both(make_stream(seed, stochastic=stochastic, bad=bad), np.float64), 1e-10)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), bad=st.booleans())
def test_equals_horde_update_float32(seed, bad):
    assert_same(*both(make_stream(seed, bad=bad), np.float32), 1e-4)


def test_a_nan_mu_is_skipped_as_by_update():
    stream = make_stream(4)
    stream["mu"] = stream["mu"].copy()
    stream["mu"][2] = np.nan
    with x64():
        assert_same(*both(stream, np.float64), 1e-10)


def test_a_diverged_learner_stays_diverged_and_untouched():
    state = _diverge(HORDE.init(), HORDE.names.index("rot"))
    got, want = both(make_stream(12), np.float32, state=state)
    assert_same(got, want, 1e-4)
    assert np.concatenate([gs.diverged for gs in got[0].groups]).sum() == 1


def test_the_callers_state_is_left_as_it_was():
    stream = make_stream(5)
    state = jax.device_get(HORDE.init())
    before = [np.array(leaf) for leaf in jax.tree.leaves(state)]
    both(stream, np.float32, state=state)
    for a, b in zip(before, jax.tree.leaves(state), strict=True):
        np.testing.assert_array_equal(a, b)
