"""Learning progress of an off-policy learner: RUPEE and the online MSPBE estimate.

Both come from one exponentially weighted average ⟨δe⟩ of the GTD(λ) update direction and the
learner's secondary weights h, which GTD(λ) keeps as its estimate of E[xxᵀ]⁻¹E[δe]:

    MSPBE(w) = E[δe]ᵀ E[xxᵀ]⁻¹ E[δe]  ≈  ⟨δe⟩ᵀh         RUPEE = √|hᵀ⟨δe⟩|

Example:
    >>> import jax.numpy as jnp
    >>> from curio.core import progress
    >>> p = progress.init(3)
    >>> p, info = progress.update(p, delta=2.0, e=jnp.ones(3), h=jnp.full(3, 0.5))
    >>> round(float(info.mspbe), 6), round(float(info.rupee), 6)
    (3.0, 1.732051)
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from curio.core._checks import check_range, check_scalar, check_shape, check_size

__all__ = ["ProgressInfo", "ProgressState", "init", "update"]


class ProgressState(NamedTuple):
    """The running average behind RUPEE.

    Attributes:
      dex: ⟨δe⟩, the bias-corrected exponentially weighted average of δₜeₜ, [n].
      weight: uₜ, the weight the average has gathered so far, used to remove the bias of a zero
        start, [].
    """

    dex: jax.Array
    weight: jax.Array


class ProgressInfo(NamedTuple):
    """Learning progress after one step.

    Attributes:
      rupee: √|hᵀ⟨δe⟩|, the recent unsigned projected error estimate, [].
      mspbe: ⟨δe⟩ᵀh, the online estimate of the mean squared projected Bellman error, [].
    """

    rupee: jax.Array
    mspbe: jax.Array


def init(num_features: int, dtype=jnp.float32) -> ProgressState:
    """A zero average for a learner with `num_features` features.

    Args:
      num_features: length n of the learner's feature vector, a positive int.
      dtype: floating dtype of the state.

    Returns:
      ProgressState(dex=zeros [n], weight=0).
    """
    num_features = check_size("num_features", num_features)
    return ProgressState(dex=jnp.zeros((num_features,), dtype), weight=jnp.zeros((), dtype))


def update(state: ProgressState, *, delta, e, h, decay=0.001) -> tuple[ProgressState, ProgressInfo]:
    """Fold δₜeₜ into ⟨δe⟩ and return RUPEE and the MSPBE estimate:

        uₜ    = (1 − β₀) uₜ₋₁ + β₀            (u₀ = 0)
        βₜ    = β₀ / uₜ
        ⟨δe⟩ₜ = (1 − βₜ) ⟨δe⟩ₜ₋₁ + βₜ δₜ eₜ
        MSPBEₜ ≈ ⟨δe⟩ₜᵀ hₜ,   RUPEEₜ = √|hₜᵀ⟨δe⟩ₜ|

    Args:
      state: ProgressState, dex [n].
      delta: the TD error δₜ of the step, [].
      e: the trace eₜ used in that step, [n].
      h: the secondary weights, [n]; pass the learner's h after its update.
      decay: β₀ in (0, 1], the averaging rate (1/β₀ steps of memory).

    Returns:
      (new state, ProgressInfo(rupee [], mspbe [])).

    Note:
      White (2015) learns a separate ĥ for RUPEE with its own step size, so that the estimate
      does not depend on how GTD(λ) tunes β. curio passes the learner's own h (the quantity ĥ
      estimates) to save a vector per learner; any other h can be passed instead. The
      bias-corrected average (uₜ) is the unbiased constant-step-size trick of Sutton & Barto
      (2018, Exercise 2.7), as White uses it. β₀ = 0.001 is curio's default, not the paper's.

    References:
      White, "Developing a predictive approach to knowledge", PhD thesis, University of Alberta,
      2015, §6 (RUPEE).
      Sutton, Maei, Precup, Bhatnagar, Silver, Szepesvári & Wiewiora, "Fast gradient-descent
      methods for temporal-difference learning with linear function approximation", 2009
      (MSPBE = E[δφ]ᵀE[φφᵀ]⁻¹E[δφ]).
    """
    check_scalar("delta", delta)
    n = jnp.shape(state.dex)
    check_shape("e", e, n, "the shape of state.dex")
    check_shape("h", h, n, "the shape of state.dex")
    check_range("decay", decay, 0.0, 1.0, closed_low=False)
    dtype = state.dex.dtype
    delta, e, h = jnp.asarray(delta, dtype), jnp.asarray(e, dtype), jnp.asarray(h, dtype)
    decay = jnp.asarray(decay, dtype)
    weight = (1 - decay) * state.weight + decay
    rate = decay / weight
    dex = (1 - rate) * state.dex + rate * delta * e
    mspbe = jnp.dot(dex, h)
    return ProgressState(dex=dex, weight=weight), ProgressInfo(
        rupee=jnp.sqrt(jnp.abs(mspbe)), mspbe=mspbe
    )
