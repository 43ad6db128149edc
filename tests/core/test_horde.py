"""The horde against the NumPy reference horde and against vmap(gtd.update) on dense features."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.core import behavior, gtd, horde
from curio.reference.horde import dense, horde_init, horde_update
from tests.helpers import AllClose, assert_compiles_once, contract_steps, typed, x64

SIGNALS = ("current", "one", "bump")
POLICIES = ("rotate", "forward", "idle")  # "idle" has no GVF: its policy_z is -inf
A = 5
FEATURES = {"a": (8, 2), "b": (12, 3)}
QUESTIONS = (
    horde.Question("rot", cumulant="current", policy="rotate", features="a", gamma=0.8),
    horde.Question(
        "fwd", cumulant="one", policy="forward", features="b", gamma=0.95, terminal="bump"
    ),
    horde.Question(
        "rot_b",
        cumulant="current",
        policy="rotate",
        features="b",
        gamma=0.5,
        lam=0.0,
        alpha=0.3,
        beta=0.1,
    ),
    horde.Question(
        "bump",
        cumulant="bump",
        policy="forward",
        features="a",
        gamma=0.9,
        terminal="bump",
        lam=1.0,
    ),
    horde.Question("one", cumulant="one", policy="rotate", features="a", gamma=0.0, beta=0.0),
)
SPEC = horde.HordeSpec(signals=SIGNALS, policies=POLICIES, features=FEATURES, questions=QUESTIONS)
HORDE = horde.Horde(SPEC)
T = 6


def make_stream(seed: int, *, stochastic: bool = True, bad: bool = False):
    """Random transitions: indices with repeats, bumps, stochastic targets, any action and μ.

    With `bad`, one step's current reading is inf or NaN and another step's μ is 0 (a traced μ
    of 0 passes the checks), so those steps must be skipped.
    """
    rng = np.random.default_rng(seed)
    idx = {g: rng.integers(0, n, (T + 1, m)) for g, (n, m) in FEATURES.items()}
    sig = np.stack(
        [rng.normal(-500, 100, T + 1), np.ones(T + 1), rng.integers(0, 2, T + 1)], axis=1
    )
    if stochastic:
        pi = rng.dirichlet(np.ones(A), size=(T, len(POLICIES)))
    else:
        pi = np.eye(A)[rng.integers(0, A, (T, len(POLICIES)))]
    mu = rng.uniform(0.05, 1.0, T)
    if bad:
        sig[rng.integers(1, T + 1), 0] = rng.choice([np.inf, -np.inf, np.nan])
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
def scan_horde(state, stream):
    def step(s, inputs):
        s, info = HORDE.update(s, **inputs)
        return s, (s, info)

    return jax.lax.scan(step, state, stream)[1]


def run_core(stream, dtype):
    return scan_horde(HORDE.init(dtype), typed(stream, dtype))


def run_reference(stream):
    states, infos = horde_init(SPEC), []
    for t in range(T):
        step = jax.tree.map(lambda v, t=t: v[t], stream)
        step["action"] = int(step["action"])
        states, info = horde_update(SPEC, states, **step)
        infos.append((states, info))
    return infos


def core_weights(states, t):
    """w of every GVF at step t, in question order, from the grouped core state."""
    out = [None] * HORDE.num_gvfs
    for g, gs in zip(HORDE.groups, states.groups, strict=True):
        for row, q in enumerate(g.questions):
            out[q] = (gs.learner.w[t, row], gs.learner.h[t, row], gs.learner.e[t, row])
    return out


def _scale(values) -> float:
    """1 + the largest finite magnitude, for tolerances relative to the size of the numbers."""
    values = np.abs(np.asarray(values, dtype=np.float64))
    finite = values[np.isfinite(values)]
    return 1.0 + (finite.max() if finite.size else 0.0)


def assert_matches_reference(stream, dtype, rtol, atol):
    # fetched once: indexing device arrays step by step would dispatch thousands of slices
    states, infos = jax.device_get(run_core(stream, dtype))
    close = AllClose()  # every step's comparisons, checked at once after the last
    for t, (ref_states, ref) in enumerate(run_reference(stream)):
        for name in ("delta", "z", "rupee", "mspbe", "prediction", "rho"):
            got = getattr(infos, name)[t]
            scale = _scale(ref[name])
            close.add(got, ref[name], rtol=rtol, atol=atol * scale, err_msg=f"{name} at {t}")
        np.testing.assert_array_equal(infos.skipped[t], ref["skipped"])
        np.testing.assert_array_equal(infos.diverged[t], ref["diverged"])
        close.add(infos.policy_z[t], ref["policy_z"], rtol=rtol, atol=atol, err_msg=f"π Z {t}")
        for q, ((w, h, e), s) in enumerate(zip(core_weights(states, t), ref_states, strict=True)):
            for part, got, want in zip(
                "whe", (w, h, e), (s["gtd"]["w"], s["gtd"]["h"], s["gtd"]["e"]), strict=True
            ):
                scale = 1 + np.max(np.abs(want))
                close.add(got, want, rtol=rtol, atol=atol * scale, err_msg=f"{part} {q} at {t}")
    close.check()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), stochastic=st.booleans(), bad=st.booleans())
def test_matches_reference_float64(seed, stochastic, bad):
    stream = make_stream(seed, stochastic=stochastic, bad=bad)
    with x64():
        assert_matches_reference(stream, jnp.float64, 1e-10, 1e-10)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_matches_reference_float32(seed):
    # float32 against float64; cumulants of size ~500 make w large, hence the relative tolerance
    assert_matches_reference(make_stream(seed), jnp.float32, 2e-4, 2e-4)


def test_equals_vmapped_contract_on_dense_features():
    """Each group's update equals jax.vmap(gtd.update) over its GVFs on the dense features."""
    stream = make_stream(7)
    states, infos = run_core(stream, jnp.float32)
    for k, (g, group) in enumerate(zip(HORDE.groups, HORDE.init().groups, strict=True)):
        steps = contract_steps(stream, g, group.params, jnp.float32)
        for t, (learner, delta) in enumerate(steps):
            gs = states.groups[k]
            for got, want in zip(
                (gs.learner.w[t], gs.learner.h[t], gs.learner.e[t]), learner, strict=True
            ):
                np.testing.assert_allclose(
                    got, want, rtol=1e-5, atol=1e-5 * (1 + np.abs(want).max())
                )
            np.testing.assert_allclose(
                infos.delta[t][np.asarray(g.questions)], delta, rtol=1e-5, atol=1e-3
            )


