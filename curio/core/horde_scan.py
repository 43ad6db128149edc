"""A horde over a known stream of experience: `Horde.update` step after step, in fewer operations.

Replaying a log asks for the same GTD(λ) steps as learning on-line, but the whole stream is known
before the first step. `scan` uses that in two ways:

- everything a step needs that does not depend on the learned weights (ρ, γ at both ends, the
  cumulant) is computed for the whole stream at once, outside the sequential loop;
- inside the loop each feature group's vectors w, h, e and ⟨δe⟩ are held as one [4, M, n] array,
  so that a step is one product-and-sum for all of wᵀxₜ, wᵀxₜ₊₁, hᵀxₜ and eₜ₋₁ᵀhₜ (with 0·w
  added to the last, so that it also catches a w that is no longer finite), one computation of
  the scalars of every GVF of every group together, and one pass that rewrites the four vectors;
  the dense row of xₜ₊₁ is built once and kept as the next step's xₜ.

On a CPU a step of a small horde costs what its XLA operations cost, and this form has about 23
of them a step for seed A's two GVFs against 56 for a `lax.scan` of `Horde.update`, about 1.6×
faster (BENCHMARKS.md, "Replay"). The results are `Horde.update`'s to floating-point rounding
(the sums run in another order; the tests hold them to it), with the same treatment of skipped
steps (a NaN μ, a non-finite cumulant) and of divergence. It composes with `jax.jit` and
`jax.vmap` like the update itself.

Example:
    >>> import jax.numpy as jnp, numpy as np
    >>> from curio.core import horde, horde_scan
    >>> spec = horde.HordeSpec(
    ...     signals=("one",), policies=("only",), features={"f": (8, 2)},
    ...     questions=(horde.Question("q", cumulant="one", policy="only", features="f",
    ...                               gamma=0.9),))
    >>> h = horde.Horde(spec)
    >>> T = 64
    >>> stream = dict(x={"f": jnp.asarray(np.arange(2 * (T + 1)).reshape(T + 1, 2) % 8)},
    ...               signals=jnp.ones((T + 1, 1)), action=jnp.zeros(T, jnp.int32),
    ...               mu=jnp.ones(T))
    >>> state, delta = horde_scan.scan(h, h.init(), stream, jnp.ones((1, 1)))
    >>> delta.shape
    (64, 1)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from curio.core import engine, gtd, progress, surprise
from curio.core.horde import Horde, HordeState

__all__ = ["joined_params", "knowns", "pack", "scan", "unpack"]


def scan(h: Horde, state: HordeState, stream, pi, *, unroll: int = 4):
    """Advance a horde over the T transitions of a known stream.

    Transition t goes from row t of the stream to row t + 1 with action Aₜ: the same step as
    `Horde.update(x=x[t], x_next=x[t + 1], signals=signals[t], signals_next=signals[t + 1],
    pi=pi, action=action[t], mu=mu[t])`.

    Args:
      h: the horde.
      state: its HordeState.
      stream: dict with `x` (feature group -> int [T + 1, m_g] active indices, each in
        [0, n_g)), `signals` (float [T + 1, S]), `action` (int [T]) and `mu` (float [T]; a NaN
        marks a transition not to learn from, which cuts the traces as `Horde.update` does).
      pi: the target policies' π(·|xₜ): [P, A] constant over the stream, or [T, P, A].
      unroll: steps per iteration of the compiled loop (`lax.scan`'s unroll); with 2 or more
        the packed vectors alternate between two buffers instead of being copied every step.

    Returns:
      (state after the T transitions, δ [T, M] in question order).

    Raises:
      ValueError: the stream's shapes disagree with each other or with the horde. Indices are
        not range-checked here (they may be traced); `curio.experiments.replay` checks a log's.
    """
    action = jnp.asarray(stream["action"], jnp.int32)
    steps = action.shape[0]
    if action.ndim != 1 or steps < 1:
        raise ValueError(f"stream['action']: expected shape (T,) with T >= 1, got {action.shape}")
    for g in h.groups:
        rows = stream["x"][g.name]
        if rows.shape != (steps + 1, g.num_active):
            raise ValueError(
                f"stream['x'][{g.name!r}]: expected shape ({steps + 1}, {g.num_active}), one row "
                f"more than the {steps} transitions, got {rows.shape}"
            )
    num_signals = len(h.spec.signals)
    if stream["signals"].shape != (steps + 1, num_signals):
        raise ValueError(
            f"stream['signals']: expected shape ({steps + 1}, {num_signals}), got "
            f"{stream['signals'].shape}"
        )
    if stream["mu"].shape != (steps,):
        raise ValueError(f"stream['mu']: expected shape ({steps},), got {stream['mu'].shape}")
    num_policies = len(h.spec.policies)
    if (
        jnp.ndim(pi) not in (2, 3)
        or jnp.shape(pi)[-2] != num_policies
        or (jnp.ndim(pi) == 3 and jnp.shape(pi)[0] != steps)
    ):
        raise ValueError(
            f"pi: expected shape ({num_policies}, A) or ({steps}, {num_policies}, A), one row "
            f"π(·|xₜ) per target policy {h.spec.policies}, got {jnp.shape(pi)}"
        )

    groups = state.groups
    dtype = groups[0].learner.w.dtype
    if any(gs.learner.w.dtype != dtype for gs in groups):
        raise ValueError("state: every feature group must have the same dtype")

    params = joined_params(state)
    bounds = np.cumsum([0] + [gs.learner.w.shape[0] for gs in groups])
    # unsigned indices: the scatter needs no wrapping of negative ones
    rows = [jnp.asarray(stream["x"][g.name]).astype(jnp.uint32) for g in h.groups]
    packed = [pack(gs, jnp.stack) for gs in groups]
    carry = (
        tuple(vectors for vectors, _ in packed),
        tuple(_row(r[0], g.num_features, dtype) for r, g in zip(rows, h.groups, strict=True)),
        jnp.concatenate([scalars for _, scalars in packed], axis=1),
        jnp.concatenate([gs.diverged for gs in groups]),
    )
    xs = (tuple(r[1:] for r in rows), knowns(params, stream, pi, action, dtype))

    def step(c, inputs):
        vectors, x, scalars, diverged = c
        idx_next, known = inputs
        x_next = tuple(_row(i, v.shape[-1], dtype) for i, v in zip(idx_next, vectors, strict=True))
        sums = jnp.concatenate(
            [_sums(v, a, b) for v, a, b in zip(vectors, x, x_next, strict=True)], axis=1
        )
        coefs, scalars, diverged, delta = _scalars(sums, known, scalars, diverged, params, h.spec)
        vectors = tuple(
            _vectors(v, a, b, coefs[:, lo:hi])
            for v, a, b, lo, hi in zip(vectors, x, x_next, bounds[:-1], bounds[1:], strict=True)
        )
        return (vectors, x_next, scalars, diverged), delta

    carry, delta = jax.lax.scan(step, carry, xs, unroll=max(1, min(unroll, steps)))
    vectors, _, scalars, diverged = carry
    new = tuple(
        unpack(gs, v, scalars[:, lo:hi], diverged[lo:hi])
        for v, gs, lo, hi in zip(vectors, groups, bounds[:-1], bounds[1:], strict=True)
    )
    return HordeState(groups=new), delta[:, h.inverse]


# The packed layout of a feature group's state, which `scan` and the compiled replay loop
# (`curio.core.horde_compiled`) both step: vectors [4, M, n] = (w, h, e, ⟨δe⟩) and
# scalars [3, M] = (δ̄, var[δ], the progress weight).


def pack(gs, stack):
    """A group's (vectors, scalars), stacked with `stack` (`jnp.stack`, or `np.stack` for
    arrays the compiled loop writes in place)."""
    vectors = stack([gs.learner.w, gs.learner.h, gs.learner.e, gs.progress.dex])
    return vectors, stack([gs.surprise.mean, gs.surprise.var, gs.progress.weight])


def unpack(gs, vectors, scalars, diverged):
    """The group state `gs` with the packed vectors, scalars and diverged flags put back."""
    return gs._replace(
        learner=gtd.GTDState(w=vectors[0], h=vectors[1], e=vectors[2]),
        surprise=surprise.SurpriseState(mean=scalars[0], var=scalars[1]),
        progress=progress.ProgressState(dex=vectors[3], weight=scalars[2]),
        diverged=diverged,
    )


def joined_params(state: HordeState):
    """Every GVF's parameters (α, β, λ, γ, cumulant, policy ...), in group order."""
    return jax.tree.map(lambda *a: jnp.concatenate(a), *[gs.params for gs in state.groups])


