"""curio's worlds for brax's trainers: the observation layout, the rewards, and brax's own PPO
networks, rollout and loss training on the wrapped rooms for a few updates."""

from __future__ import annotations

import doctest
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from curio import envs  # first: it imports brax without MJX's Warp lines


@pytest.fixture(scope="module")
def wrappers():
    """`curio.envs.wrappers`, imported here rather than at the module's top: it imports brax
    (seconds), which only the suite's process that runs this module needs; pytest's doctest
    collection skips the module for the same reason (pyproject.toml), and its examples run in
    `test_the_modules_examples_run`."""
    from curio.envs import wrappers

    return wrappers


@pytest.fixture(scope="module")
def rooms(wrappers):
    env = wrappers.ForBraxTraining(envs.Rooms(fixed_start=True), reward="rooms")
    return env, jax.jit(env.reset), jax.jit(env.step)


def test_the_observation_is_a_state_vector_in_si_units_and_pixels_in_0_1(rooms, wrappers):
    env, _, _ = rooms
    assert env.observation_size == {"state": (10,), "pixels/view": (64, 64, 1)}
    world, action = env.env, jnp.array([0.5, 1.0])

    @jax.jit
    def both(key):  # the wrapped world and the world itself, one compile
        wrapped = env.step(env.reset(key), action)
        inner = world.step(world.reset(key), action * world.body.max_speed)
        return wrapped, inner

    state, inner = both(jax.random.PRNGKey(3))
    o = inner.obs
    expected = np.concatenate(
        [
            np.asarray(o["bump"], np.float32),
            [float(o["wall"]), float(o["distance"]), float(o["angle"])],
            [float(o["current"]) / 1000, float(o["voltage"]) / 1000, float(o["charge"]) / 1000],
            np.asarray(o["velocity"]),
        ]
    )
    np.testing.assert_allclose(state.obs["state"], expected, rtol=1e-5, atol=1e-6)
    assert [n for _, n, _ in wrappers.STATE_FIELDS] == [2, 1, 1, 1, 1, 1, 1, 2]
    np.testing.assert_allclose(state.obs["pixels/view"], np.asarray(o["image"]) / 255.0, atol=1e-6)
    # the action [0.5, 1] is half and full speed
    np.testing.assert_allclose(state.obs["state"][-2:], [0.5 * 0.5, 0.5], atol=1e-6)


def test_the_rooms_reward_pays_each_room_once_and_ends_the_episode_after_the_last(rooms):
    env, reset, step = rooms
    state = reset(jax.random.PRNGKey(0))
    assert float(state.reward) == 0.0 and float(state.done) == 0.0
    x0, y0, x1, y1 = env.env.layout.rooms[2]
    ps = state.pipeline_state
    # the robot set down in the middle of room 2, which it has not entered yet
    inside = ps.replace(pose=jnp.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0]))
    state = state.replace(pipeline_state=inside)
    stop = jnp.zeros(2)
    state = step(state, stop)
    assert (float(state.reward), float(state.done)) == (1.0, 0.0)
    assert float(state.metrics["rooms_entered"]) == 1.0
    state = step(state, stop)
    assert float(state.reward) == 0.0  # already entered
    # every room but 2 entered: entering 2 pays 1 and ends the episode
    others = jnp.arange(6) != 2
    state = state.replace(pipeline_state=inside.replace(rooms_entered=others))
    state = step(state, stop)
    assert (float(state.reward), float(state.done)) == (1.0, 1.0)
    assert float(state.metrics["rooms_entered"]) == 6.0


def test_the_forward_reward_is_the_odometer_and_bad_settings_are_refused(wrappers):
    env = wrappers.ForBraxTraining(envs.Pen(), reward="forward")
    state = jax.jit(env.step)(jax.jit(env.reset)(jax.random.PRNGKey(1)), jnp.array([1.0, 1.0]))
    assert float(state.reward) == pytest.approx(float(state.obs["state"][3]))
    assert float(state.done) == 0.0
    with pytest.raises(ValueError, match="needs a world with rooms"):
        wrappers.ForBraxTraining(envs.Pen(), reward="rooms")
    with pytest.raises(ValueError, match=r"reward must be one of \['forward', 'rooms'\]"):
        wrappers.ForBraxTraining(envs.Pen(), reward="bumps")
    with pytest.raises(TypeError, match="CreateWorld"):
        wrappers.ForBraxTraining(object())