def test_policy_surprise_is_the_largest_z_on_each_policy():
    _, infos = run_core(make_stream(3), jnp.float32)
    z, pz = np.asarray(infos.z), np.asarray(infos.policy_z)
    on = {p: [i for i, q in enumerate(QUESTIONS) if q.policy == p] for p in POLICIES}
    for t in range(T):
        np.testing.assert_allclose(pz[t, 0], z[t, on["rotate"]].max())
        np.testing.assert_allclose(pz[t, 1], z[t, on["forward"]].max())
        assert pz[t, 2] == -np.inf


def test_step_sizes_are_divided_by_the_active_count():
    p = {g.name: gs.params for g, gs in zip(HORDE.groups, HORDE.init().groups, strict=True)}
    np.testing.assert_allclose(p["a"].alpha, [0.05 / 2] * 3)
    np.testing.assert_allclose(p["b"].alpha, [0.05 / 3, 0.3 / 3])
    np.testing.assert_allclose(p["b"].beta, [0.0005 / 3, 0.1 / 3])


def test_outputs_follow_question_order():
    assert HORDE.names == tuple(q.name for q in QUESTIONS)
    _, infos = run_core(make_stream(5), jnp.float32)
    # rho of each GVF is its own policy's probability of the action over μ
    stream = make_stream(5)
    for t in range(T):
        for i, q in enumerate(QUESTIONS):
            want = stream["pi"][t][POLICIES.index(q.policy), stream["action"][t]] / stream["mu"][t]
            np.testing.assert_allclose(infos.rho[t][i], want, rtol=1e-5)


def test_second_call_compiles_nothing():
    f = jax.jit(HORDE.update)
    state = HORDE.init()
    calls = []
    for seed in range(3):
        step = jax.tree.map(lambda v: v[0], make_stream(seed))
        step = typed(step, jnp.float32)
        calls.append(((state,), step))
    assert_compiles_once(f, *calls)


def test_vmap_over_independent_hordes_equals_a_loop():
    streams = [jax.tree.map(jnp.asarray, make_stream(s, stochastic=s != 1)) for s in range(3)]
    batched = jax.tree.map(lambda *v: jnp.stack(v), *streams)
    inits = jax.vmap(lambda _: HORDE.init())(jnp.arange(3))
    states, infos = jax.jit(jax.vmap(scan_horde))(inits, batched)
    for i, stream in enumerate(streams):
        one_states, one_infos = scan_horde(HORDE.init(), stream)
        for got, want in zip(
            jax.tree.leaves((states, infos)), jax.tree.leaves((one_states, one_infos)), strict=True
        ):
            np.testing.assert_allclose(got[i], want, rtol=1e-6, atol=1e-6 * _scale(want))


