"""The horde's fast path against the NumPy reference, the plain Horde and vmap(gtd.update)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.core import horde
from curio.core.fast_horde import FastHorde
from curio.reference.horde import horde_init, horde_update
from tests.helpers import AllClose, assert_compiles_once, contract_steps, typed, x64

SIGNALS = ("current", "one", "bump")
POLICIES = ("rotate", "forward", "idle")
A = 5
# a big group (27 GVFs in windows of 4: 4 slices of 7, one padding GVF) and a small one
SPEC = horde.product_spec(
    signals=SIGNALS,
    policies=POLICIES,
    gammas=(0.0, 0.8, 0.95),
    features={"big": (12, 3), "small": (8, 2)},
    feature_group="big",
    terminal="bump",  # γ = 0 on a bump: episode boundaries
)
SPEC = horde.HordeSpec(
    signals=SIGNALS,
    policies=POLICIES,
    features=SPEC.features,
    questions=(
        *SPEC.questions,
        horde.Question("small", cumulant="current", policy="rotate", features="small", gamma=0.9),
        horde.Question(
            "small_lam0", cumulant="one", policy="forward", features="small", gamma=0.5, lam=0.0
        ),
    ),
    surprise_on_policy=True,
)
WINDOW = 4
FAST = FastHorde(SPEC, window=WINDOW)
PLAIN = horde.Horde(SPEC)
T = 25


def make_stream(seed: int, *, stochastic: bool, bad: bool = False):
    """Random transitions: repeated indices, bumps (γ = 0), deterministic targets (ρ = 0 cuts)."""
    rng = np.random.default_rng(seed)
    idx = {g: rng.integers(0, n, (T + 1, m)) for g, (n, m) in SPEC.features.items()}
    sig = np.stack(
        [rng.normal(-500, 100, T + 1), np.ones(T + 1), rng.random(T + 1) < 0.2], axis=1
    ).astype(np.float64)
    if stochastic:
        pi = rng.dirichlet(np.ones(A), size=(T, len(POLICIES)))
    else:
        pi = np.eye(A)[rng.integers(0, A, (T, len(POLICIES)))]
    mu = rng.uniform(0.05, 1.0, T)
    if bad:
        sig[rng.integers(1, T + 1), 0] = rng.choice([np.inf, np.nan])
        mu[rng.integers(0, T)] = 0.0
    return dict(
        x={g: v[:-1].astype(np.int32) for g, v in idx.items()},
        x_next={g: v[1:].astype(np.int32) for g, v in idx.items()},
        signals=sig[:-1],
        signals_next=sig[1:],
        pi=pi,
        action=rng.integers(0, A, T).astype(np.int32),
        mu=mu,
    )


@jax.jit
def scan_fast(state, stream):
    def step(s, inputs):
        s, info = FAST.update(s, **inputs)
        return s, (FAST.to_horde_state(s), info)

    return jax.lax.scan(step, state, stream)[1]


@jax.jit
def scan_plain(state, stream):
    def step(s, inputs):
        s, info = PLAIN.update(s, **inputs)
        return s, (s, info)

    return jax.lax.scan(step, state, stream)[1]


def _weights(states, t):
    """(w, h, e, ⟨δe⟩) of every GVF at step t, in question order, from a HordeState."""
    out = [None] * PLAIN.num_gvfs
    for g, gs in zip(PLAIN.groups, states.groups, strict=True):
        for row, q in enumerate(g.questions):
            out[q] = tuple(
                np.asarray(a[t, row])
                for a in (gs.learner.w, gs.learner.h, gs.learner.e, gs.progress.dex)
            )
    return out


def _scale(values) -> float:
    values = np.abs(np.asarray(values, dtype=np.float64))
    finite = values[np.isfinite(values)]
    return 1.0 + (finite.max() if finite.size else 0.0)


def assert_matches_reference(stream, dtype, rtol, atol):
    # fetched once: indexing device arrays step by step would dispatch thousands of slices
    states, infos = jax.device_get(scan_fast(FAST.init(dtype), typed(stream, dtype)))
    ref_states = horde_init(SPEC)
    close = AllClose()  # every step's comparisons, checked at once after the last
    for t in range(T):
        step = jax.tree.map(lambda v, t=t: v[t], stream)
        step["action"] = int(step["action"])
        ref_states, ref = horde_update(SPEC, ref_states, **step)
        for name in ("delta", "z", "rupee", "mspbe", "prediction", "rho"):
            close.add(
                getattr(infos, name)[t],
                ref[name],
                rtol=rtol,
                atol=atol * _scale(ref[name]),
                err_msg=f"{name} at step {t}",
            )
        np.testing.assert_array_equal(infos.skipped[t], ref["skipped"])
        np.testing.assert_array_equal(infos.diverged[t], ref["diverged"])
        close.add(infos.policy_z[t], ref["policy_z"], rtol=rtol, atol=atol, err_msg=f"π Z {t}")
        for q, (got, want) in enumerate(zip(_weights(states, t), ref_states, strict=True)):
            wanted = (want["gtd"]["w"], want["gtd"]["h"], want["gtd"]["e"], want["progress"]["dex"])
            for part, a, b in zip(("w", "h", "e", "dex"), got, wanted, strict=True):
                scale = 1 + np.max(np.abs(b))
                close.add(a, b, rtol=rtol, atol=atol * scale, err_msg=f"{part} of GVF {q} at {t}")
    close.check()


def test_streams_hold_episode_ends_and_cut_traces():
    """The random streams do what the property tests rely on: γ = 0 steps and ρ = 0 steps."""
    stream = make_stream(0, stochastic=False)
    assert np.any(stream["signals"][:, 2] != 0)  # bumps: γ = 0 for every GVF of the big group
    _, infos = scan_fast(FAST.init(), typed(stream, jnp.float32))
    rho = np.asarray(infos.rho)
    assert np.any(rho == 0) and np.any(rho > 0)  # traces are cut and rebuilt
    assert T > 3 * WINDOW  # every slice is materialised several times


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), stochastic=st.booleans(), bad=st.booleans())
def test_matches_reference_float64(seed, stochastic, bad):
    stream = make_stream(seed, stochastic=stochastic, bad=bad)
    with x64():
        assert_matches_reference(stream, jnp.float64, 1e-9, 1e-9)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), stochastic=st.booleans())
def test_matches_reference_float32(seed, stochastic):
    # float32 against float64: cumulants of size ~500 make w large, hence relative tolerances
    assert_matches_reference(make_stream(seed, stochastic=stochastic), jnp.float32, 5e-4, 5e-4)


def test_equals_the_plain_horde_in_float32():
    stream = typed(make_stream(5, stochastic=True), jnp.float32)
    plain_states, plain = scan_plain(PLAIN.init(), stream)
    fast_states, fast = scan_fast(FAST.init(), stream)
    for name in ("delta", "z", "rupee", "prediction", "rho", "policy_z"):
        a, b = np.asarray(getattr(fast, name)), np.asarray(getattr(plain, name))
        np.testing.assert_allclose(a, b, rtol=2e-4, atol=2e-4 * _scale(b), err_msg=name)
    np.testing.assert_array_equal(fast.skipped, plain.skipped)
    for a, b in zip(jax.tree.leaves(fast_states), jax.tree.leaves(plain_states), strict=True):
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        np.testing.assert_allclose(a, b, rtol=2e-4, atol=2e-4 * _scale(b))


def test_equals_vmapped_contract_on_dense_features():
    """The big group's δ and weights equal jax.vmap(gtd.update) on the dense features."""
    stream = make_stream(9, stochastic=False)
    with x64():
        states, infos = scan_fast(FAST.init(jnp.float64), typed(stream, jnp.float64))
        g = PLAIN.groups[0]
        params = PLAIN.init(jnp.float64).groups[0].params
        for t, (learner, delta) in enumerate(contract_steps(stream, g, params, jnp.float64)):
            np.testing.assert_allclose(infos.delta[t][np.asarray(g.questions)], delta, atol=1e-9)
            gs = states.groups[0]
            for got, want in zip(
                (gs.learner.w[t], gs.learner.h[t], gs.learner.e[t]), learner, strict=True
            ):
                np.testing.assert_allclose(got, want, atol=1e-9 * (1 + np.abs(want).max()))


