"""Known answers from the literature, with the core's GTD(λ) and TD(λ)."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from curio.experiments import known_answers as ka

SEEDS = jax.random.split(jax.random.key(2024), 4)


def test_baird_starting_error_is_the_books():
    # w₀ = (1,1,1,1,1,1,10,1), γ = 0.99: √PBE = 8.22 as in Sutton & Barto's Figure 11.5
    assert ka.baird_pbe(np.array(ka.BAIRD_W0)) == pytest.approx(8.2214, abs=1e-4)
    # at the true values (all zero) the projected error is zero
    assert ka.baird_pbe(np.zeros(8)) == 0.0


def test_baird_gtd_converges_and_td_diverges():
    gtd_runs = jax.jit(jax.vmap(lambda k: ka.run_baird(k, method="gtd", steps=1000)))(SEEDS)
    td_runs = jax.jit(jax.vmap(lambda k: ka.run_baird(k, method="td", steps=1000)))(SEEDS)
    gtd_pbe = ka.baird_pbe(np.asarray(gtd_runs.w))
    td_pbe = ka.baird_pbe(np.asarray(td_runs.w))
    # GTD(0) (TDC) drives √PBE from 8.22 towards 0 on every seed ...
    assert np.all(gtd_pbe[:, -1] < 0.5)
    assert np.all(gtd_pbe[:, 500] < gtd_pbe[:, 0])
    # ... while off-policy TD(0) moves away: its error and weights grow
    assert np.all(td_pbe[:, -1] > 2 * td_pbe[:, 0])
    assert np.all(np.linalg.norm(np.asarray(td_runs.w[:, -1]), axis=-1) > 50)
    assert np.all(
        np.linalg.norm(np.asarray(td_runs.w[:, -1]), axis=-1)
        > np.linalg.norm(np.asarray(td_runs.w[:, 500]), axis=-1)
    )


def test_random_walk_true_values_solve_the_bellman_equation():
    v = ka.random_walk_true_values(0.75)
    p = 0.75
    padded = np.concatenate([[0.0], v, [1.0]])  # terminal values: left 0; right carries reward 1
    for s in range(5):
        right = 1.0 if s == 4 else padded[s + 2]
        assert v[s] == pytest.approx(p * right + (1 - p) * padded[s])
    # the on-policy symmetric walk has the classic values 1/6 .. 5/6
    np.testing.assert_allclose(ka.random_walk_true_values(0.5), np.arange(1, 6) / 6)


@pytest.mark.parametrize("lam", [0.0, 0.5, 0.9])
def test_gtd_lambda_finds_the_off_policy_random_walk_values(lam):
    v = ka.random_walk_true_values(0.75)
    runs = jax.jit(jax.vmap(lambda k: ka.run_random_walk(k, lam=lam)))(SEEDS[:2])
    final = np.asarray(runs.w[:, -1])
    assert np.abs(final - v).max() < 0.03, np.abs(final - v).max(axis=-1)


def test_unknown_method():
    with pytest.raises(ValueError, match="method must be 'gtd' or 'td'"):
        ka.run_baird(SEEDS[0], method="sarsa")
