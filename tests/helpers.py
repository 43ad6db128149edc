"""Shared test helpers."""

from __future__ import annotations

import contextlib

import jax
import jax.monitoring

_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@contextlib.contextmanager
def x64():
    """Run the block with 64-bit JAX types, so core and reference compare float64-tight."""
    with jax.enable_x64(True):
        yield


@contextlib.contextmanager
def count_compiles():
    """Count XLA compilations in the block, through JAX's public monitoring events."""
    count = [0]

    def listener(event, duration, **kwargs):
        if event == _COMPILE_EVENT:
            count[0] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield count
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def assert_compiles_once(jitted, *calls):
    """Call `jitted` with each (args, kwargs) in turn: only the first call may compile."""
    (args, kwargs), *rest = calls
    jax.block_until_ready(jitted(*args, **kwargs))
    with count_compiles() as count:
        for args, kwargs in rest:
            jax.block_until_ready(jitted(*args, **kwargs))
    assert count[0] == 0, f"{count[0]} compilations after the first call"
