"""Off-policy TD(λ): the baseline GTD(λ) is compared against, with the same shape of API.

Example:
    >>> import jax.numpy as jnp
    >>> from curio.core import td
    >>> state = td.init(2)
    >>> state, delta = td.update(state, x=jnp.array([1.0, 0]), x_next=jnp.array([0, 1.0]),
    ...                          cumulant=1.0, gamma=0.9, gamma_next=0.9, rho=1.0,
    ...                          alpha=0.1, lam=0.9)
    >>> state.w.tolist()
    [0.10000000149011612, 0.0]
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from curio.core._checks import check_learner_state, check_size, check_transition

__all__ = ["TDState", "init", "update"]


class TDState(NamedTuple):
    """The state of one TD(λ) learner.

    Attributes:
      w: weights, the prediction is wᵀx, [n].
      e: eligibility trace, [n].
    """

    w: jax.Array
    e: jax.Array


def init(num_features: int, dtype=jnp.float32) -> TDState:
    """All-zero weights and trace for `num_features` features.

    Args:
      num_features: length n of the feature vector, a positive int.
      dtype: floating dtype of the state.

    Returns:
      TDState(w, e), each zeros of shape [n].
    """
    num_features = check_size("num_features", num_features)
    return TDState(*(jnp.zeros((num_features,), dtype) for _ in TDState._fields))


def update(
    state: TDState, *, x, x_next, cumulant, gamma, gamma_next, rho, alpha, lam
) -> tuple[TDState, jax.Array]:
    """One off-policy TD(λ) step with per-decision importance sampling:

        eₜ   = ρₜ (xₜ + γₜ λ eₜ₋₁)
        δₜ   = cₜ₊₁ + γₜ₊₁ wₜᵀxₜ₊₁ − wₜᵀxₜ
        wₜ₊₁ = wₜ + α δₜ eₜ

    This is GTD(λ) with h = 0 and β = 0. Off-policy it can diverge (Baird's counterexample);
    on-policy (ρ = 1) it is the classical accumulating-trace TD(λ).

    Args:
      state: TDState, each [n].
      x: features at t, [n].
      x_next: features at t+1, [n].
      cumulant: cₜ₊₁, [].
      gamma: γ(xₜ), [] in [0, 1].
      gamma_next: γ(xₜ₊₁), [] in [0, 1].
      rho: π(Aₜ|xₜ)/μ(Aₜ|xₜ), [] ≥ 0.
      alpha: step size, [] ≥ 0.
      lam: trace decay λ, [] in [0, 1].

    Returns:
      (new state, δₜ []).

    Raises:
      ValueError: at trace time, as `gtd.update`.

    References:
      Sutton & Barto, "Reinforcement Learning: An Introduction", 2nd ed., 2018, §12.2
      (Eq. 12.5–12.7) and §12.9 (Eq. 12.23, off-policy traces with per-decision ρ).
    """
    check_transition(
        check_learner_state(state),
        x=x,
        x_next=x_next,
        cumulant=cumulant,
        gamma=gamma,
        gamma_next=gamma_next,
        rho=rho,
        alpha=alpha,
        lam=lam,
    )
    dtype = state.w.dtype
    x, x_next = jnp.asarray(x, dtype), jnp.asarray(x_next, dtype)
    cumulant, gamma, gamma_next, rho, alpha, lam = (
        jnp.asarray(v, dtype) for v in (cumulant, gamma, gamma_next, rho, alpha, lam)
    )
    w, e = state
    e = rho * (x + gamma * lam * e)
    delta = cumulant + gamma_next * jnp.dot(w, x_next) - jnp.dot(w, x)
    return TDState(w=w + alpha * delta * e, e=e), delta
