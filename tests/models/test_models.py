"""Seed B's networks, losses, replay ring, DQN and learner."""

from __future__ import annotations

import tempfile

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax import nnx

from curio.agents.checkpoint import Checkpointer
from curio.models import (
    Autoencoder,
    ForwardModel,
    Learner,
    LearnerConfig,
    QNetwork,
    apply_action,
    dqn,
    replay,
)
from curio.models import reward as rw
from curio.models.imitation import agreement, imitation_loss
from tests.helpers import assert_compiles_once, long_form

# the checks that train for many steps (each a compile of tens of seconds on CI's 2 cores) run
# under `make test-slow`


def _batch(key, b=32, structured=True):
    """Frames with a bright bar whose column moves with the action: learnable structure."""
    k1, k2, k3 = jax.random.split(key, 3)
    col = jax.random.randint(k1, (b,), 4, 56)
    action = jax.random.randint(k2, (b,), 0, 4)
    cols = jnp.arange(64)

    def frame(c):
        img = jnp.where(jnp.abs(cols[None, :] - c) < 4, 220, 40) * jnp.ones((64, 1))
        return img[..., None].astype(jnp.uint8)

    shift = jnp.array([-3, -1, 1, 3])[action]
    speeds = jax.random.uniform(k3, (b, 2), minval=-0.5, maxval=0.5)
    return replay.Batch(
        image=jax.vmap(frame)(col),
        speeds=speeds,
        action=action.astype(jnp.int32),
        next_image=jax.vmap(frame)(col + shift),
        next_speeds=apply_action(speeds, action),
    )


# --- shapes -------------------------------------------------------------------------------------


def _shape(make, method, *args):
    """The output shape of `method(module, *args)`, traced only: no parameters drawn."""
    graph, abstract = nnx.split(nnx.eval_shape(make))
    return jax.eval_shape(lambda st, *a: method(nnx.merge(graph, st), *a), abstract, *args).shape


def test_shapes():
    s = jnp.zeros((3, 64, 64, 1))
    v, z, a = jnp.zeros((3, 2)), jnp.zeros((3, 32)), jnp.zeros(3, jnp.int32)

    def ae():
        return Autoencoder(32, rngs=nnx.Rngs(0))

    assert _shape(ae, lambda m, x: m.encode(x), s) == (3, 32)
    assert _shape(ae, lambda m, x: m(x), s) == (3, 64, 64, 1)
    assert _shape(
        lambda: ForwardModel(32, members=4, rngs=nnx.Rngs(1)), lambda m, *x: m(*x), z, a, v
    ) == (4, 3, 32)
    for speed_input in (True, False):
        make = lambda si=speed_input: QNetwork(speed_input=si, rngs=nnx.Rngs(2))  # noqa: E731
        assert _shape(make, lambda m, *x: m(*x), s, v) == (3, 4)


def test_actions_change_one_wheel_and_clip():
    v = jnp.array([[0.0, 0.0], [0.5, -0.5], [0.2, 0.3], [0.2, 0.3]])
    out = apply_action(v, jnp.array([0, 0, 3, 1]))
    np.testing.assert_allclose(out, [[0.05, 0.0], [0.5, -0.5], [0.2, 0.25], [0.15, 0.3]], atol=1e-6)
    assert float(jnp.min(apply_action(jnp.array([-0.5, -0.5]), jnp.int32(1)))) == -0.5


# --- each loss falls on a fixed batch -----------------------------------------------------------


@long_form
def test_each_loss_falls_on_a_fixed_batch():
    learner = Learner(LearnerConfig(code_size=16, members=2, normalise_reward=False))
    state = learner.init(jax.random.PRNGKey(0))
    batch = _batch(jax.random.PRNGKey(1))
    model_step = jax.jit(learner.model_step)
    imitation_step = jax.jit(learner.imitation_step)
    first = None
    for _ in range(40):
        state, info = model_step(state, batch)
        first = first or info
    assert float(info.ae_loss) < 0.5 * float(first.ae_loss)
    # the forward loss chases a moving code while the encoder learns: with the encoder now
    # held where it is, Adam on the forward model alone must bring it down
    tx = optax.adam(1e-3)

    def fm_loss(fm_params, model=state.model):
        return learner._losses({**model, "fm": fm_params}, batch)[1]

    fm_params, opt = state.model["fm"], tx.init(state.model["fm"])
    grad = jax.jit(jax.value_and_grad(fm_loss))
    fm_losses = []
    for _ in range(200):
        loss, g = grad(fm_params)
        updates, opt = tx.update(g, opt, fm_params)
        fm_params = optax.apply_updates(fm_params, updates)
        fm_losses.append(float(loss))
    assert fm_losses[-1] < 0.6 * fm_losses[0]
    losses = []
    for _ in range(40):
        state, loss = imitation_step(state, batch)
        losses.append(float(loss))
    assert losses[-1] < 0.5 * losses[0]
    # Q-learning with the target network and the curiosity module held fixed (so the rewards
    # too): a regression to fixed targets
    learner_q = Learner(
        LearnerConfig(
            code_size=16, target_period=10**6, normalise_reward=False, model_learning_rate=0.0
        )
    )
    st = learner_q.init(jax.random.PRNGKey(2))
    train = jax.jit(learner_q.train_step)
    q_losses = []
    for i in range(30):
        st, info = train(st, batch, jax.random.PRNGKey(i))
        q_losses.append(float(info.q_loss))
    assert np.mean(q_losses[-5:]) < 0.5 * np.mean(q_losses[:5])