def knowns(params, stream, pi, action, dtype):
    """[T, 4, M]: ρ, γₜ, γₜ₊₁ and the cumulant of every step, none of which depends on w."""
    signals = jnp.asarray(stream["signals"], dtype)
    mu = jnp.asarray(stream["mu"], dtype)
    pi = jnp.asarray(pi, dtype)
    if pi.ndim == 2:
        pi_a = pi[:, action].T  # [T, P]
    else:
        pi_a = jnp.take_along_axis(pi, action[:, None, None], axis=2)[:, :, 0]
    rho = pi_a[:, params.policy] / mu[:, None]
    gamma = jax.vmap(lambda s: engine.terminated_gamma(params, s))(signals)  # [T + 1, M]
    cumulant = signals[1:, params.cumulant]
    return jnp.stack([rho, gamma[:-1], gamma[1:], cumulant], axis=1)


def _row(idx, n, dtype):
    """The dense [1, n] counts of active indices (a repeated index counts twice)."""
    return jnp.zeros((1, n), dtype).at[0, idx].add(1, mode="promise_in_bounds")


def _sums(vectors, x, x_next):
    """[4, M]: wᵀxₜ, wᵀxₜ₊₁, hᵀxₜ and eₜ₋₁ᵀhₜ in one pass. The products with x count only the
    active features, as gathers would (an infinite weight elsewhere is not ∞·0 = NaN there), and
    the 0·w term makes the last non-finite when w is, so a state that overflowed on an earlier
    step is caught by it alone."""
    w, h, e = vectors[0], vectors[1], vectors[2]

    def active(v, row):
        return jnp.where(row > 0, v * row, jnp.zeros_like(v))

    products = [active(w, x), active(w, x_next), active(h, x), e * h + 0 * w]
    return jnp.sum(jnp.stack(products), axis=-1)


