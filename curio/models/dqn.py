"""Deep Q-learning pieces: the Bellman target, the loss on the chosen action, ε-greedy, a step.

With a transition (sₜ, aₜ, rₜ, sₜ₊₁) the target is yₜ = rₜ + γ maxₐ Q̄(sₜ₊₁, a) from a target
network Q̄ (a copy of Q refreshed every `target_period` steps), and the loss is ½(yₜ − Q(sₜ, aₜ))²:
the paper's "target equal to the prediction for all other actions", so only the chosen action's
value moves.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

__all__ = ["DQNState", "epsilon_greedy", "make_step", "q_loss", "refresh_target", "td_target"]


def td_target(reward: jax.Array, q_next: jax.Array, gamma: float) -> jax.Array:
    """yₜ = rₜ + γ maxₐ Q̄(sₜ₊₁, a), with no gradient.

    Args:
      reward: rₜ, [B].
      q_next: Q̄(sₜ₊₁, ·), [B, A].
      gamma: γ.

    References:
      Seed B, section II.B, the Bellman equation and the loss's target.
    """
    return jax.lax.stop_gradient(reward + gamma * jnp.max(q_next, axis=-1))


def q_loss(q: jax.Array, action: jax.Array, target: jax.Array) -> jax.Array:
    """½ mean over the batch of (yₜ − Q(sₜ, aₜ))².

    Args:
      q: Q(sₜ, ·), [B, A].
      action: aₜ, int32 [B].
      target: yₜ, [B].
    """
    chosen = jnp.take_along_axis(q, action[:, None], axis=-1)[:, 0]
    return 0.5 * jnp.mean((target - chosen) ** 2)


def epsilon_greedy(key: jax.Array, q: jax.Array, epsilon) -> jax.Array:
    """argmaxₐ Q(s, a) with probability 1 − ε, otherwise an action drawn uniformly; int32 [B].

    Args:
      key: PRNG key.
      q: [B, A].
      epsilon: ε in [0, 1].
    """
    k_explore, k_action = jax.random.split(key)
    batch, num = q.shape
    explore = jax.random.uniform(k_explore, (batch,)) < epsilon
    random = jax.random.randint(k_action, (batch,), 0, num)
    return jnp.where(explore, random, jnp.argmax(q, axis=-1)).astype(jnp.int32)


def refresh_target(step: jax.Array, params, target, period: int):
    """The target network after update number `step` (counted from 1): a copy of `params`
    every `period` updates, `target` unchanged in between (Mnih et al. 2015's C).

    Both the DQN step of `make_step` and the curious phase's `Learner.train_step` refresh
    their targets with this rule.
    """
    refresh = step % period == 0
    return jax.tree.map(lambda p, t: jnp.where(refresh, p, t), params, target)


class DQNState(NamedTuple):
    """A Q-learner's parameters, its target copy, its optimiser's state and its step count."""

    params: Any
    target: Any
    opt_state: Any
    step: jax.Array  # int32 []


def make_step(
    apply: Callable[[Any, Any], jax.Array],
    tx: optax.GradientTransformation,
    *,
    gamma: float,
    target_period: int,
):
    """A pure DQN step for any Q-function `apply(params, observation) -> [B, A]`.

    Returns `(init(params) -> DQNState, step(state, obs, action, reward, next_obs) ->
    (DQNState, loss))`; `step` refreshes the target after every `target_period` updates.
    """

    def init(params) -> DQNState:
        return DQNState(params=params, target=params, opt_state=tx.init(params), step=jnp.int32(0))

    def step(state: DQNState, obs, action, reward, next_obs):
        target = td_target(reward, apply(state.target, next_obs), gamma)

        def loss_fn(params):
            return q_loss(apply(params, obs), action, target)

        loss, grads = jax.value_and_grad(loss_fn)(state.params)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        count = state.step + 1
        target_params = refresh_target(count, params, state.target, target_period)
        return DQNState(params=params, target=target_params, opt_state=opt_state, step=count), loss

    return init, step