def test_stop_gradient_keeps_the_forward_loss_out_of_the_encoder():
    batch = _batch(jax.random.PRNGKey(1))
    for stop, changes in ((True, False), (False, True)):
        learner = Learner(LearnerConfig(code_size=8, stop_gradient_encoder=stop))
        state = learner.init(jax.random.PRNGKey(0))

        def fm_only(params, learner=learner):
            return learner._losses(params, batch)[1]

        grads = jax.jit(jax.grad(fm_only))(state.model)
        enc = jax.tree.leaves(grads["ae"]["enc"])
        assert any(float(jnp.abs(g).max()) > 0 for g in enc) is changes


def test_rewards_are_recomputed_with_the_current_models():
    learner = Learner(LearnerConfig(code_size=8))
    state = learner.init(jax.random.PRNGKey(0))
    batch = _batch(jax.random.PRNGKey(1))
    reward, model_step = jax.jit(learner.reward), jax.jit(learner.model_step)
    before = reward(state.model, batch)
    for _ in range(5):
        state, _ = model_step(state, batch)
    after = reward(state.model, batch)
    assert before.shape == (32,)
    assert not np.allclose(before, after)


def test_intrinsic_reward_and_disagreement():
    z = jnp.array([[1.0, 2.0]])
    pred = jnp.array([[[1.0, 0.0]], [[3.0, 2.0]]])  # errors 4 and 4
    np.testing.assert_allclose(rw.intrinsic_reward(z, pred, eta=0.5), [0.25 * 4])
    np.testing.assert_allclose(rw.disagreement(pred, eta=2.0), [1.0 + 1.0])


def test_running_std_matches_numpy():
    state = rw.running_std_init(3)
    rewards = np.random.default_rng(0).random((50, 3)).astype(np.float32)
    ret, seen = np.zeros(3), []
    for r in rewards:
        state = rw.running_std_update(state, jnp.asarray(r), gamma=0.9)
        ret = 0.9 * ret + r
        seen.append(ret.copy())
    np.testing.assert_allclose(state.ret, ret, rtol=1e-5)
    np.testing.assert_allclose(state.var, np.var(np.concatenate(seen)), rtol=1e-3)


# --- replay ring --------------------------------------------------------------------------------


def _transitions(values, shape=(2, 2, 1)):
    v = jnp.asarray(values, jnp.int32)
    img = (v[:, None, None, None] * jnp.ones((1, *shape))).astype(jnp.uint8)
    sp = jnp.stack([v, -v], axis=-1).astype(jnp.float32)
    return replay.Batch(image=img, speeds=sp, action=v, next_image=img + 1, next_speeds=sp + 1)


def test_replay_ring_keeps_the_last_n_in_order():
    state = replay.init(5, (2, 2, 1))
    add = jax.jit(replay.add)
    state = add(state, _transitions([1, 2, 3]))
    assert int(state.size) == 3 and int(state.position) == 3
    assert state.data.action.tolist() == [1, 2, 3, 0, 0]
    state = add(state, _transitions([4, 5, 6]))  # wraps: 6 overwrites the oldest, 1
    assert int(state.size) == 5 and int(state.position) == 1
    assert state.data.action.tolist() == [6, 2, 3, 4, 5]
    assert state.data.image[:, 0, 0, 0].tolist() == [6, 2, 3, 4, 5]
    assert state.data.next_speeds[:, 1].tolist() == [-5.0, -1.0, -2.0, -3.0, -4.0]
    big = add(replay.init(3, (2, 2, 1)), _transitions([1, 2, 3, 4, 5, 6, 7]))
    assert sorted(big.data.action.tolist()) == [5, 6, 7]


def test_replay_samples_only_filled_slots_uniformly():
    state = replay.add(replay.init(100, (2, 2, 1)), _transitions([7, 8, 9]))
    batch = jax.jit(replay.sample, static_argnums=2)(jax.random.PRNGKey(0), state, 3000)
    values, counts = np.unique(np.asarray(batch.action), return_counts=True)
    assert values.tolist() == [7, 8, 9]
    assert np.all(np.abs(counts / 3000 - 1 / 3) < 0.04)
    np.testing.assert_array_equal(batch.next_image[:, 0, 0, 0], batch.action + 1)
    with pytest.raises(ValueError, match="capacity"):
        replay.init(0)


