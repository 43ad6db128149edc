"""What every horde engine is, and the rules they all share.

A horde engine advances many GVFs by one GTD(λ) step on one transition: `Horde` (the plain
batched form), `FastHorde` (deferred updates for wide hordes), `horde_scan.scan` (a known
stream, for replay) and `horde_compiled.run` (the same, a Numba loop) each do their own
arithmetic for speed, and each is tested against
`gtd.update` (the contract). What decides *which* steps count and *what* a learner reports is
not arithmetic an engine may choose, so it is written once, here, and every engine calls it:

- `terminated_gamma`: γ is 0 at a state where the GVF's terminal signal is non-zero;
- `step_flags`: a learner whose state is no longer finite has `diverged`, for good; a step whose
  δ, ρ or eₜᵀhₜ is not finite while the state is (a NaN sensor reading, a μ of 0) is `skipped`;
  every other step is learned from;
- `surprise_step`: only learned steps move the surprise statistics (and, with
  `surprise_on_policy`, only those with ρ > 0); a step that does not count reports the Z its
  statistics give;
- `progress_rate`: RUPEE's bias-corrected averaging rate, advanced on learned steps only;
- `report`: a diverged learner reports NaN for Z, RUPEE and the MSPBE.

The Numba loop cannot call JAX, so it writes these rules out in its own scalar form; the
engine-parametrised tests of `tests/core/test_horde_scan.py` hold it to them (a NaN μ, a
diverged learner, an overflow).

`Engine` is the protocol the engines' classes follow, so a caller (an agent, a replay, a
benchmark) takes any of them.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable

import jax
import jax.numpy as jnp

from curio.core import surprise

__all__ = [
    "Engine",
    "StepFlags",
    "progress_rate",
    "report",
    "step_flags",
    "surprise_step",
    "terminated_gamma",
]


@runtime_checkable
class Engine(Protocol):
    """A horde engine: a static layout of GVF questions and a jittable step over its state.

    `Horde` and `FastHorde` follow it; their `update` returns a `horde.HordeInfo` whose fields
    are in question order, whatever the engine's internal layout.
    """

    spec: Any  # horde.HordeSpec

    @property
    def num_gvfs(self) -> int: ...

    @property
    def names(self) -> tuple[str, ...]: ...

    def init(self, dtype=jnp.float32) -> Any: ...

    def update(self, state, *, x, x_next, signals, signals_next, pi, action, mu) -> tuple: ...

    def reset(self, state, which) -> Any: ...


class StepFlags(NamedTuple):
    """Which learners take this step, bool [M] each."""

    diverged: jax.Array  # the state is no longer finite (now or before): no step, NaN reports
    skipped: jax.Array  # the state is finite but the step is not: no step, the trace cut
    learn: jax.Array  # neither: the step is taken


def terminated_gamma(params, signals) -> jax.Array:
    """γ per GVF at a state: 0 where the GVF's terminal signal is non-zero, else its γ.

    Args:
      params: the GVFs' `horde.GroupParams` (`gamma` [M], `terminal` [M], −1 for none).
      signals: the signals at that state, [S].
    """
    has_terminal = params.terminal >= 0
    flag = signals[jnp.maximum(params.terminal, 0)] != 0
    return jnp.where(has_terminal & flag, jnp.zeros_like(params.gamma), params.gamma)


def step_flags(diverged, state_finite, delta, rho, eh) -> StepFlags:
    """The skip and divergence rule of every engine.

        diverged = diverged before ∨ ¬finite(state)
        skipped  = ¬diverged ∧ ¬(finite(δ) ∧ finite(ρ) ∧ finite(eₜᵀhₜ))
        learn    = ¬diverged ∧ ¬skipped

    Args:
      diverged: the learners' flags before this step, bool [M].
      state_finite: whether each learner's state is still finite, bool [M] (an engine checks
        it in whatever form its state takes: Σw and eᵀh, or its coefficients).
      delta, rho, eh: this step's δ, ρ and eₜᵀhₜ, [M].
    """
    diverged = diverged | ~state_finite
    skipped = ~diverged & ~(jnp.isfinite(delta) & jnp.isfinite(rho) & jnp.isfinite(eh))
    return StepFlags(diverged=diverged, skipped=skipped, learn=~(diverged | skipped))


def surprise_step(state: surprise.SurpriseState, delta, *, learn, rho, spec):
    """The surprise statistics after one step, and the Z each learner reports.

    Only steps that are learned from count; with `spec.surprise_on_policy`, only those whose
    action the GVF's target policy could take (ρ > 0). A step that does not count leaves the
    statistics as they were and reports the Z they give.

    Args:
      state: SurpriseState, [M] each.
      delta: δ of the step, 0 where the learner did not learn, [M].
      learn: `StepFlags.learn`, [M].
      rho: ρ of the step, [M].
      spec: the `horde.HordeSpec` (surprise_decay, surprise_eps, unsigned_surprise,
        surprise_on_policy).

    Returns:
      (new SurpriseState, Z [M]).
    """
    surp, z = surprise.update(
        state,
        delta,
        decay=spec.surprise_decay,
        eps=spec.surprise_eps,
        unsigned=spec.unsigned_surprise,
    )
    counted = learn & (rho > 0) if spec.surprise_on_policy else learn
    surp = jax.tree.map(lambda new, old: jnp.where(counted, new, old), surp, state)
    z_kept = surp.mean / jnp.sqrt(surp.var + jnp.asarray(spec.surprise_eps, surp.mean.dtype))
    z_kept = jnp.abs(z_kept) if spec.unsigned_surprise else z_kept
    return surp, jnp.where(counted, z, z_kept)


def progress_rate(weight, learn, *, decay):
    """RUPEE's averaging weight and rate after one step (`progress.update`'s bias correction):

        weight ← (1 − β₀)·weight + β₀,   rate = β₀ / weight      on learned steps
        weight unchanged,                rate = 0                otherwise

    Args:
      weight: [M], the learners' weights before the step.
      learn: `StepFlags.learn`, [M].
      decay: β₀, the RUPEE average's rate (`spec.progress_decay`).

    Returns:
      (new weight [M], rate [M]).
    """
    beta0 = jnp.asarray(decay, weight.dtype)
    weight = jnp.where(learn, (1 - beta0) * weight + beta0, weight)
    rate = jnp.where(learn, beta0 / weight, jnp.zeros_like(weight))
    return weight, rate


def report(z, mspbe, diverged):
    """(Z, RUPEE, MSPBE) as a learner reports them: NaN for a diverged learner, RUPEE = √|MSPBE|.

    Args:
      z: [M]; mspbe: ⟨δe⟩ᵀh, [M]; diverged: `StepFlags.diverged`, [M].
    """
    nan = jnp.asarray(jnp.nan, z.dtype)
    return (
        jnp.where(diverged, nan, z),
        jnp.where(diverged, nan, jnp.sqrt(jnp.abs(mspbe))),
        jnp.where(diverged, nan, mspbe),
    )
