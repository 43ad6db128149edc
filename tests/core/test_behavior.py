"""Tests of curio.core.behavior against the plain reference and by hand."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.core import behavior
from curio.reference import behavior as ref

# Statistical checks allow 5 standard deviations: a false failure is a ~6e-7 event per check,
# and the keys are fixed, so a test that passes once passes always.
SD = 5.0

F, R, S, CW, CCW = (
    behavior.FORWARD,
    behavior.REVERSE,
    behavior.STOP,
    behavior.ROTATE_CW,
    behavior.ROTATE_CCW,
)
M_FWD, M_ROT, M_TURN = behavior.MODE_FORWARD, behavior.MODE_FREE_ROTATE, behavior.MODE_TURN_AWAY
NO_BUMP = np.array([False, False])
LEFT = np.array([True, False])
RIGHT = np.array([False, True])
BOTH = np.array([True, True])


@jax.jit
def switch_jit(key, current, z, tau):
    return behavior.switch(key, current, z, tau=tau)


def uniform_draw(key, num_policies):
    """The draw `switch` documents for its uniform branch."""
    return int(jax.random.randint(key, (), 0, num_policies))


def nr_state(mode, turn=CW, steps_left=0):
    return behavior.NonReactiveState(
        mode=jnp.int32(mode), turn=jnp.int32(turn), steps_left=jnp.int32(steps_left)
    )


def as_ref(state):
    return type(state)._make(int(v) for v in state)


def test_constants_match_reference():
    assert (F, R, S, CW, CCW) == (0, 1, 2, 3, 4)
    assert behavior.NUM_ACTIONS == ref.NUM_ACTIONS == len(behavior.ACTION_NAMES) == 5
    assert behavior.ACTION_NAMES[CCW] == "rotate_ccw"
    assert (ref.FORWARD, ref.ROTATE_CW, ref.ROTATE_CCW) == (F, CW, CCW)
    assert (ref.MODE_FORWARD, ref.MODE_FREE_ROTATE, ref.MODE_TURN_AWAY) == (M_FWD, M_ROT, M_TURN)


# ----------------------------------------------------------------------------- switch


@st.composite
def switch_cases(draw):
    num_policies = draw(st.sampled_from([1, 3, 5]))  # few shapes: switch_jit compiles 3 times
    # No subnormals: XLA on CPU flushes them to zero, so -1e-43 >= 0 there but not in NumPy.
    tau = draw(st.floats(-2, 2, width=32, allow_subnormal=False))
    score = st.one_of(
        st.floats(-3, 3, width=32, allow_subnormal=False),
        st.just(tau),  # ties with the threshold: >= holds
        st.sampled_from([np.nan, np.inf, -np.inf]),
    )
    z = np.array(draw(st.lists(score, min_size=num_policies, max_size=num_policies)), np.float32)
    current = draw(st.integers(0, num_policies - 1))
    seed = draw(st.integers(0, 2**31 - 1))
    return z, current, tau, seed


@settings(max_examples=50, deadline=None)
@given(switch_cases())
def test_switch_matches_reference(case):
    z, current, tau, seed = case
    key = jax.random.key(seed)
    got = switch_jit(key, jnp.int32(current), jnp.asarray(z), jnp.float32(tau))
    want = ref.switch(current, z, tau, uniform_draw(key, len(z)))
    assert got.dtype == jnp.int32 and got.shape == ()
    assert int(got) == want


def test_switch_holds_when_current_is_surprised():
    key = jax.random.key(0)
    z = jnp.array([0.5, 0.9, -1.0])
    assert int(behavior.switch(key, 0, z, tau=0.2)) == 0  # another score is higher: still hold
    assert int(behavior.switch(key, 0, jnp.array([0.2, 0.9, 0.0]), tau=0.2)) == 0  # z = τ holds


def test_switch_moves_to_most_surprised_other():
    key = jax.random.key(0)
    assert int(behavior.switch(key, 0, jnp.array([0.1, 0.3, 0.7]), tau=0.2)) == 2
    assert int(behavior.switch(key, 2, jnp.array([0.4, 0.4, 0.0]), tau=0.2)) == 0  # tie: lowest
    assert int(behavior.switch(key, 1, jnp.array([0.2, 0.1, -5.0]), tau=0.2)) == 0  # z = τ


def test_switch_uniform_when_nobody_is_surprised():
    for seed in range(8):
        key = jax.random.key(seed)
        z = jnp.array([0.1, 0.0, -0.3, 0.19])
        assert int(behavior.switch(key, 1, z, tau=0.2)) == uniform_draw(key, 4)


def test_switch_single_policy():
    for z in (0.5, -0.5, np.nan):
        assert int(behavior.switch(jax.random.key(3), 0, jnp.array([z]), tau=0.2)) == 0


def test_switch_nan_never_holds_nor_attracts():
    key = jax.random.key(0)
    # A NaN current does not hold; a NaN other is passed over for a surprised one.
    assert int(behavior.switch(key, 0, jnp.array([np.nan, np.nan, 0.5]), tau=0.2)) == 2
    # A NaN other is not surprised even though NaN < τ is False.
    z = jnp.array([0.0, np.nan, 0.1])
    assert int(behavior.switch(key, 0, z, tau=0.2)) == uniform_draw(key, 3)
    z = jnp.full((3,), np.nan)
    assert int(behavior.switch(key, 1, z, tau=0.2)) == uniform_draw(key, 3)


def test_switch_over_the_others_never_picks_the_current_one():
    num_policies, n = 4, 4000
    keys = jax.random.split(jax.random.key(2), n)
    z = jnp.array([0.0, 0.1, -1.0, 0.15])
    pick = jax.jit(jax.vmap(lambda key: behavior.switch(key, 1, z, tau=0.2, others=True)))
    counts = np.bincount(np.asarray(pick(keys)), minlength=num_policies)
    assert counts[1] == 0
    p = 1 / (num_policies - 1)
    others = counts[[0, 2, 3]]
    assert np.all(np.abs(others - n * p) <= SD * np.sqrt(n * p * (1 - p))), counts
    # by hand: the draw d over the three others maps 0 → 0, 1 → 2, 2 → 3 around current = 1
    key = jax.random.key(7)
    d = int(jax.random.randint(key, (), 0, num_policies - 1))
    assert int(behavior.switch(key, 1, z, tau=0.2, others=True)) == (d if d < 1 else d + 1)
    # a surprised current still holds, a surprised other still attracts, one policy stays
    assert int(behavior.switch(key, 1, jnp.array([0.0, 0.3, 0.0, 0.0]), tau=0.2, others=True)) == 1
    assert int(behavior.switch(key, 1, jnp.array([0.0, 0.1, 0.5, 0.0]), tau=0.2, others=True)) == 2
    assert int(behavior.switch(key, 0, jnp.array([0.0]), tau=0.2, others=True)) == 0


def test_switch_uniform_branch_covers_all_policies_including_current():
    num_policies, n = 4, 4000
    keys = jax.random.split(jax.random.key(1), n)
    z = jnp.array([0.0, 0.1, -1.0, 0.15])
    picks = jax.jit(jax.vmap(lambda key: behavior.switch(key, 1, z, tau=0.2)))(keys)
    counts = np.bincount(np.asarray(picks), minlength=num_policies)
    p = 1 / num_policies
    assert np.all(np.abs(counts - n * p) <= SD * np.sqrt(n * p * (1 - p))), counts
    assert counts[1] > 0  # the current policy can be drawn again


# ----------------------------------------------------------------------------- helpers


def test_one_hot_and_epsilon_soft():
    row = behavior.one_hot(CCW)
    assert row.dtype == jnp.float32
    np.testing.assert_array_equal(row, ref.one_hot(CCW))
    soft = behavior.epsilon_soft(row, 0.1)
    np.testing.assert_allclose(soft, ref.epsilon_soft(ref.one_hot(CCW), 0.1), rtol=1e-6)
    np.testing.assert_allclose(soft.sum(), 1.0, rtol=1e-6)
    np.testing.assert_array_equal(behavior.epsilon_soft(row, 0.0), row)
    np.testing.assert_allclose(behavior.epsilon_soft(row, 1.0), np.full(5, 0.2), rtol=1e-6)


# ----------------------------------------------------------------------------- curious


PI = jnp.stack([behavior.one_hot(CCW), behavior.one_hot(F), behavior.one_hot(S)])  # [3, 5]
STOCHASTIC_PI = jnp.array([[0.5, 0.0, 0.0, 0.25, 0.25], [0.1, 0.2, 0.3, 0.2, 0.2]])


def curious_rollout(key, state, zs, pi, *, tau, k, epsilon):
    """lax.scan of curious_step over a sequence of surprise scores zs [T, P]."""

    def body(state, xs):
        key, z = xs
        state, out = behavior.curious_step(key, state, z, pi, tau=tau, k=k, epsilon=epsilon)
        return state, (state, out)

    keys = jax.random.split(key, zs.shape[0])
    return jax.lax.scan(body, state, (keys, zs))


def test_curious_follows_each_decision_for_exactly_k_steps():
    k, num_steps = 7, 70
    zs = jnp.zeros((num_steps, 3))  # nobody surprised: a uniform pick every k steps
    rollout = jax.jit(curious_rollout, static_argnames=("k",))
    _, (states, out) = rollout(
        jax.random.key(0), behavior.curious_init(1), zs, PI, tau=0.2, k=k, epsilon=0.0
    )
    np.testing.assert_array_equal(states.steps, np.tile(np.arange(1, k + 1), num_steps // k))
    blocks = np.asarray(out.policy).reshape(-1, k)
    assert np.all(blocks == blocks[:, :1])  # one policy per block of k steps
    assert blocks[0, 0] == 1  # the initial policy is followed for the first k steps
    assert len(np.unique(blocks[:, 0])) > 1  # and the uniform picks really change it
    np.testing.assert_array_equal(states.policy, out.policy)


def test_curious_matches_reference_in_lockstep():
    k, num_steps, epsilon, tau = 5, 60, 0.1, 0.2
    zs = jax.random.normal(jax.random.key(7), (num_steps, 2)) * 0.3
    key = jax.random.key(8)
    _, (states, out) = jax.jit(curious_rollout, static_argnames=("k",))(
        key, behavior.curious_init(0), zs, STOCHASTIC_PI, tau=tau, k=k, epsilon=epsilon
    )
    state = ref.CuriousState(0, 0)
    pi = np.asarray(STOCHASTIC_PI, np.float64)
    # The uniform draw each step's switch would make, from the key split curious_step documents.
    draws = jax.jit(jax.vmap(lambda k: jax.random.randint(jax.random.split(k)[0], (), 0, 2)))(
        jax.random.split(key, num_steps)
    )
    zs, draws = np.asarray(zs), np.asarray(draws)
    policies, steps, probs = (np.asarray(a) for a in (states.policy, states.steps, out.probs))
    for t in range(num_steps):
        state, want = ref.curious_step(state, zs[t], pi, tau, k, epsilon, int(draws[t]))
        assert (int(policies[t]), int(steps[t])) == state
        np.testing.assert_allclose(probs[t], want, rtol=1e-6, atol=1e-7)
    assert len(np.unique(policies)) == 2  # both targets were followed
    np.testing.assert_array_equal(
        out.mu, np.take_along_axis(out.probs, out.action[:, None], 1)[:, 0]
    )


def test_curious_switches_to_the_surprised_policy():
    k = 4
    zs = jnp.tile(jnp.array([0.0, 0.0, 1.0]), (3 * k, 1))  # only policy 2 (stop) is surprised
    _, (_, out) = curious_rollout(
        jax.random.key(0), behavior.curious_init(0), zs, PI, tau=0.2, k=k, epsilon=0.0
    )
    np.testing.assert_array_equal(out.policy, [0] * k + [2] * (2 * k))  # and it holds there
    np.testing.assert_array_equal(out.action, [CCW] * k + [S] * (2 * k))
    np.testing.assert_array_equal(out.mu, np.ones(3 * k))  # deterministic targets, ε = 0: μ = 1


def test_curious_epsilon_soft_probs_and_mu():
    state = behavior.CuriousState(policy=jnp.int32(0), steps=jnp.int32(2))
    z = jnp.zeros(3)
    new, out = behavior.curious_step(jax.random.key(0), state, z, PI, tau=0.2, k=5, epsilon=0.2)
    np.testing.assert_allclose(out.probs, 0.8 * np.asarray(PI[0]) + 0.04, rtol=1e-6)
    assert float(out.mu) == float(out.probs[out.action])
    assert (int(new.policy), int(new.steps), int(out.policy)) == (0, 3, 0)
    assert out.action.dtype == jnp.int32 and out.mu.dtype == jnp.float32


def test_curious_empirical_action_frequencies_match_probs():
    n, epsilon = 20000, 0.3
    state = behavior.curious_init(1)
    keys = jax.random.split(jax.random.key(2), n)
    step = jax.jit(
        jax.vmap(
            lambda key: behavior.curious_step(
                key, state, jnp.zeros(2), STOCHASTIC_PI, tau=0.2, k=120, epsilon=epsilon
            )[1]
        )
    )
    out = step(keys)
    probs = np.asarray(out.probs[0], np.float64)
    np.testing.assert_allclose(probs, ref.epsilon_soft(STOCHASTIC_PI[1], epsilon), rtol=1e-6)
    counts = np.bincount(np.asarray(out.action), minlength=5)
    assert np.all(np.abs(counts - n * probs) <= SD * np.sqrt(n * probs * (1 - probs))), counts
    np.testing.assert_array_equal(
        out.mu, np.asarray(out.probs)[np.arange(n), np.asarray(out.action)]
    )


def test_curious_never_draws_an_action_of_probability_zero():
    n = 2000
    keys = jax.random.split(jax.random.key(5), n)
    state = behavior.curious_init(0)
    out = jax.jit(
        jax.vmap(
            lambda key: behavior.curious_step(
                key, state, jnp.zeros(2), STOCHASTIC_PI, tau=0.2, k=9
            )[1]
        )
    )(keys)
    assert set(np.unique(out.action)) <= {F, CW, CCW}
    assert np.all(out.mu > 0)


# ----------------------------------------------------------------------------- non-reactive


def nr_step(state, bump, seed=0, **params):
    return behavior.nonreactive_step(jax.random.key(seed), state, jnp.asarray(bump), **params)


def test_nonreactive_init():
    state = behavior.nonreactive_init()
    assert as_ref(state) == (M_FWD, CW, 0)
    assert all(v.dtype == jnp.int32 and v.shape == () for v in state)


@pytest.mark.parametrize(
    ("bump", "turn"), [(LEFT, CW), (RIGHT, CCW)], ids=["left->cw", "right->ccw"]
)
@pytest.mark.parametrize("mode", [M_FWD, M_ROT])
def test_nonreactive_bump_turns_away_from_the_wall(bump, turn, mode):
    new, out = nr_step(nr_state(mode), bump, turn_steps=7)
    assert (int(out.action), float(out.mu), int(out.policy)) == (turn, 1.0, -1)
    np.testing.assert_array_equal(out.probs, ref.one_hot(turn))
    assert as_ref(new) == (M_TURN, turn, 7)


def test_nonreactive_bump_on_both_sides_picks_either_way_at_half():
    n = 4000
    keys = jax.random.split(jax.random.key(3), n)
    new, out = jax.jit(
        jax.vmap(
            lambda key: behavior.nonreactive_step(
                key, behavior.nonreactive_init(), jnp.asarray(BOTH)
            )
        )
    )(keys)
    np.testing.assert_array_equal(out.probs[0], 0.5 * (ref.one_hot(CW) + ref.one_hot(CCW)))
    np.testing.assert_array_equal(out.mu, np.full(n, 0.5))
    actions = np.asarray(out.action)
    assert set(np.unique(actions)) == {CW, CCW}
    assert abs(np.sum(actions == CW) - n / 2) <= SD * np.sqrt(n / 4)
    np.testing.assert_array_equal(new.turn, actions)  # the turn continues the chosen way


def test_nonreactive_bump_while_turning_keeps_direction_and_restarts():
    new, out = nr_step(nr_state(M_TURN, CCW, 3), LEFT, turn_steps=9)
    assert (int(out.action), float(out.mu)) == (CCW, 1.0)  # not CW: keep turning the same way
    assert as_ref(new) == (M_TURN, CCW, 9)


def test_nonreactive_turn_counts_down_then_drives_forward():
    new, out = nr_step(nr_state(M_TURN, CW, 2), NO_BUMP)
    assert (int(out.action), float(out.mu)) == (CW, 1.0)
    assert as_ref(new) == (M_TURN, CW, 1)
    new, out = nr_step(new, NO_BUMP)
    assert (int(out.action), float(out.mu)) == (CW, 1.0)
    assert as_ref(new) == (M_FWD, CW, 0)


def test_nonreactive_one_bump_turns_for_turn_steps_plus_one():
    turn_steps, num_steps = 6, 12
    bumps = jnp.zeros((num_steps, 2), bool).at[0, 1].set(True)

    def body(state, xs):
        key, bump = xs
        state, out = behavior.nonreactive_step(
            key, state, bump, p_rotate=0.0, turn_steps=turn_steps
        )
        return state, out

    keys = jax.random.split(jax.random.key(0), num_steps)
    _, out = jax.lax.scan(body, behavior.nonreactive_init(), (keys, bumps))
    want = [CCW] * (turn_steps + 1) + [F] * (num_steps - turn_steps - 1)
    np.testing.assert_array_equal(out.action, want)
    np.testing.assert_array_equal(out.mu, np.ones(num_steps))


def test_nonreactive_free_rotation_and_forward_distributions():
    _, out = nr_step(nr_state(M_ROT), NO_BUMP, mean_rotate_steps=8.0)
    np.testing.assert_allclose(out.probs, [1 / 8, 0, 0, 0, 7 / 8], rtol=1e-6)
    _, out = nr_step(nr_state(M_FWD), NO_BUMP, p_rotate=0.25)
    np.testing.assert_allclose(out.probs, [0.75, 0, 0, 0, 0.25], rtol=1e-6)
    _, out = nr_step(nr_state(M_FWD), NO_BUMP, p_rotate=0.0)
    assert (int(out.action), float(out.mu)) == (F, 1.0)
    new, out = nr_step(nr_state(M_FWD), NO_BUMP, p_rotate=1.0)
    assert (int(out.action), float(out.mu)) == (CCW, 1.0)
    assert int(new.mode) == M_ROT  # a rotation started
    new, out = nr_step(nr_state(M_ROT), NO_BUMP, mean_rotate_steps=1.0)
    assert (int(out.action), float(out.mu)) == (F, 1.0)
    assert int(new.mode) == M_FWD  # and stopped


def test_nonreactive_matches_reference_in_lockstep_and_mu_is_exact():
    num_steps = 3000
    params = dict(p_rotate=0.05, mean_rotate_steps=10.0, turn_steps=5)
    bumps = jax.random.bernoulli(jax.random.key(11), 0.04, (num_steps, 2))

    def body(state, xs):
        key, bump = xs
        new, out = behavior.nonreactive_step(key, state, bump, **params)
        return new, (state, out)

    keys = jax.random.split(jax.random.key(12), num_steps)
    _, (states, out) = jax.jit(
        lambda keys, bumps: jax.lax.scan(body, behavior.nonreactive_init(), (keys, bumps))
    )(keys, bumps)
    states = [
        behavior.NonReactiveState(*(np.asarray(f)[t] for f in states)) for t in range(num_steps)
    ]
    actions, probs, bumps = np.asarray(out.action), np.asarray(out.probs), np.asarray(bumps)
    np.testing.assert_array_equal(out.mu, probs[np.arange(num_steps), actions])
    assert np.all(np.asarray(out.mu) > 0)
    ref_state = as_ref(behavior.nonreactive_init())
    for t in range(num_steps):
        assert as_ref(states[t]) == ref_state, t
        want = ref.nonreactive_probs(ref_state, bumps[t], params["p_rotate"], 10.0)
        np.testing.assert_allclose(probs[t], want, rtol=1e-6, atol=1e-7)
        ref_state = ref.nonreactive_next(ref_state, bumps[t], int(actions[t]), params["turn_steps"])
    assert len(np.unique(np.asarray([s.mode for s in states]))) == 3  # every mode visited


def test_nonreactive_start_rate_is_p_rotate():
    n, p = 50000, 0.01
    keys = jax.random.split(jax.random.key(4), n)
    _, out = jax.jit(jax.vmap(lambda key: nr_step_keyed(key, behavior.nonreactive_init())))(keys)
    starts = np.sum(np.asarray(out.action) == CCW)
    assert abs(starts - n * p) <= SD * np.sqrt(n * p * (1 - p)), starts


def nr_step_keyed(key, state, **params):
    return behavior.nonreactive_step(key, state, jnp.zeros(2, bool), **params)


def test_nonreactive_mean_rotation_length_is_mean_rotate_steps():
    # p_rotate = 1 starts a new rotation right after each one stops, so runs of CCW separated by
    # single FORWARD steps are independent geometric lengths with mean m, sd √(1 − 1/m) · m.
    m, num_steps = 20.0, 60000

    def body(state, key):
        return nr_step_keyed(key, state, p_rotate=1.0, mean_rotate_steps=m)

    keys = jax.random.split(jax.random.key(6), num_steps)
    _, out = jax.jit(lambda keys: jax.lax.scan(body, behavior.nonreactive_init(), keys))(keys)
    ccw = np.asarray(out.action) == CCW
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ccw.astype(int), [0]])))
    lengths = (edges[1::2] - edges[::2])[:-1]  # the last run may be cut off by the end
    sd = np.sqrt(1 - 1 / m) * m
    assert len(lengths) > 2000
    assert abs(lengths.mean() - m) <= SD * sd / np.sqrt(len(lengths)), lengths.mean()
    frac_one = np.mean(lengths == 1)  # P(length = 1) = 1/m
    assert abs(frac_one - 1 / m) <= SD * np.sqrt((1 / m) * (1 - 1 / m) / len(lengths))


# ----------------------------------------------------------------------------- batching


def _assert_vmap_equals_loop(fn, *batched_args):
    """jit(vmap(fn)) over the leading axis equals jit(fn) applied to each element in turn."""
    batched = jax.jit(jax.vmap(fn))(*batched_args)
    single = jax.jit(fn)
    n = jax.tree.leaves(batched_args)[0].shape[0]
    for i in range(n):
        one = single(*jax.tree.map(lambda v, i=i: v[i], batched_args))
        jax.tree.map(np.testing.assert_array_equal, jax.tree.map(lambda v, i=i: v[i], batched), one)


N_BATCH = 6
BATCH_KEYS = jax.random.split(jax.random.key(9), N_BATCH)
BATCH_Z = jax.random.normal(jax.random.key(10), (N_BATCH, 3)) * 0.3
BATCH_CURRENT = jnp.arange(N_BATCH, dtype=jnp.int32) % 3


def test_vmap_equals_loop_switch():
    _assert_vmap_equals_loop(
        lambda key, c, z: behavior.switch(key, c, z, tau=0.2), BATCH_KEYS, BATCH_CURRENT, BATCH_Z
    )


def test_vmap_equals_loop_curious():
    states = behavior.CuriousState(
        policy=BATCH_CURRENT, steps=jnp.array([0, 3, 3, 5, 5, 1], jnp.int32)
    )
    _assert_vmap_equals_loop(
        lambda key, state, z: behavior.curious_step(key, state, z, PI, tau=0.2, k=3, epsilon=0.1),
        BATCH_KEYS,
        states,
        BATCH_Z,
    )


def test_vmap_equals_loop_nonreactive():
    states = behavior.NonReactiveState(
        mode=jnp.array([0, 1, 2, 2, 0, 1], jnp.int32),
        turn=jnp.array([CW, CW, CCW, CW, CCW, CW], jnp.int32),
        steps_left=jnp.array([0, 0, 3, 1, 0, 0], jnp.int32),
    )
    bumps = jnp.array([[0, 0], [1, 0], [0, 0], [0, 0], [1, 1], [0, 0]], bool)
    _assert_vmap_equals_loop(
        lambda key, state, bump: behavior.nonreactive_step(
            key, state, bump, p_rotate=0.5, mean_rotate_steps=2.0
        ),
        BATCH_KEYS,
        states,
        bumps,
    )


def test_second_call_with_new_values_compiles_nothing():
    switch = jax.jit(lambda key, c, z, tau: behavior.switch(key, c, z, tau=tau))
    curious = jax.jit(
        lambda key, s, z, tau, k, eps: behavior.curious_step(
            key, s, z, PI, tau=tau, k=k, epsilon=eps
        )
    )
    nonreactive = jax.jit(
        lambda key, s, bump, p, m, n: behavior.nonreactive_step(
            key, s, bump, p_rotate=p, mean_rotate_steps=m, turn_steps=n
        )
    )
    for seed, tau in [(0, 0.2), (1, 0.5)]:
        key = jax.random.key(seed)
        switch(key, jnp.int32(seed), jnp.array([0.1, 0.3, 0.0]), jnp.float32(tau))
        curious(
            key,
            behavior.CuriousState(jnp.int32(seed), jnp.int32(4 * seed)),
            jnp.array([0.1, tau, 0.0]),
            jnp.float32(tau),
            jnp.int32(3 + seed),
            jnp.float32(tau / 2),
        )
        nonreactive(
            key,
            nr_state(M_TURN, CW, seed),
            jnp.array([seed == 1, False]),
            jnp.float32(tau / 10),
            jnp.float32(10.0 + seed),
            jnp.int32(4 + seed),
        )
    assert switch._cache_size() == curious._cache_size() == nonreactive._cache_size() == 1


# ----------------------------------------------------------------------------- bad inputs


def test_bad_inputs_raise_value_errors_naming_the_argument():
    key = jax.random.key(0)
    z = jnp.zeros(3)
    cases = [
        ("z", lambda: behavior.switch(key, 0, jnp.zeros((2, 3)), tau=0.2)),
        ("z", lambda: behavior.switch(key, 0, jnp.zeros(0), tau=0.2)),
        ("tau", lambda: behavior.switch(key, 0, z, tau=np.nan)),
        ("tau", lambda: behavior.switch(key, 0, z, tau=np.inf)),
        ("tau", lambda: behavior.switch(key, 0, z, tau=jnp.zeros(2))),
        ("current", lambda: behavior.switch(key, 3, z, tau=0.2)),
        ("current", lambda: behavior.switch(key, -1, z, tau=0.2)),
        ("action", lambda: behavior.one_hot(5)),
        ("num_actions", lambda: behavior.one_hot(0, 0)),
        ("epsilon", lambda: behavior.epsilon_soft(jnp.ones(5) / 5, 1.5)),
        ("epsilon", lambda: behavior.epsilon_soft(jnp.ones(5) / 5, -0.1)),
        ("probs", lambda: behavior.epsilon_soft(jnp.ones((1, 5)), 0.1)),
        ("policy", lambda: behavior.curious_init(-1)),
        ("pi", lambda: behavior.curious_step(key, behavior.curious_init(), z, PI[0], tau=0.2, k=3)),
        ("pi", lambda: behavior.curious_step(key, behavior.curious_init(), z, -PI, tau=0.2, k=3)),
        ("z", lambda: behavior.curious_step(key, behavior.curious_init(), z[:2], PI, tau=0.2, k=3)),
        ("k", lambda: behavior.curious_step(key, behavior.curious_init(), z, PI, tau=0.2, k=0)),
        (
            "tau",
            lambda: behavior.curious_step(key, behavior.curious_init(), z, PI, tau=np.nan, k=3),
        ),
        (
            "epsilon",
            lambda: behavior.curious_step(
                key, behavior.curious_init(), z, PI, tau=0.2, k=3, epsilon=2
            ),
        ),
        (
            "state.policy",
            lambda: behavior.curious_step(key, behavior.curious_init(3), z, PI, tau=0.2, k=3),
        ),
        ("bump", lambda: nr_step(behavior.nonreactive_init(), jnp.zeros(3, bool))),
        ("p_rotate", lambda: nr_step(behavior.nonreactive_init(), NO_BUMP, p_rotate=1.5)),
        ("p_rotate", lambda: nr_step(behavior.nonreactive_init(), NO_BUMP, p_rotate=np.nan)),
        (
            "mean_rotate_steps",
            lambda: nr_step(behavior.nonreactive_init(), NO_BUMP, mean_rotate_steps=0.5),
        ),
        ("turn_steps", lambda: nr_step(behavior.nonreactive_init(), NO_BUMP, turn_steps=0)),
    ]
    for name, call in cases:
        with pytest.raises(ValueError, match=rf"^{re.escape(name)}\b"):
            call()


def test_nonreactive_epsilon_soft_covers_every_action():
    eps = 0.1

    def run(key, epsilon=None):
        extra = {} if epsilon is None else {"epsilon": epsilon}

        def step(state, inputs):
            k, bump = inputs
            state, out = behavior.nonreactive_step(
                k, state, bump, p_rotate=0.05, mean_rotate_steps=5.0, turn_steps=3, **extra
            )
            return state, out

        keys = jax.random.split(key, 3000)
        bumps = jax.random.bernoulli(jax.random.key(7), 0.05, (3000, 2))
        return jax.lax.scan(step, behavior.nonreactive_init(), (keys, bumps))[1]

    soft = jax.jit(run)(jax.random.key(1), eps)
    probs, mu, action = np.asarray(soft.probs), np.asarray(soft.mu), np.asarray(soft.action)
    np.testing.assert_allclose(mu, probs[np.arange(len(action)), action])
    assert probs.min() >= eps / behavior.NUM_ACTIONS - 1e-7
    assert set(np.unique(action)) == set(range(behavior.NUM_ACTIONS))
    # ε = 0 is the default, the paper's behaviour, which never reverses or stops
    zero = jax.jit(run)(jax.random.key(1), 0.0)
    default = jax.jit(run)(jax.random.key(1))
    np.testing.assert_array_equal(zero.action, default.action)
    np.testing.assert_array_equal(zero.probs, default.probs)
    used = [behavior.FORWARD, behavior.ROTATE_CW, behavior.ROTATE_CCW]
    assert np.all(np.isin(np.asarray(default.action), used))


def test_k_must_be_whole():
    with pytest.raises(ValueError, match="k must be a whole number"):
        behavior.curious_step(
            jax.random.key(0), behavior.curious_init(), jnp.zeros(2), jnp.eye(5)[:2], tau=0.2, k=2.5
        )


# ------------------------------------------------------------- the timed non-reactive behaviour


def _timed_run(seed, steps=20_000, bump_rate=0.0):
    def step(state, inputs):
        k, bump = inputs
        state, out = behavior.timed_nonreactive_step(
            k, state, bump, mean_forward_steps=50.0, mean_rotate_steps=20.0, turn_steps=7
        )
        return state, (state, out)

    keys = jax.random.split(jax.random.key(seed), steps)
    bumps = jax.random.bernoulli(jax.random.key(seed + 1), bump_rate, (steps, 2))
    return jax.jit(lambda k, b: jax.lax.scan(step, behavior.nonreactive_init(), (k, b))[1])(
        keys, bumps
    )


def _runs(flags):
    """Lengths of the runs of True in a 1-D bool array."""
    edges = np.diff(np.concatenate([[0], flags.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def test_timed_nonreactive_acts_with_certainty_and_the_drawn_lengths():
    _, out = _timed_run(0)
    action, mu, probs = (np.asarray(v) for v in (out.action, out.mu, out.probs))
    np.testing.assert_array_equal(mu, 1.0)  # no bumps: every action is certain
    np.testing.assert_array_equal(mu, probs[np.arange(len(action)), action])
    assert set(np.unique(action)) == {behavior.FORWARD, behavior.ROTATE_CCW}
    forward = _runs(action == behavior.FORWARD)[1:-1]  # whole runs only
    rotate = _runs(action == behavior.ROTATE_CCW)[1:-1]
    # geometric lengths: mean m, sd √(m(m−1)); 5 standard errors
    for lengths, m in ((forward, 50.0), (rotate, 20.0)):
        se = np.sqrt(m * (m - 1) / len(lengths))
        assert abs(lengths.mean() - m) < 5 * se, (lengths.mean(), m)


def test_timed_nonreactive_turns_away_from_bumps():
    state = behavior.nonreactive_init()
    key = jax.random.key(3)
    for bump, turn in (([True, False], behavior.ROTATE_CW), ([False, True], behavior.ROTATE_CCW)):
        s, out = behavior.timed_nonreactive_step(key, state, jnp.array(bump), turn_steps=3)
        assert int(out.action) == turn and float(out.mu) == 1.0
        for _ in range(3):  # keeps turning for turn_steps more steps without a bump
            s, out = behavior.timed_nonreactive_step(
                key, s, jnp.array([False, False]), turn_steps=3
            )
            assert int(out.action) == turn
        s, out = behavior.timed_nonreactive_step(key, s, jnp.array([False, False]), turn_steps=3)
        assert int(out.action) == behavior.FORWARD
    # both sides: a fair coin, and μ says so
    _, out = behavior.timed_nonreactive_step(key, state, jnp.array([True, True]))
    assert float(out.mu) == 0.5 and int(out.action) in (behavior.ROTATE_CW, behavior.ROTATE_CCW)


def test_timed_nonreactive_mu_matches_probs_with_bumps():
    _, out = _timed_run(5, steps=5000, bump_rate=0.05)
    action, mu, probs = (np.asarray(v) for v in (out.action, out.mu, out.probs))
    np.testing.assert_array_equal(mu, probs[np.arange(len(action)), action])
    assert set(np.unique(mu)) <= {0.5, 1.0}