# --- Divergence is reported, not propagated ------------------------------------------------------


def test_bad_reading_is_skipped_and_learning_goes_on():
    stream = make_stream(11)
    stream["signals_next"][2, 0] = np.inf  # the current reading at step 2 is garbage
    states, infos = run_core(stream, jnp.float32)
    current = np.array([q.cumulant == "current" for q in QUESTIONS])
    np.testing.assert_array_equal(infos.skipped[2], current)
    np.testing.assert_array_equal(np.delete(np.asarray(infos.skipped), 2, axis=0), False)
    np.testing.assert_array_equal(infos.diverged, False)  # a bad reading is not divergence
    z = np.asarray(infos.z)
    # the surprise it leaves: the averages are kept to the bit, and Z, computed again from them,
    # agrees to float32's rounding (a program compiled without XLA's backend optimisation, as
    # the suite's are, rounds that recomputation differently in the last bit)
    for g, gs in zip(HORDE.groups, states.groups, strict=True):
        for row, q in enumerate(g.questions):
            if current[q]:
                for field in gs.surprise:
                    np.testing.assert_array_equal(field[2, row], field[1, row])
    np.testing.assert_allclose(z[2, current], z[1, current], rtol=1e-6)
    assert np.all(np.isfinite(z)) and np.all(np.isfinite(np.asarray(infos.policy_z)[:, :2]))
    after, before = core_weights(states, 2), core_weights(states, 1)
    for i in np.flatnonzero(current):
        np.testing.assert_array_equal(after[i][0], before[i][0])  # w kept
        np.testing.assert_array_equal(after[i][1], before[i][1])  # h kept
        np.testing.assert_array_equal(after[i][2], 0.0)  # the trace is cut
        assert not np.array_equal(core_weights(states, 3)[i][0], after[i][0])  # learning resumes
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves(states))


def _diverge(state, question: int):
    """The state with an infinite weight in one GVF, as if its last update had overflowed."""
    groups = list(state.groups)
    for k, g in enumerate(HORDE.groups):
        if question in g.questions:
            row = g.questions.index(question)
            learner = groups[k].learner
            w = learner.w.at[row, 0].set(np.inf)
            groups[k] = groups[k]._replace(learner=learner._replace(w=w))
    return state._replace(groups=tuple(groups))


def test_diverged_learner_is_flagged_for_good_and_ignored():
    stream = jax.tree.map(jnp.asarray, make_stream(12))
    _, infos = scan_horde(_diverge(HORDE.init(), HORDE.names.index("rot")), stream)
    flagged = np.array([name == "rot" for name in HORDE.names])
    np.testing.assert_array_equal(infos.diverged, np.broadcast_to(flagged, (T, len(flagged))))
    for name in ("z", "rupee", "mspbe"):
        values = np.asarray(getattr(infos, name))
        assert np.all(np.isnan(values[:, flagged])) and np.all(np.isfinite(values[:, ~flagged]))
    # the rotate policy's surprise comes from its live GVFs only
    live = [HORDE.names.index(n) for n in ("rot_b", "one")]
    np.testing.assert_allclose(infos.policy_z[:, 0], np.max(np.asarray(infos.z)[:, live], axis=1))


def test_reset_clears_flagged_learners_only():
    stream = jax.tree.map(jnp.asarray, make_stream(12))
    states, infos = scan_horde(_diverge(HORDE.init(), 0), stream)
    last = jax.tree.map(lambda v: v[-1], states)
    flagged = np.asarray(infos.diverged[-1])
    assert flagged.any() and not flagged.all()
    cleared = HORDE.reset(last, flagged)
    for g, before, after in zip(HORDE.groups, last.groups, cleared.groups, strict=True):
        rows = flagged[np.asarray(g.questions)]
        np.testing.assert_array_equal(after.diverged, False)
        np.testing.assert_array_equal(after.learner.w[rows], 0.0)
        np.testing.assert_array_equal(after.learner.w[~rows], before.learner.w[~rows])
        np.testing.assert_array_equal(after.params.alpha, before.params.alpha)
    _, info = HORDE.update(cleared, **jax.tree.map(lambda v: v[0], stream))
    np.testing.assert_array_equal(info.diverged, False)


# --- ρ from the behaviour that acted: a known answer ---------------------------------------------