def test_the_modules_examples_run(wrappers):
    # the doctests pytest's collection skips (pyproject.toml), with its option flags
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testmod(wrappers, optionflags=flags, verbose=False)
    assert result.attempted > 0 and result.failed == 0, result


def test_brax_ppo_vision_networks_train_on_the_wrapped_rooms(rooms):
    with jax.numpy_rank_promotion("allow"):  # brax's normaliser broadcasts [envs, n] with [n]
        _train_a_few_updates(rooms[0])


def _train_a_few_updates(env):
    from brax.envs.wrappers import training as brax_training
    from brax.training import acting
    from brax.training.acme import running_statistics, specs
    from brax.training.agents.ppo import losses, networks, networks_vision

    net = networks_vision.make_ppo_networks_vision(
        observation_size=env.observation_size,
        action_size=env.action_size,
        preprocess_observations_fn=running_statistics.normalize,
        policy_obs_key="state",
        value_obs_key="state",
        policy_hidden_layer_sizes=(16,),
        value_hidden_layer_sizes=(16,),
        cnn_output_channels=(4,),
        cnn_kernel_size=(8,),
        cnn_stride=(8,),
    )
    # the flat-state networks take the same observation (they read obs["state"])
    flat = networks.make_ppo_networks(
        env.observation_size,
        env.action_size,
        preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=(8,),
        value_hidden_layer_sizes=(8,),
    )
    k_policy, k_value, k_env, k_roll = jax.random.split(jax.random.PRNGKey(0), 4)
    normalizer = running_statistics.init_state({"state": specs.Array((10,), jnp.float32)})
    # (jitted: run eagerly, every operation of an initialiser compiles on its own)
    params = jax.jit(
        lambda kp, kv: losses.PPONetworkParams(
            policy=net.policy_network.init(kp), value=net.value_network.init(kv)
        )
    )(k_policy, k_value)
    wrapped = brax_training.wrap(env, episode_length=16)  # episodes, vmap, auto-reset
    num_envs, unroll = 2, 4
    env_state = jax.jit(wrapped.reset)(jax.random.split(k_env, num_envs))
    flat_params = jax.jit(flat.policy_network.init)(k_policy)
    logits = jax.jit(flat.policy_network.apply)(normalizer, flat_params, env_state.obs)
    assert logits.shape == (num_envs, 4)  # mean and scale of 2 actions

    make_policy = networks.make_inference_fn(net)
    optimizer = optax.adam(1e-3)
    loss_fn = functools.partial(losses.compute_ppo_loss, ppo_network=net, entropy_cost=1e-2)

    @jax.jit
    def iteration(params, opt_state, env_state, key):
        k_unroll, k_loss = jax.random.split(key)
        policy = make_policy((normalizer, params.policy))
        env_state, data = acting.generate_unroll(
            wrapped, env_state, policy, k_unroll, unroll, extra_fields=("truncation",)
        )
        data = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), data)  # [envs, time, ...]
        (loss, _), grads = jax.value_and_grad(loss_fn, has_aux=True)(
            params, normalizer, data, k_loss
        )
        updates, opt_state = optimizer.update(grads, opt_state)
        return optax.apply_updates(params, updates), opt_state, env_state, loss, data

    opt_state = optimizer.init(params)
    start = params
    losses_seen = []
    for i in range(3):
        params, opt_state, env_state, loss, data = iteration(
            params, opt_state, env_state, jax.random.fold_in(k_roll, i)
        )
        losses_seen.append(float(loss))
    assert np.all(np.isfinite(losses_seen))
    assert data.observation["pixels/view"].shape == (num_envs, unroll, 64, 64, 1)
    assert np.all(np.abs(np.asarray(data.action)) <= 1.0)  # tanh-normal actions
    moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), params, start)
    assert max(jax.tree.leaves(moved)) > 0.0  # the updates changed the networks
    assert float(env_state.info["steps"].max()) == 3 * unroll  # brax's EpisodeWrapper counts
