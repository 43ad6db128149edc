"""The rules every horde engine shares, step by hand-computed step, and the engines' protocol."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from curio.core import engine, horde, surprise
from curio.core.fast_horde import FastHorde

SPEC = horde.HordeSpec(
    signals=("one", "bump"),
    policies=("go",),
    features={"f": (8, 2)},
    questions=(
        horde.Question("a", cumulant="one", policy="go", features="f", gamma=0.9),
        horde.Question("b", cumulant="one", policy="go", features="f", gamma=0.5, terminal="bump"),
    ),
)


def test_a_state_that_is_not_finite_diverges_for_good_and_a_bad_step_is_skipped():
    inf, nan = jnp.inf, jnp.nan
    before = jnp.array([False, True, False, False, False])
    finite = jnp.array([True, True, False, True, True])
    delta = jnp.array([0.5, 0.5, 0.5, nan, 0.5])
    rho = jnp.array([1.0, 1.0, 1.0, 1.0, inf])
    eh = jnp.zeros(5)
    f = jax.jit(engine.step_flags)(before, finite, delta, rho, eh)
    np.testing.assert_array_equal(f.diverged, [False, True, True, False, False])
    np.testing.assert_array_equal(f.skipped, [False, False, False, True, True])
    np.testing.assert_array_equal(f.learn, [True, False, False, False, False])


def test_gamma_is_zero_where_the_terminal_signal_is_on():
    h = horde.Horde(SPEC)
    params = h.init().groups[0].params
    np.testing.assert_allclose(engine.terminated_gamma(params, jnp.array([1.0, 0.0])), [0.9, 0.5])
    np.testing.assert_allclose(engine.terminated_gamma(params, jnp.array([1.0, 1.0])), [0.9, 0.0])


def test_only_counted_steps_move_surprise_and_the_others_report_the_kept_z():
    spec = dataclasses.replace(SPEC, surprise_decay=0.5, surprise_eps=0.0, surprise_on_policy=True)
    state = surprise.SurpriseState(mean=jnp.array([1.0, 1.0, 1.0]), var=jnp.array([4.0] * 3))
    delta = jnp.array([3.0, 3.0, 3.0])
    learn = jnp.array([True, False, True])
    rho = jnp.array([2.0, 2.0, 0.0])  # the third: its target policy could not take the action
    new, z = engine.surprise_step(state, delta, learn=learn, rho=rho, spec=spec)
    # counted: diff = 2, mean = 1 + 0.5·2 = 2, var = 0.5·(4 + 0.5·4) = 3, z = 2/√3
    np.testing.assert_allclose(new.mean, [2.0, 1.0, 1.0])
    np.testing.assert_allclose(new.var, [3.0, 4.0, 4.0])
    np.testing.assert_allclose(z, [2 / np.sqrt(3), 0.5, 0.5], rtol=1e-6)
    every = dataclasses.replace(spec, surprise_on_policy=False)
    new, _ = engine.surprise_step(state, delta, learn=learn, rho=rho, spec=every)
    np.testing.assert_allclose(new.mean, [2.0, 1.0, 2.0])


def test_the_progress_weight_advances_on_learned_steps_only():
    weight, rate = engine.progress_rate(jnp.array([0.0, 0.5]), jnp.array([True, False]), decay=0.1)
    np.testing.assert_allclose(weight, [0.1, 0.5])  # (1 − 0.1)·0 + 0.1; kept
    np.testing.assert_allclose(rate, [1.0, 0.0])  # 0.1 / 0.1: the first average is the value


def test_a_diverged_learner_reports_nan_and_rupee_is_the_root_of_the_mspbe():
    z, rupee, mspbe = engine.report(
        jnp.array([0.3, 0.3]), jnp.array([-4.0, 4.0]), jnp.array([False, True])
    )
    np.testing.assert_allclose(z, [0.3, np.nan])
    np.testing.assert_allclose(rupee, [2.0, np.nan])
    np.testing.assert_allclose(mspbe, [-4.0, np.nan])


def test_both_engines_follow_the_protocol():
    assert isinstance(horde.Horde(SPEC), engine.Engine)
    assert isinstance(FastHorde(SPEC, window=2), engine.Engine)
