"""Test-wide JAX settings: implicit rank promotion is a bug, so it raises."""

import jax

jax.config.update("jax_numpy_rank_promotion", "raise")
