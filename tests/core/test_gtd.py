"""GTD(λ) against the NumPy reference, by hand, and against TD(λ) and TDC."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.core import gtd, td
from curio.reference.gtd import gtd_init, gtd_update
from tests.helpers import assert_compiles_once, x64

N = 6  # features
T = 5  # steps per stream
STEP_KEYS = ("x", "x_next", "cumulant", "gamma", "gamma_next", "rho")
# XLA on the CPU flushes subnormal floats to zero, so they are left out
unit = st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0, allow_subnormal=False))


@st.composite
def streams(draw):
    """A short stream of transitions with dense features, as arrays with a leading time axis."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    binary = draw(st.booleans())
    feats = rng.integers(0, 2, (T + 1, N)) if binary else rng.normal(size=(T + 1, N))
    gammas = np.array([draw(unit) for _ in range(T + 1)])
    return dict(
        x=feats[:-1].astype(np.float64),
        x_next=feats[1:].astype(np.float64),
        cumulant=rng.normal(size=T),
        gamma=gammas[:-1],
        gamma_next=gammas[1:],
        rho=np.array([draw(st.sampled_from([0.0, 0.5, 1.0, 2.0, 5.0])) for _ in range(T)]),
        alpha=draw(st.floats(0.0, 0.5, allow_subnormal=False)),
        beta=draw(st.floats(0.0, 0.5, allow_subnormal=False)),
        lam=draw(unit),
    )


@jax.jit
def _core_scan(init, xs, alpha, beta, lam):
    def step(state, inputs):
        state, delta = gtd.update(state, alpha=alpha, beta=beta, lam=lam, **inputs)
        return state, (state, delta)

    return jax.lax.scan(step, init, xs)[1]


def run_core(stream, dtype):
    """Scan jitted gtd.update over a stream; returns the states and δ at every step."""
    per_step = {k: jnp.asarray(stream[k], dtype) for k in STEP_KEYS}
    scalars = (jnp.asarray(stream[k], dtype) for k in ("alpha", "beta", "lam"))
    return _core_scan(gtd.init(N, dtype), per_step, *scalars)


def run_reference(stream):
    state, out = gtd_init(N), []
    for t in range(T):
        step = {k: stream[k][t] for k in STEP_KEYS}
        state, delta = gtd_update(
            state, alpha=stream["alpha"], beta=stream["beta"], lam=stream["lam"], **step
        )
        out.append((state, delta))
    return out


def assert_matches_reference(stream, dtype, rtol, atol):
    states, deltas = run_core(stream, dtype)
    for t, (ref_state, ref_delta) in enumerate(run_reference(stream)):
        scale = 1.0 + max(np.max(np.abs(v)) for v in ref_state.values())
        np.testing.assert_allclose(deltas[t], ref_delta, rtol=rtol, atol=atol * scale)
        for name in ("w", "h", "e"):
            np.testing.assert_allclose(
                getattr(states, name)[t], ref_state[name], rtol=rtol, atol=atol * scale
            )