# --- DQN on a chain MDP with a computed answer --------------------------------------------------


def _chain_q_star(n, gamma):
    """Exact Q* of a deterministic chain: action 0 left, 1 right; reward 1 for 'right' at the
    right end (where the agent stays), else 0. Solved by value iteration to float64 precision."""
    q = np.zeros((n, 2))
    for _ in range(5000):
        v = q.max(axis=1)
        new = np.empty_like(q)
        for s in range(n):
            left, right = max(s - 1, 0), min(s + 1, n - 1)
            new[s, 0] = 0.0 + gamma * v[left]
            new[s, 1] = (1.0 if s == n - 1 else 0.0) + gamma * v[right]
        q = new
    return q


def test_dqn_reaches_the_optimal_q_values_of_a_chain():
    n, gamma = 5, 0.9
    q_star = _chain_q_star(n, gamma)
    s = np.repeat(np.arange(n), 2)
    a = np.tile([0, 1], n)
    s_next = np.where(a == 0, np.maximum(s - 1, 0), np.minimum(s + 1, n - 1))
    r = ((s == n - 1) & (a == 1)).astype(np.float32)
    eye = jnp.eye(n)

    def apply(params, obs):
        return eye[obs] @ params["w"]

    init, step = dqn.make_step(apply, optax.adam(0.05), gamma=gamma, target_period=20)
    state = init({"w": jnp.zeros((n, 2))})
    step = jax.jit(step)
    rng = np.random.default_rng(0)
    for _ in range(3000):  # minibatches of 32 drawn from the replay of all 10 transitions
        i = rng.integers(0, len(s), 32)
        state, _ = step(
            state, jnp.asarray(s[i]), jnp.asarray(a[i]), jnp.asarray(r[i]), jnp.asarray(s_next[i])
        )
    np.testing.assert_allclose(state.params["w"], q_star, atol=0.02)
    assert np.argmax(np.asarray(state.params["w"]), axis=1).tolist() == [1] * n


def test_td_target_loss_and_epsilon_greedy():
    y = dqn.td_target(jnp.array([1.0, 0.0]), jnp.array([[1.0, 3.0], [-1.0, -2.0]]), 0.5)
    np.testing.assert_allclose(y, [2.5, -0.5])
    q = jnp.array([[0.0, 1.0], [2.0, 0.0]])
    np.testing.assert_allclose(
        dqn.q_loss(q, jnp.array([1, 1]), jnp.array([3.0, 1.0])), 0.5 * (4.0 + 1.0) / 2
    )
    greedy = dqn.epsilon_greedy(jax.random.PRNGKey(0), jnp.tile(q, (500, 1)), 0.0)
    assert greedy.reshape(500, 2).tolist() == [[1, 0]] * 500
    explore = dqn.epsilon_greedy(jax.random.PRNGKey(0), jnp.zeros((4000, 4)).at[:, 2].set(1), 1.0)
    assert abs(float(jnp.mean(explore == 2)) - 0.25) < 0.03


def test_the_target_is_refreshed_every_period_updates():
    params, target = {"w": jnp.ones(2)}, {"w": jnp.zeros(2)}
    got = [float(dqn.refresh_target(jnp.int32(i), params, target, 3)["w"][0]) for i in range(1, 8)]
    assert got == [0, 0, 1, 0, 0, 1, 0]


def test_imitation_targets_and_agreement():
    q = jnp.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.2, 0.9, 0.0]])
    assert float(imitation_loss(q, jnp.array([0, 2]))) == pytest.approx(0.5 * (0.04 + 0.01) / 2)
    assert float(agreement(q, jnp.array([0, 1]))) == 0.5


# --- the learner: one jitted step, dreams, checkpoints ------------------------------------------


def test_train_step_compiles_once_and_dreams_give_a_reward():
    learner = Learner(LearnerConfig(code_size=8, members=3, dream_horizon=3, dream_batch=4))
    state = learner.init(jax.random.PRNGKey(0))
    train = jax.jit(learner.train_step)
    b1, b2 = _batch(jax.random.PRNGKey(1)), _batch(jax.random.PRNGKey(2))
    assert_compiles_once(
        train, ((state, b1, jax.random.PRNGKey(0)), {}), ((state, b2, jax.random.PRNGKey(1)), {})
    )
    new, info = train(state, b1, jax.random.PRNGKey(0))
    assert float(info.dream_reward) > 0 and np.isfinite(float(info.q_loss))
    assert int(new.step) == 1
    with pytest.raises(ValueError, match="ensemble"):
        Learner(LearnerConfig(members=1, dream_horizon=2))


