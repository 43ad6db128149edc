"""GTD(λ): off-policy gradient temporal-difference learning of one general value function.

One learner, one stream of experience; many learners are `jax.vmap(update)`.

Example:
    >>> import jax.numpy as jnp
    >>> from curio.core import gtd
    >>> state = gtd.init(4)
    >>> x, x_next = jnp.array([1.0, 0, 0, 0]), jnp.array([0, 1.0, 0, 0])
    >>> state, delta = gtd.update(state, x=x, x_next=x_next, cumulant=1.0, gamma=0.9,
    ...                           gamma_next=0.9, rho=1.0, alpha=0.1, beta=0.01, lam=0.9)
    >>> float(delta)
    1.0
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from curio.core._checks import check_learner_state, check_size, check_transition

__all__ = ["GTDState", "init", "update"]


class GTDState(NamedTuple):
    """The state of one GTD(λ) learner.

    Attributes:
      w: primary weights, the prediction is wᵀx, [n].
      h: secondary weights, an estimate of E[xxᵀ]⁻¹E[δe], [n].
      e: eligibility trace, [n].
    """

    w: jax.Array
    h: jax.Array
    e: jax.Array


def init(num_features: int, dtype=jnp.float32) -> GTDState:
    """All-zero weights and trace for `num_features` features.

    Args:
      num_features: length n of the feature vector, a positive int.
      dtype: floating dtype of the state (float32 by default; float64 needs `jax_enable_x64`).

    Returns:
      GTDState(w, h, e), each zeros of shape [n].
    """
    num_features = check_size("num_features", num_features)
    # separate buffers, so a caller may donate the state to a jitted update
    return GTDState(*(jnp.zeros((num_features,), dtype) for _ in GTDState._fields))


def update(
    state: GTDState, *, x, x_next, cumulant, gamma, gamma_next, rho, alpha, beta, lam
) -> tuple[GTDState, jax.Array]:
    """One GTD(λ) step on the transition (xₜ, Aₜ, cₜ₊₁, xₜ₊₁).

    All right-hand sides use the old w and h; e·h uses the new trace:

        eₜ   = ρₜ (xₜ + γₜ λ eₜ₋₁)
        δₜ   = cₜ₊₁ + γₜ₊₁ wₜᵀxₜ₊₁ − wₜᵀxₜ
        wₜ₊₁ = wₜ + α (δₜ eₜ − γₜ₊₁ (1 − λ) (eₜᵀhₜ) xₜ₊₁)
        hₜ₊₁ = hₜ + β (δₜ eₜ − (xₜᵀhₜ) xₜ)

    with γₜ = γ(xₜ), γₜ₊₁ = γ(xₜ₊₁) and ρₜ = π(Aₜ|xₜ)/μ(Aₜ|xₜ).

    Args:
      state: GTDState of the learner, each [n].
      x: features at t, [n].
      x_next: features at t+1, [n].
      cumulant: the pseudo-reward cₜ₊₁ = r(xₜ₊₁), [].
      gamma: γ(xₜ), the discount of the state the trace decays from, [] in [0, 1].
      gamma_next: γ(xₜ₊₁), [] in [0, 1]; 0 ends the prediction (an episode boundary).
      rho: importance-sampling ratio π(Aₜ|xₜ)/μ(Aₜ|xₜ) of the action taken, [] ≥ 0.
      alpha: step size of w, [] ≥ 0, used as given.
      beta: step size of h, [] ≥ 0, used as given.
      lam: trace-decay λ, [] in [0, 1].

    Returns:
      (new state, δₜ []), the TD error computed with the old weights.

    Raises:
      ValueError: at trace time, for a shape that is not [n] or [], or a concrete γ, γₜ₊₁ or λ
        outside [0, 1], or a negative ρ, α or β.

    Note:
      Inputs are cast to the state's dtype so the state keeps its dtype under `lax.scan`.
      `alpha` and `beta` are not divided by the number of active features here: the horde does
      that (the papers give step sizes per unit of feature norm).

    References:
      Maei, "Gradient Temporal-Difference Learning Algorithms", PhD thesis, 2011, §7 (GTD(λ)).
      White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, Background.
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
        beta=beta,
        lam=lam,
    )
    dtype = state.w.dtype
    x, x_next = jnp.asarray(x, dtype), jnp.asarray(x_next, dtype)
    cumulant, gamma, gamma_next, rho, alpha, beta, lam = (
        jnp.asarray(v, dtype) for v in (cumulant, gamma, gamma_next, rho, alpha, beta, lam)
    )
    w, h, e = state
    e = rho * (x + gamma * lam * e)
    delta = cumulant + gamma_next * jnp.dot(w, x_next) - jnp.dot(w, x)
    w_new = w + alpha * (delta * e - gamma_next * (1 - lam) * jnp.dot(e, h) * x_next)
    h_new = h + beta * (delta * e - jnp.dot(x, h) * x)
    return GTDState(w=w_new, h=h_new, e=e), delta