def _off_policy_value(mu_from: str = "acted", steps: int = 40_000):
    """Learn E_π[c] = π(forward) = 0.3 while a curious, ε-soft behaviour switches targets.

    The GVF's target is stochastic and never followed; γ = 0, so its value is the expected
    cumulant under π: c = 1 after a forward action. `mu_from` says where the learner's μ comes
    from: "acted", the behaviour's own report for the action it took (right); "stale", the
    previous step's report (a pipeline that lags one step: since E_μ[1/μ(A)] is the same under
    either target, ρ then only reweights by π, and the estimate tends to
    E_μ[πc]/E_μ[π] = 0.3·0.44/(0.3·0.44 + 0.7·0.04) ≈ 0.82); "other", the probability of the
    action under the ε-soft target the behaviour did not follow (ρ from a policy other than the
    one that acted).
    """
    policies = ("forward", "stop", "mixed")
    spec = horde.HordeSpec(
        signals=("moved_forward",),
        policies=policies,
        features={"bias": (1, 1)},
        questions=(
            horde.Question(
                "f",
                cumulant="moved_forward",
                policy="mixed",
                features="bias",
                gamma=0.0,
                alpha=0.002,
                beta=0.0,
            ),
        ),
    )
    h = horde.Horde(spec)
    pi = jnp.stack(
        [
            behavior.one_hot(behavior.FORWARD),
            behavior.one_hot(behavior.STOP),
            0.3 * behavior.one_hot(behavior.FORWARD) + 0.7 * behavior.one_hot(behavior.ROTATE_CCW),
        ]
    )
    x = {"bias": jnp.zeros(1, jnp.int32)}
    low_z = jnp.full(2, -1.0)  # nobody surprised: the switch picks a target at random

    def step(carry, key):
        hs, bs, last_mu = carry
        bs, out = behavior.curious_step(key, bs, low_z, pi[:2], tau=0.2, k=3, epsilon=0.2)
        moved = jnp.where(out.action == behavior.FORWARD, 1.0, 0.0)[None]
        not_followed = behavior.epsilon_soft(pi[1 - out.policy], 0.2)[out.action]
        mu = {"acted": out.mu, "stale": last_mu, "other": not_followed}[mu_from]
        hs, info = h.update(
            hs, x=x, x_next=x, signals=moved, signals_next=moved, pi=pi, action=out.action, mu=mu
        )
        return (hs, bs, out.mu), info.prediction[0]

    carry = (h.init(), behavior.curious_init(0), jnp.float32(1.0))
    _, v = jax.lax.scan(step, carry, jax.random.split(jax.random.key(0), steps))
    return float(jnp.mean(v[steps // 2 :]))


def test_rho_uses_mu_of_the_behaviour_that_acted():
    assert abs(_off_policy_value("acted") - 0.3) < 0.03
    # the same pipeline fed μ one step late, or from the target it was not following, learns
    # something else: the test can fail
    assert abs(_off_policy_value("stale") - 0.3) > 0.1
    assert abs(_off_policy_value("other") - 0.3) > 0.1


# --- Bad input ------------------------------------------------------------------------------------


def spec_with(**changes):
    fields = dict(signals=SIGNALS, policies=POLICIES, features=FEATURES, questions=QUESTIONS)
    fields.update(changes)
    return horde.HordeSpec(**fields)


@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(signals=("a", "a")), "signals has repeated names"),
        (dict(policies=()), "policies is empty"),
        (dict(features={"a": (8, 0), "b": (12, 3)}), r"features\['a'\]"),
        (dict(questions=(QUESTIONS[0], QUESTIONS[0])), "question names must be unique"),
        (
            dict(questions=(horde.Question("q", "nope", "rotate", "a", 0.5),)),
            r"questions\[0\] \('q'\).cumulant = 'nope' is not one of",
        ),
        (
            dict(questions=(horde.Question("q", "one", "rotate", "a", 1.5),)),
            r"gamma must be in \[0, 1\], got 1.5",
        ),
        (
            dict(questions=(horde.Question("q", "one", "rotate", "a", 0.5, lam=-0.1),)),
            r"lam must be in \[0, 1\]",
        ),
        (
            dict(questions=(horde.Question("q", "one", "rotate", "a", 0.5, alpha=-1.0),)),
            "alpha must be finite and >= 0",
        ),
        (
            dict(questions=(horde.Question("q", "one", "rotate", "a", 0.5, terminal="x"),)),
            "terminal = 'x'",
        ),
        (dict(surprise_decay=0.0), r"surprise_decay must be in \(0, 1\]"),
    ],
)
def test_bad_spec_names_the_field(changes, message):
    with pytest.raises(ValueError, match=message):
        horde.Horde(spec_with(**changes))