def test_a_window_of_one_and_windows_longer_than_the_group():
    stream = typed(make_stream(3, stochastic=True), jnp.float32)
    _, want = scan_plain(PLAIN.init(), stream)
    for window in (1, 64):
        fast = FastHorde(SPEC, window=window)

        @jax.jit
        def run(state, fast=fast):
            return jax.lax.scan(lambda s, i: fast.update(s, **i), state, stream)[1]

        got = run(fast.init())
        np.testing.assert_allclose(got.delta, want.delta, rtol=2e-4, atol=2e-4 * _scale(want.delta))


@pytest.mark.parametrize("per_trip", [1, 3, 8])
@pytest.mark.parametrize("m", [1, 5, 16, 21])
def test_the_row_sums_loop_sums_every_active_row_once(monkeypatch, per_trip, m):
    """The loop that sums v0's active rows (long rows; k a trip, the last trip's rows past m
    counting 0) and the gather (short rows) give the rows' sums, a repeated index twice; one
    slice's sums from its own vectors are those of the same rows to the bit."""
    from curio.core import fast_horde

    rng = np.random.default_rng(m * 10 + per_trip)
    n, G, B = 30, 3, 5
    v0 = rng.normal(size=(n, G, 4, B)).astype(np.float32)
    idx = rng.integers(0, n, m).astype(np.int32)
    idx_next = rng.integers(0, n, m).astype(np.int32)
    idx[-1] = idx[0]  # a repeated index
    want = (
        v0[idx].sum(0).transpose(1, 0, 2),
        v0[idx_next, :, :2].sum(0).transpose(1, 0, 2),
        v0[idx_next].sum(0).transpose(1, 0, 2),
    )
    monkeypatch.setattr(fast_horde, "_ROWS_PER_TRIP", per_trip)
    for small_row in (0, 10**9):  # the loop, then the gather
        monkeypatch.setattr(fast_horde, "_SMALL_ROW", small_row)
        # not jitted: jax.jit would keep the trace of the first settings for the others
        parts = ((jnp.asarray(idx), 4), (jnp.asarray(idx_next), 2), (jnp.asarray(idx_next), 4))
        got = fast_horde._row_sums(jnp.asarray(v0), parts)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(np.asarray(g), w, rtol=1e-5, atol=1e-5)
        vectors = {k: jnp.asarray(v0[:, 1, k]) for k in range(4)}
        one = fast_horde._slice_sums(jnp.asarray(v0), vectors, jnp.asarray(idx_next))
        if small_row == 0:
            np.testing.assert_array_equal(np.asarray(one), np.asarray(got[2])[:, 1])
        else:
            np.testing.assert_allclose(np.asarray(one), want[2][:, 1], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("long_rows", [True, False])
def test_carried_sums_give_the_same_steps_as_summing_afresh(monkeypatch, long_rows):
    """`carry` (a stream's sums at xₜ₊₁ kept for the next step) changes no output, over a
    stream broken twice (xₜ not the last step's xₜ₊₁) and reset once, whether the loop or the
    gather sums the rows. To rounding: the suite's XLA settings round the two programs'
    reductions apart (by 1 ulp here); a slice's sums not redone after its restart are off by
    the whole window's updates."""
    from curio.core import fast_horde

    monkeypatch.setattr(fast_horde, "_SMALL_ROW", 0 if long_rows else 10**9)
    stream = make_stream(7, stochastic=True)
    rng = np.random.default_rng(7)
    for t in (5, 11):  # steps whose xₜ₊₁ is not the next step's xₜ
        for g, (n, m) in SPEC.features.items():
            stream["x_next"][g][t] = rng.integers(0, n, m)
    stream = typed(stream, jnp.float32)
    which = jnp.asarray(np.arange(FAST.num_gvfs) % 3 == 0)
    results = {}
    for carry in (True, False):
        fast = FastHorde(SPEC, window=WINDOW, carry=carry)
        update, state, infos = jax.jit(fast.update), fast.init(), []
        for t in range(T):
            if t == 17:
                state = fast.reset(state, which)
            state, info = update(state, **jax.tree.map(lambda v, t=t: v[t], stream))
            infos.append(info)
        assert bool(jnp.any(state.groups[0].next_sums != 0)) is carry  # it carried, or never
        results[carry] = jax.device_get((infos, fast.to_horde_state(state)))
    close = AllClose()
    for got, want in zip(*(jax.tree.leaves(results[c]) for c in (True, False)), strict=True):
        if np.issubdtype(want.dtype, np.floating):
            close.add(got, want, rtol=1e-5, atol=1e-5 * _scale(want))
        else:
            np.testing.assert_array_equal(got, want)
    close.check()


def test_second_call_compiles_nothing():
    step = jax.tree.map(lambda v: v[0], typed(make_stream(1, stochastic=True), jnp.float32))
    later = jax.tree.map(lambda v: v[1], typed(make_stream(2, stochastic=True), jnp.float32))
    state = FAST.init()
    assert_compiles_once(jax.jit(FAST.update), ((state,), step), ((state,), later))


def test_donated_state_is_updated_in_place():
    """With its state donated, a jitted step copies none of the big arrays (XLA CPU copy
    insertion with region analysis, which `import curio` turns on)."""
    big = FastHorde(
        horde.product_spec(
            signals=("one",),
            policies=("p",),
            gammas=tuple(np.linspace(0, 0.9, 64)),
            features={"x": (512, 8)},
        ),
        window=8,
    )
    state = big.init()
    args = dict(
        x={"x": jnp.arange(8, dtype=jnp.int32)},
        x_next={"x": jnp.arange(8, dtype=jnp.int32) + 8},
        signals=jnp.ones(1),
        signals_next=jnp.ones(1),
        pi=jnp.ones((1, 1)),
        action=jnp.int32(0),
        mu=jnp.float32(1.0),
    )
    hlo = jax.jit(lambda s: big.update(s, **args), donate_argnums=0).lower(state).compile()
    shape = "f32[512,8,4,8]"
    copies = [line for line in hlo.as_text().splitlines() if "copy(" in line and shape in line]
    assert not copies, copies


def test_reset_clears_only_the_chosen_gvfs():
    stream = typed(make_stream(4, stochastic=True), jnp.float32)
    state = jax.lax.scan(lambda s, i: FAST.update(s, **i), FAST.init(), stream)[0]
    which = np.zeros(FAST.num_gvfs, bool)
    which[[0, 13, FAST.num_gvfs - 1]] = True
    before = FAST.to_horde_state(state)
    after = FAST.to_horde_state(FAST.reset(state, jnp.asarray(which)))
    fresh = PLAIN.init()
    for name, k in (("w", 0), ("h", 1), ("e", 2), ("dex", 3)):
        got, was = _weights_now(after), _weights_now(before)
        for q in range(FAST.num_gvfs):
            want = _weights_now(fresh)[q][k] if which[q] else was[q][k]
            np.testing.assert_array_equal(got[q][k], want, err_msg=f"{name} of GVF {q}")


def _weights_now(state):
    return _weights(jax.tree.map(lambda a: a[None], state), 0)


def test_overflow_is_flagged_and_frozen_within_a_window():
    stream = typed(make_stream(6, stochastic=True), jnp.float32)
    state = FAST.init()
    gs = state.groups[0]
    state = state._replace(groups=(gs._replace(v0=gs.v0.at[3, 0, 0, 0].set(jnp.inf)), gs))
    state = state._replace(groups=(state.groups[0], FAST.init().groups[1]))
    _, infos = jax.lax.scan(lambda s, i: FAST.update(s, **i), state, stream)
    first = FAST.groups[0].questions[0]
    flagged = np.asarray(infos.diverged[:, first])
    assert flagged[WINDOW + 1 :].all()  # caught when its slice is next materialised, for good
    assert np.isnan(infos.z[-1, first]) and np.isfinite(infos.policy_z[-1, 0])
    assert int(np.sum(infos.diverged[-1])) == 1


def test_default_window_follows_the_feature_count_and_the_group_size():
    from curio.core.fast_horde import default_window

    assert default_window(1600) == 32 and default_window(6065) == 64
    assert default_window(1600, 1999) == 32 and default_window(1600, 2000) == 48
    assert default_window(2048, 10**5) == 48 and default_window(2049, 10**5) == 64
    many = horde.product_spec(
        signals=("a",),
        policies=("p",),
        gammas=tuple(np.linspace(0, 0.9, 2000)),
        features={"x": (1600, 4)},
    )
    assert FastHorde(many)._layouts[0].slices == 48
    wide = horde.product_spec(
        signals=("a",),
        policies=("p",),
        gammas=tuple(np.linspace(0, 0.9, 70)),
        features={"x": (3000, 4)},
    )
    assert FastHorde(wide)._layouts[0].slices == 64
    assert FastHorde(SPEC)._layouts[0].slices == 27  # a group smaller than its window


def test_bad_arguments():
    with pytest.raises(ValueError, match="window"):
        FastHorde(SPEC, window=0)
    with pytest.raises(ValueError, match="shards"):
        FastHorde(SPEC, shards=0)
    with pytest.raises(ValueError, match="carry"):
        FastHorde(SPEC, carry=1)
    step = jax.tree.map(lambda v: v[0], typed(make_stream(1, stochastic=True), jnp.float32))
    with pytest.raises(ValueError, match="mu"):
        FAST.update(FAST.init(), **{**step, "mu": jnp.float32(0.0)})
    with pytest.raises(ValueError, match="groups"):
        FAST.update(FAST.init()._replace(groups=()), **step)


def test_product_spec_asks_every_question():
    spec = horde.product_spec(
        signals=("a", "b", "c"),
        policies=("p", "q"),
        gammas=(0.0, 0.5),
        horizons=(10, 100),
        features={"x": (16, 2)},
    )
    assert len(spec.questions) == 3 * 2 * 4
    assert spec.questions[0].name == "a/p/γ=0" and spec.questions[3].gamma == pytest.approx(0.99)
    assert {q.cumulant for q in spec.questions} == {"a", "b", "c"}
    horde.Horde(spec)  # valid
    with pytest.raises(ValueError, match="feature_group"):
        horde.product_spec(
            signals=("a",), policies=("p",), gammas=(0.5,), features={"x": (4, 1), "y": (4, 1)}
        )
    with pytest.raises(ValueError, match="horizons"):
        horde.product_spec(signals=("a",), policies=("p",), horizons=(0.5,), features={"x": (4, 1)})
    with pytest.raises(ValueError, match="at least one"):
        horde.product_spec(signals=("a",), policies=("p",), features={"x": (4, 1)})
    with pytest.raises(ValueError, match="repeat"):
        horde.product_spec(
            signals=("a",), policies=("p",), gammas=(0.9,), horizons=(10,), features={"x": (4, 1)}
        )


_SHARDED = textwrap.dedent(
    """
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    from jax.sharding import Mesh
    from curio.core import horde
    from curio.core.fast_horde import FastHorde

    assert jax.device_count() == 4, jax.devices()
    spec = horde.product_spec(signals=("a", "b"), policies=("p", "q"), gammas=(0.0, 0.5, 0.9),
                              features={"x": (32, 4)}, alpha=0.1, beta=0.01)
    fast = FastHorde(spec, window=3, shards=4)
    mesh = Mesh(np.array(jax.devices()), ("gvf",))
    rng = np.random.default_rng(0)
    T = 12
    stream = dict(
        x={"x": jnp.asarray(rng.integers(0, 32, (T, 4)), jnp.int32)},
        x_next={"x": jnp.asarray(rng.integers(0, 32, (T, 4)), jnp.int32)},
        signals=jnp.asarray(rng.normal(size=(T, 2)), jnp.float32),
        signals_next=jnp.asarray(rng.normal(size=(T, 2)), jnp.float32),
        pi=jnp.asarray(rng.dirichlet(np.ones(3), size=(T, 2)), jnp.float32),
        action=jnp.asarray(rng.integers(0, 3, T), jnp.int32),
        mu=jnp.full(T, 1 / 3, jnp.float32),
    )
    run = jax.jit(lambda s: jax.lax.scan(lambda c, i: fast.update(c, **i), s, stream))
    s1, i1 = run(fast.init())
    sharded = fast.shard(fast.init(), mesh)
    v0 = sharded.groups[0].v0
    s2, i2 = run(sharded)
    made = jax.jit(fast.init, out_shardings=fast.shardings(mesh))()
    s3, i3 = run(made)
    out = dict(
        made_sharded=len(made.groups[0].v0.sharding.device_set),
        delta_made=float(np.max(np.abs(np.asarray(i1.delta) - np.asarray(i3.delta)))),
        devices=len(v0.sharding.device_set),
        per_device=[list(s.data.shape) for s in v0.addressable_shards][0],
        still_sharded=len(s2.groups[0].v0.sharding.device_set),
        delta=float(np.max(np.abs(np.asarray(i1.delta) - np.asarray(i2.delta)))),
        z=float(np.nanmax(np.abs(np.asarray(i1.z) - np.asarray(i2.z)))),
        w=float(np.max(np.abs(np.asarray(s1.groups[0].v0) - np.asarray(s2.groups[0].v0)))),
    )
    print(json.dumps(out))
    """
)


def test_sharded_over_four_devices_equals_unsharded():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    env["JAX_PLATFORMS"] = "cpu"
    done = subprocess.run(
        [sys.executable, "-c", _SHARDED], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["devices"] == 4 and out["still_sharded"] == 4 and out["made_sharded"] == 4
    assert out["delta_made"] < 1e-5
    assert (
        out["per_device"][-1] * 4
        == FastHorde(
            horde.product_spec(
                signals=("a", "b"),
                policies=("p", "q"),
                gammas=(0, 0.5, 0.9),
                features={"x": (32, 4)},
            ),
            window=3,
            shards=4,
        )
        ._layouts[0]
        .per_slice
    )
    assert out["delta"] < 1e-5 and out["z"] < 1e-4 and out["w"] < 1e-5, out
