"""Imitation pre-training of the Q-network: the paper's targets, 1 for the chosen action, 0 else.

Since the policy is argmaxₐ Q(s, a), a network trained to these targets picks the demonstrator's
action; switching its training to Q-learning afterwards starts the curious phase from the
demonstrator's behaviour. `margin_loss` is DQfD's supervised loss, which curio can keep beside
the Q-loss in the curious phase (`[curiosity] imitation_weight`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["agreement", "imitation_loss", "imitation_targets", "margin_loss"]


def imitation_targets(action: jax.Array, num_actions: int = 4) -> jax.Array:
    """One-hot targets [B, A]: 1 for the demonstrated action, 0 for the others."""
    return jax.nn.one_hot(action, num_actions, dtype=jnp.float32)


def imitation_loss(q: jax.Array, action: jax.Array) -> jax.Array:
    """½ mean over the batch of ‖targets − Q(s, ·)‖², summed over the actions.

    Args:
      q: Q(s, ·), [B, A].
      action: the demonstrated actions, int32 [B].

    References:
      Seed B, section III: "Target action vectors were simply 1 when the user chose that
      action and 0 for all others."
    """
    targets = imitation_targets(action, q.shape[-1])
    return 0.5 * jnp.mean(jnp.sum((targets - q) ** 2, axis=-1))


def agreement(q: jax.Array, action: jax.Array) -> jax.Array:
    """The fraction of states where argmaxₐ Q(s, a) is the demonstrated action, []."""
    return jnp.mean((jnp.argmax(q, axis=-1) == action).astype(jnp.float32))


def margin_loss(q: jax.Array, action: jax.Array, margin: float) -> jax.Array:
    """DQfD's large-margin loss, mean over the batch of maxₐ [Q(s, a) + l(a_E, a)] − Q(s, a_E).

    l(a_E, a) = `margin` for a ≠ a_E and 0 for a = a_E, so the loss is 0 exactly where the
    demonstrated action's value exceeds every other action's by at least the margin, and it
    pushes the others' values down (and a_E's up) elsewhere. It does not set the scale of Q,
    which the Q-loss keeps.

    Args:
      q: Q(s, ·), [B, A].
      action: the demonstrated actions a_E, int32 [B].
      margin: l for a ≠ a_E, ≥ 0.

    References:
      Hester et al., "Deep Q-learning from Demonstrations", AAAI 2018, eq. 3 (J_E).
    """
    num = q.shape[-1]
    l = margin * (1.0 - jax.nn.one_hot(action, num, dtype=q.dtype))
    chosen = jnp.take_along_axis(q, action[:, None], axis=-1)[:, 0]
    return jnp.mean(jnp.max(q + l, axis=-1) - chosen)