def test_bad_update_arguments():
    step = jax.tree.map(lambda v: v[0], make_stream(0))
    state = HORDE.init()
    cases = [
        (dict(x={"a": step["x"]["a"]}), r"x: no indices for feature group 'b'"),
        (
            dict(x={"a": np.zeros(3, np.int32), "b": step["x"]["b"]}),
            r"x\['a'\]: expected shape \(2,\)",
        ),
        (dict(signals=np.zeros(2)), r"signals: expected shape \(3,\)"),
        (dict(pi=np.ones((2, A)) / A), r"pi: expected shape \(3, num_actions\)"),
        (dict(mu=0.0), r"mu must be in \(0.0, 1.0\]"),
        (dict(action=np.zeros(2, np.int32)), r"action: expected shape \(\)"),
    ]
    for change, message in cases:
        with pytest.raises(ValueError, match=message):
            HORDE.update(state, **dict(step, **change))


def test_question_defaults_are_the_papers():
    q = horde.Question("q", "one", "p", "f", 0.5)
    assert (q.alpha, q.beta, q.lam) == (0.05, 0.0005, 0.9)
    assert SPEC.surprise_decay == 0.01
    assert math.isclose(dense(np.array([1, 1, 3]), 4).sum(), 3)


def test_fresh_state_can_be_donated():
    step = jax.tree.map(lambda v: v[0], make_stream(0))
    f = jax.jit(HORDE.update, donate_argnums=0)
    state, _ = f(HORDE.init(), **step)
    state, info = f(state, **step)
    assert np.all(np.isfinite(info.delta))
    g = jax.jit(
        lambda s: gtd.update(
            s,
            **{k: 0.5 for k in ("cumulant", "gamma", "gamma_next", "rho", "alpha", "beta", "lam")},
            x=jnp.ones(3),
            x_next=jnp.ones(3),
        ),
        donate_argnums=0,
    )
    s, _ = g(gtd.init(3))
    s, _ = g(s)
    assert np.all(np.isfinite(s.w))


def test_overflow_is_caught_on_the_next_step():
    stream = make_stream(13)
    states, _ = run_core(stream, jnp.float32)
    state = jax.tree.map(lambda v: v[0], states)
    group = state.groups[0]
    w = group.learner.w.at[0, 5].set(jnp.inf)  # as if the last step had overflowed
    state = state._replace(
        groups=(group._replace(learner=group.learner._replace(w=w)), *state.groups[1:])
    )
    step = jax.tree.map(lambda v: v[1], stream)
    _, info = HORDE.update(state, **step)
    first = HORDE.groups[0].questions[0]
    assert bool(info.diverged[first]) and int(np.sum(info.diverged)) == 1
    assert np.isnan(info.z[first]) and np.isfinite(info.policy_z[0])


def test_on_policy_surprise_counts_only_steps_the_target_could_take():
    import dataclasses

    spec = dataclasses.replace(SPEC, surprise_on_policy=True, unsigned_surprise=True)
    h = horde.Horde(spec)
    stream = make_stream(21, stochastic=False)  # deterministic targets: ρ is often 0 ...
    for t in range(0, T, 2):  # ... and on every other step the action is one target's choice
        stream["action"][t] = np.argmax(stream["pi"][t][(t // 2) % 2])
    jstream = typed(stream, jnp.float32)

    def step(s, inputs):
        s, info = h.update(s, **inputs)
        return s, info

    _, infos = jax.jit(lambda s, xs: jax.lax.scan(step, s, xs))(h.init(), jstream)
    states, ref_z = horde_init(spec), []
    for t in range(T):
        inputs = jax.tree.map(lambda v, t=t: v[t], stream)
        inputs["action"] = int(inputs["action"])
        states, info = horde_update(spec, states, **inputs)
        ref_z.append(info["z"])
    np.testing.assert_allclose(infos.z, np.array(ref_z), rtol=2e-4, atol=1e-5)
    rho, z = np.asarray(infos.rho), np.asarray(infos.z)
    assert (rho == 0).any() and (rho > 0).any()
    for t in range(1, T):
        still = rho[t] == 0
        np.testing.assert_allclose(z[t, still], z[t - 1, still], rtol=1e-6)  # not counted
    assert np.all(z >= 0)  # unsigned
