"""Surprise: the exponentially weighted mean of a TD error over its exponentially weighted spread.

Example:
    >>> import jax.numpy as jnp
    >>> from curio.core import surprise
    >>> s = surprise.init((2,))
    >>> for _ in range(3):
    ...     s, z = surprise.update(s, jnp.array([1.0, -1.0]))
    >>> bool(z[0] > 0 > z[1])
    True
"""

from __future__ import annotations

import operator
from typing import NamedTuple

import jax
import jax.numpy as jnp

from curio.core._checks import check_range, check_shape

__all__ = ["SurpriseState", "init", "update"]


class SurpriseState(NamedTuple):
    """Exponentially weighted moments of each learner's TD error.

    Attributes:
      mean: EW mean of δ, [*shape].
      var: EW variance of δ, [*shape].
    """

    mean: jax.Array
    var: jax.Array


def init(shape, dtype=jnp.float32) -> SurpriseState:
    """Zero moments for TD errors of the given shape.

    Args:
      shape: the shape of δ: () for one learner, (num_gvfs,) for many; an int n means (n,).
      dtype: floating dtype of the state.

    Returns:
      SurpriseState(mean, var), zeros of that shape.
    """
    try:
        shape = (
            (operator.index(shape),)
            if not isinstance(shape, tuple | list)
            else tuple(operator.index(d) for d in shape)
        )
    except TypeError:
        raise ValueError(f"shape must be a tuple of non-negative ints, got {shape!r}") from None
    if any(d < 0 for d in shape):
        raise ValueError(f"shape must be a tuple of non-negative ints, got {shape!r}")
    return SurpriseState(mean=jnp.zeros(shape, dtype), var=jnp.zeros(shape, dtype))


def update(
    state: SurpriseState, delta, *, decay=0.01, eps=1e-8, unsigned: bool = False
) -> tuple[SurpriseState, jax.Array]:
    """Update the moments with a new TD error and return the surprise Z (Equation 1):

        d    = δₜ − δ̄ₜ₋₁
        δ̄ₜ   = δ̄ₜ₋₁ + κ d
        varₜ = (1 − κ) (varₜ₋₁ + κ d²)
        Zₜ   = δ̄ₜ / √(varₜ + ε)

    with κ the decay rate. `unsigned=True` returns |Zₜ|, White's "unexpected demon error" (UDE),
    which is surprised by errors of either sign.

    Args:
      state: SurpriseState, each [*shape].
      delta: the TD errors δₜ, [*shape].
      decay: κ in (0, 1]; the paper uses 0.01 (an averaging window of about 100 steps).
      eps: ε ≥ 0 keeping Z finite while the variance is 0.
      unsigned: return |Z| instead of Z (static).

    Returns:
      (new state, Zₜ [*shape]).

    Note:
      The variance recursion is the exponentially weighted form of Welford's update (Finch,
      "Incremental calculation of weighted mean and variance", 2009, Eq. 143), so Z needs no
      window of past errors. Z is computed from the updated moments.

    References:
      White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, Eq. 1.
      White, "Developing a predictive approach to knowledge", PhD thesis, 2015, §8 (UDE).
    """
    check_shape("delta", delta, jnp.shape(state.mean), "the shape of the surprise state")
    check_range("decay", decay, 0.0, 1.0, closed_low=False)
    check_range("eps", eps, 0.0)
    dtype = state.mean.dtype
    delta = jnp.asarray(delta, dtype)
    decay, eps = jnp.asarray(decay, dtype), jnp.asarray(eps, dtype)
    diff = delta - state.mean
    mean = state.mean + decay * diff
    var = (1 - decay) * (state.var + decay * jnp.square(diff))
    z = mean / jnp.sqrt(var + eps)
    return SurpriseState(mean=mean, var=var), jnp.abs(z) if unsigned else z