@long_form
def test_target_network_refreshes_every_period():
    learner = Learner(LearnerConfig(code_size=8, target_period=3))
    state = learner.init(jax.random.PRNGKey(0))
    batch = _batch(jax.random.PRNGKey(1))
    train = jax.jit(learner.train_step)
    for i in range(3):
        state, _ = train(state, batch, jax.random.PRNGKey(i))
        same = all(
            bool(jnp.all(a == b))
            for a, b in zip(jax.tree.leaves(state.q), jax.tree.leaves(state.target_q), strict=True)
        )
        assert same is (i == 2)


def test_checkpoints_restore_identical_models():
    learner = Learner(LearnerConfig(code_size=8))
    state = learner.init(jax.random.PRNGKey(0))
    state, _ = jax.jit(learner.model_step)(state, _batch(jax.random.PRNGKey(1)))
    other = learner.init(jax.random.PRNGKey(5))
    with tempfile.TemporaryDirectory() as d, Checkpointer(d) as ckpt:
        ckpt.save(0, state)
        back = ckpt.restore(0, like=other)
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(back), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    batch = _batch(jax.random.PRNGKey(3))
    q_values, reward = jax.jit(learner.q_values), jax.jit(learner.reward)
    np.testing.assert_array_equal(
        q_values(state.q, batch.image, batch.speeds), q_values(back.q, batch.image, batch.speeds)
    )
    np.testing.assert_array_equal(reward(state.model, batch), reward(back.model, batch))


# --- reward variants ----------------------------------------------------------------------------


def _codes(learner, state, images):
    ae = learner.modules(state)[0]
    return ae.encode(images.astype(jnp.float32) / 255.0)


def test_the_reward_variants_by_hand():
    batch = _batch(jax.random.PRNGKey(4), b=4)
    cfg = dict(code_size=8, members=3, eta=2.0)
    # disagreement: η/2 × the members' variance summed over the code
    lrn = Learner(LearnerConfig(reward="disagreement", **cfg))
    st = lrn.init(jax.random.PRNGKey(0))
    ae, fm, _ = lrn.modules(st)
    z = ae.encode(batch.image.astype(jnp.float32) / 255.0)
    pred = fm(z, batch.action, batch.next_speeds)
    want = 1.0 * np.sum(np.var(np.asarray(pred), axis=0), axis=-1)
    np.testing.assert_allclose(lrn.online_reward(st, batch), want, rtol=1e-4)

    # progress: the lagging models' error minus the current ones'; zero when they are the same
    lrn = Learner(LearnerConfig(reward="progress", **cfg))
    st = lrn.init(jax.random.PRNGKey(0))
    np.testing.assert_allclose(lrn.online_reward(st, batch), 0.0, atol=1e-6)
    other = lrn.init(jax.random.PRNGKey(1))
    lagged = st._replace(model_lag=other.model)
    np.testing.assert_allclose(
        lrn.online_reward(lagged, batch),
        lrn.reward(other.model, batch) - lrn.reward(st.model, batch),
        rtol=1e-4,
        atol=1e-6,
    )

    # novelty: η/2 × squared distance to the nearest remembered code; none remembered pays 0
    lrn = Learner(LearnerConfig(reward="novelty", novelty_memory=3, **cfg))
    st = lrn.init(jax.random.PRNGKey(0))
    np.testing.assert_array_equal(lrn.online_reward(st, batch), 0.0)
    two = jax.tree.map(lambda x: x[:2], batch)
    st2 = lrn.remember(st, two)
    assert int(st2.episodic_size) == 2
    r = np.asarray(lrn.online_reward(st2, batch))
    codes = np.asarray(_codes(lrn, st, batch.next_image))
    d2 = ((codes[:, None] - codes[None, :2]) ** 2).sum(-1)
    np.testing.assert_allclose(r, 1.0 * d2.min(-1), rtol=1e-4, atol=1e-6)
    assert r[0] == pytest.approx(0.0, abs=1e-6)  # its own code is remembered
    # a ring of 3: the fourth code overwrites the first; a reset empties it
    st4 = lrn.remember(st2, jax.tree.map(lambda x: x[2:], batch))
    np.testing.assert_allclose(st4.episodic[0], codes[3], rtol=1e-5, atol=1e-6)
    assert int(lrn.forget(st4, jnp.bool_(True)).episodic_size) == 0
    assert int(lrn.forget(st4, jnp.bool_(False)).episodic_size) == 4


def test_bad_reward_names_are_refused():
    with pytest.raises(ValueError, match="reward must be one of"):
        LearnerConfig(reward="surprise")
    with pytest.raises(ValueError, match="needs an ensemble"):
        LearnerConfig(reward="disagreement", members=1)