@settings(max_examples=60, deadline=None)
@given(streams())
def test_matches_reference_float64(stream):
    with x64():
        assert_matches_reference(stream, jnp.float64, rtol=1e-12, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(streams())
def test_matches_reference_float32(stream):
    # float32 rounding over a few steps, relative to the size of the weights
    assert_matches_reference(stream, jnp.float32, rtol=1e-4, atol=1e-4)


def test_vmap_equals_loop_over_learners():
    rng = np.random.default_rng(0)
    m = 7
    state = gtd.GTDState(*(jnp.asarray(rng.normal(size=(m, N)), jnp.float32) for _ in range(3)))
    args = dict(
        x=jnp.asarray(rng.normal(size=(m, N)), jnp.float32),
        x_next=jnp.asarray(rng.normal(size=(m, N)), jnp.float32),
        cumulant=jnp.asarray(rng.normal(size=m), jnp.float32),
        gamma=jnp.asarray(rng.uniform(size=m), jnp.float32),
        gamma_next=jnp.asarray(rng.uniform(size=m), jnp.float32),
        rho=jnp.asarray(rng.uniform(0, 2, size=m), jnp.float32),
        alpha=jnp.asarray(rng.uniform(0, 0.1, size=m), jnp.float32),
        beta=jnp.asarray(rng.uniform(0, 0.1, size=m), jnp.float32),
        lam=jnp.asarray(rng.uniform(size=m), jnp.float32),
    )
    batched, deltas = jax.jit(jax.vmap(lambda s, a: gtd.update(s, **a)))(state, args)
    one = jax.jit(lambda s, a: gtd.update(s, **a))
    for i in range(m):
        s_i, d_i = one(jax.tree.map(lambda v, i=i: v[i], state), {k: v[i] for k, v in args.items()})
        np.testing.assert_allclose(deltas[i], d_i, rtol=1e-6)
        for a, b in zip(batched, s_i, strict=True):
            np.testing.assert_allclose(a[i], b, rtol=1e-6, atol=1e-7)


def test_second_call_compiles_nothing():
    f = jax.jit(
        lambda s, x, c: gtd.update(
            s,
            x=x,
            x_next=x,
            cumulant=c,
            gamma=0.9,
            gamma_next=0.9,
            rho=1.0,
            alpha=0.1,
            beta=0.01,
            lam=0.9,
        )
    )
    s = gtd.init(N)
    assert_compiles_once(
        f, ((s, jnp.ones(N), 1.0), {}), ((s, jnp.zeros(N), 2.0), {}), ((s, jnp.ones(N), -3.0), {})
    )


def test_state_keeps_its_dtype():
    s, d = gtd.update(
        gtd.init(3),
        x=np.ones(3),
        x_next=np.ones(3),
        cumulant=1,
        gamma=1,
        gamma_next=1,
        rho=1,
        alpha=0.1,
        beta=0.1,
        lam=1,
    )
    assert all(v.dtype == jnp.float32 for v in s) and d.dtype == jnp.float32


# --- Hand-computed steps: each catches a bug other GVF libraries have shipped --------------------

X1, X2, X3 = np.eye(3)


def hand_step(state, **kw):
    args = dict(cumulant=0.0, rho=1.0, alpha=0.1, beta=0.0, lam=0.5)
    args.update(kw)
    return gtd.update(state, **args)


def test_trace_decays_with_gamma_of_x_t_not_x_next():
    # e₁ = ρ₁x₁;  e₂ = ρ₂(x₂ + γ(x₂) λ e₁) with γ(x₂) = 0.8, not γ(x₃) = 0.2
    s, _ = hand_step(gtd.init(3), x=X1, x_next=X2, gamma=0.5, gamma_next=0.8, rho=2.0)
    np.testing.assert_allclose(s.e, [2.0, 0, 0])
    s, _ = hand_step(s, x=X2, x_next=X3, gamma=0.8, gamma_next=0.2, rho=0.5)
    np.testing.assert_allclose(s.e, [0.5 * 0.8 * 0.5 * 2.0, 0.5, 0])  # [0.4, 0.5, 0]
    # the third step: e₃ = ρ₃(x₃ + γ(x₃) λ e₂)
    s, _ = hand_step(s, x=X3, x_next=X1, gamma=0.2, gamma_next=0.5, rho=1.0)
    np.testing.assert_allclose(s.e, [0.2 * 0.5 * 0.4, 0.2 * 0.5 * 0.5, 1.0], rtol=1e-6)


def test_rho_applied_once_and_at_its_own_step():
    # w₁ = α δ₁ e₁ with e₁ = ρ₁x₁ and δ₁ = c = 1 (w₀ = 0, h₀ = 0): ρ once, not ρ² ...
    s, d1 = hand_step(
        gtd.init(3), x=X1, x_next=X2, cumulant=1.0, gamma=1.0, gamma_next=1.0, rho=2.0, alpha=0.1
    )
    assert float(d1) == 1.0
    np.testing.assert_allclose(s.w, [0.1 * 1.0 * 2.0, 0, 0], rtol=1e-6)
    # ... and step 2 uses ρ₂ = 0.5 for e₂ = ρ₂(x₂ + γλe₁), not the previous step's ρ₁ = 2
    s, d2 = hand_step(
        s, x=X2, x_next=X3, cumulant=1.0, gamma=1.0, gamma_next=1.0, rho=0.5, alpha=0.1, lam=0.5
    )
    e2 = 0.5 * (X2 + 1.0 * 0.5 * np.array([2.0, 0, 0]))
    np.testing.assert_allclose(s.e, e2, rtol=1e-6)
    np.testing.assert_allclose(float(d2), 1.0, rtol=1e-6)  # w₁·x₃ = w₁·x₂ = 0
    np.testing.assert_allclose(s.w, [0.2, 0, 0] + 0.1 * 1.0 * e2, rtol=1e-6)


def test_rho_zero_cuts_the_trace():
    s, _ = hand_step(gtd.init(3), x=X1, x_next=X2, gamma=1.0, gamma_next=1.0, rho=1.0)
    s, _ = hand_step(s, x=X2, x_next=X3, gamma=1.0, gamma_next=1.0, rho=0.0)
    np.testing.assert_allclose(s.e, 0.0)


def test_episode_boundary_keeps_credit_and_cuts_the_trace():
    # Episode x₁ → x₂ → end with reward 1; the stream goes on from x₃ (the next start).
    # λ = 1, γ = 1 inside the episode, α = 0.5, β = 0.
    s = gtd.init(3)
    s, _ = hand_step(s, x=X1, x_next=X2, gamma=0.0, gamma_next=1.0, lam=1.0, alpha=0.5)
    # the ending transition: γ(xₜ₊₁) = 0, so δ = 1 − w·x₂ = 1 and nothing is bootstrapped from x₃
    s = s._replace(w=s.w.at[2].set(100.0))  # a large value at the next start must not leak in
    s, d = hand_step(
        s, x=X2, x_next=X3, cumulant=1.0, gamma=1.0, gamma_next=0.0, lam=1.0, alpha=0.5
    )
    assert float(d) == 1.0
    # credit reaches x₁ through the trace e = x₂ + x₁: w₁ = w₂ = 0.5
    np.testing.assert_allclose(s.w, [0.5, 0.5, 100.0])
    # the first transition of the next episode has γ(xₜ) = 0: its trace starts afresh
    s, _ = hand_step(s, x=X3, x_next=X1, cumulant=0.0, gamma=0.0, gamma_next=1.0, lam=1.0)
    np.testing.assert_allclose(s.e, X3)


# --- Cross-formulation ----------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(streams())
def test_beta_zero_h_zero_is_td_lambda(stream):
    with x64():
        states, deltas = run_core(dict(stream, beta=0.0), jnp.float64)
        ref = td.init(N, jnp.float64)
        for t in range(T):
            step = {k: stream[k][t] for k in ("x", "x_next", "cumulant", "gamma", "gamma_next")}
            ref, d = td.update(
                ref, rho=stream["rho"][t], alpha=stream["alpha"], lam=stream["lam"], **step
            )
            np.testing.assert_allclose(states.w[t], ref.w, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(states.e[t], ref.e, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(deltas[t], d, rtol=1e-12, atol=1e-12)
            np.testing.assert_array_equal(states.h[t], 0.0)


def tdc_update(w, h, *, x, x_next, cumulant, gamma_next, rho, alpha, beta):
    """TDC with importance sampling, written out (Sutton et al. 2009, Eq. 10; Maei 2011 §5)."""
    delta = cumulant + gamma_next * w @ x_next - w @ x
    w_new = w + alpha * rho * (delta * x - gamma_next * (x @ h) * x_next)
    h_new = h + beta * (rho * delta * x - (x @ h) * x)
    return w_new, h_new, delta


@settings(max_examples=40, deadline=None)
@given(streams())
def test_lambda_zero_is_tdc(stream):
    with x64():
        states, deltas = run_core(dict(stream, lam=0.0), jnp.float64)
        w, h = np.zeros(N), np.zeros(N)
        for t in range(T):
            w, h, d = tdc_update(
                w,
                h,
                x=stream["x"][t],
                x_next=stream["x_next"][t],
                cumulant=stream["cumulant"][t],
                gamma_next=stream["gamma_next"][t],
                rho=stream["rho"][t],
                alpha=stream["alpha"],
                beta=stream["beta"],
            )
            scale = 1 + np.abs(w).max() + np.abs(h).max()
            np.testing.assert_allclose(states.w[t], w, rtol=1e-10, atol=1e-10 * scale)
            np.testing.assert_allclose(states.h[t], h, rtol=1e-10, atol=1e-10 * scale)
            np.testing.assert_allclose(deltas[t], d, rtol=1e-10, atol=1e-10 * scale)


# --- Bad input ------------------------------------------------------------------------------------

GOOD = dict(
    x=np.ones(3),
    x_next=np.ones(3),
    cumulant=1.0,
    gamma=0.5,
    gamma_next=0.5,
    rho=1.0,
    alpha=0.1,
    beta=0.01,
    lam=0.9,
)


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("x", np.ones(4), "x: expected shape (3,)"),
        ("x_next", np.ones((3, 1)), "x_next: expected shape (3,)"),
        ("cumulant", np.ones(2), "cumulant: expected shape ()"),
        ("gamma", 1.5, "gamma must be in [0.0, 1.0]"),
        ("gamma_next", -0.1, "gamma_next must be in [0.0, 1.0]"),
        ("lam", 2.0, "lam must be in [0.0, 1.0]"),
        ("alpha", -0.1, "alpha must be finite and >= 0.0"),
        ("beta", -1e-3, "beta must be finite and >= 0.0"),
        ("rho", -1.0, "rho must be finite and >= 0.0"),
        ("rho", float("inf"), "rho must be finite and >= 0.0, got inf"),
        ("gamma", float("nan"), "gamma must be in [0.0, 1.0], got nan"),
    ],
)
def test_bad_input_names_the_argument(name, value, message):
    with pytest.raises(
        ValueError,
        match=message.replace("(", r"\(")
        .replace(")", r"\)")
        .replace("[", r"\[")
        .replace("]", r"\]"),
    ):
        gtd.update(gtd.init(3), **dict(GOOD, **{name: value}))


def test_bad_constants_raise_at_trace_time_under_jit():
    f = jax.jit(lambda s, x: gtd.update(s, **dict(GOOD, x=x, lam=1.2)))
    with pytest.raises(ValueError, match="lam must be in"):
        f(gtd.init(3), jnp.ones(3))


def test_bad_num_features():
    for bad in (0, -3, 2.5, True, "8"):
        with pytest.raises(ValueError, match="num_features must be a positive int"):
            gtd.init(bad)
    assert gtd.init(np.int64(4)).w.shape == (4,)  # NumPy integers are sizes too