def _scalars(sums, known, scalars, diverged, p, spec):
    """Every GVF's scalars of one step, from the sums and the step's knowns: the arithmetic of
    `horde._group_update`. Returns (the vectors' coefficients [8, M], the new [3, M] statistics,
    the diverged flags, δ)."""
    wx, wx_next, xh, e_dot_h = sums[0], sums[1], sums[2], sums[3]
    rho, gamma, gamma_next, cumulant = known[0], known[1], known[2], known[3]
    lam = p.lam
    decay = rho * gamma * lam
    eh = decay * e_dot_h + rho * xh
    delta = cumulant + gamma_next * wx_next - wx

    diverged, skipped, learn = engine.step_flags(diverged, jnp.isfinite(e_dot_h), delta, rho, eh)
    zero = jnp.zeros_like(delta)
    delta_ok = jnp.where(learn, delta, zero)

    mean, var, weight = scalars[0], scalars[1], scalars[2]
    surp, _ = engine.surprise_step(
        surprise.SurpriseState(mean=mean, var=var), delta_ok, learn=learn, rho=rho, spec=spec
    )
    weight_new, rate = engine.progress_rate(weight, learn, decay=spec.progress_decay)

    def coef(value, otherwise=zero):
        return jnp.where(learn, value, otherwise)

    coefs = jnp.stack(
        [
            coef(decay, jnp.where(skipped, zero, zero + 1)),  # e ← a·e + b·xₜ
            coef(rho),
            coef(p.alpha * delta),  # w ← w + c·eₜ + d·xₜ₊₁
            coef(-p.alpha * gamma_next * (1 - lam) * eh),
            coef(p.beta * delta),  # h ← h + f·eₜ + g·xₜ
            coef(-p.beta * xh),
            1 - rate,  # ⟨δe⟩ ← k·⟨δe⟩ + l·eₜ
            rate * delta_ok,
        ]
    )
    return coefs, jnp.stack([surp.mean, surp.var, weight_new]), diverged, delta


def _vectors(vectors, x, x_next, c):
    """w, h, e and ⟨δe⟩ rewritten in one pass, [4, M, n]."""
    w, h, e, dex = vectors[0], vectors[1], vectors[2], vectors[3]
    c = c[:, :, None]
    e_new = c[0] * e + c[1] * x
    return jnp.stack(
        [
            w + c[2] * e_new + c[3] * x_next,
            h + c[4] * e_new + c[5] * x,
            e_new,
            c[6] * dex + c[7] * e_new,
        ]
    )
