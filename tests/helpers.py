"""Shared test helpers."""

from __future__ import annotations

import contextlib

import jax


@contextlib.contextmanager
def x64():
    """Run the block with 64-bit JAX types, so core and reference compare float64-tight."""
    with jax.enable_x64(True):
        yield


def assert_compiles_once(jitted, *calls):
    """Call `jitted` with each argument tuple in turn and check it compiled only once."""
    for args, kwargs in calls:
        jax.block_until_ready(jitted(*args, **kwargs))
    assert jitted._cache_size() == 1, f"compiled {jitted._cache_size()} times"
