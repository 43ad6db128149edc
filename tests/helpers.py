"""Shared test helpers."""

from __future__ import annotations

import contextlib
import os
import pathlib
import subprocess
import sys

import hypothesis
import jax
import jax.monitoring
import jax.numpy as jnp
import numpy as np
import pytest

_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
ROOT = pathlib.Path(__file__).resolve().parents[1]

SLOW = bool(os.environ.get("CURIO_SLOW"))

# a test's long form, run by `make test-slow` (CURIO_SLOW=1) and skipped by `make test`
long_form = pytest.mark.skipif(not SLOW, reason="set CURIO_SLOW=1 (CI time)")


# XLA's older elemental emitters, which the suite compiles with (conftest.py): faster compiles
TEST_EMITTERS = "--xla_cpu_use_fusion_emitters=false"


def run_curio(args, *, env=None, timeout: float = 300) -> str:
    """`python -m curio.cli ARGS` from the repository root, which must exit 0 (else the test
    fails with its stderr's end); returns its stderr."""
    proc = subprocess.run(
        [sys.executable, "-m", "curio.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stderr


def shipped_codegen(environ=None) -> dict[str, str]:
    """The environment for a process that must compile as `curio` does outside the suite: the
    suite's emitter flag taken out of XLA_FLAGS (the backend optimisation setting stays, as
    every test process has it). For a bit-exact claim between two programs, such as a replay's
    δ against the robot's logged δ, which XLA's MLIR fusion emitters keep and the older ones
    miss by an ulp."""
    env = dict(os.environ if environ is None else environ)
    flags = [f for f in env.get("XLA_FLAGS", "").split() if f != TEST_EMITTERS]
    env["XLA_FLAGS"] = " ".join(flags)
    return env


def examples(full: int, ci: int) -> hypothesis.settings:
    """Hypothesis settings for a property test whose every example costs about a second (the
    closed-form collision's batch against its bisection): `ci` examples in `make test`, `full`
    under CURIO_SLOW=1 (`make test-slow`). Each run draws new examples, so CI's runs together
    still cover what one long run does."""
    return hypothesis.settings(max_examples=full if SLOW else ci, deadline=None)


class AllClose:
    """`np.testing.assert_allclose`, collected step by step and checked at once.

    A reference test compares a few small arrays a step over hundreds of steps, and each call of
    numpy's assertion costs about 150 µs: most of such a test's time (test_fast_horde's float64
    reference test made 36,900 of them). `add` records a comparison with its own tolerances,
    `check` makes them all as one elementwise test, |actual − desired| ≤ atol + rtol·|desired|
    with NaN equal to NaN and an infinity only equal to itself, as numpy's, and where one fails
    it repeats that comparison with numpy's assertion, so the message is numpy's with its label.
    """

    def __init__(self):
        self._items = []

    def add(self, actual, desired, *, rtol=1e-7, atol=0.0, err_msg=""):
        actual, desired = np.asarray(actual), np.asarray(desired)
        if np.broadcast_shapes(actual.shape, desired.shape) != actual.shape:
            # numpy's own broadcasting rules and message, at once
            np.testing.assert_allclose(actual, desired, rtol=rtol, atol=atol, err_msg=err_msg)
            return
        self._items.append((actual, desired, float(rtol), float(atol), err_msg))

    def check(self):
        if not self._items:
            return
        flat = [(a.ravel(), np.broadcast_to(d, a.shape).ravel()) for a, d, *_ in self._items]
        a = np.concatenate([f[0] for f in flat]).astype(np.float64)
        d = np.concatenate([f[1] for f in flat]).astype(np.float64)
        sizes = [f[0].size for f in flat]
        rtol = np.repeat([item[2] for item in self._items], sizes)
        atol = np.repeat([item[3] for item in self._items], sizes)
        with np.errstate(invalid="ignore", over="ignore"):
            close = np.abs(a - d) <= atol + rtol * np.abs(d)
        same = (a == d) | (np.isnan(a) & np.isnan(d))  # infinities of one sign, and NaNs
        bad = ~(close & np.isfinite(a) & np.isfinite(d) | same)
        if bad.any():
            first = int(np.searchsorted(np.cumsum(sizes), np.flatnonzero(bad)[0], side="right"))
            actual, desired, rtol_, atol_, err_msg = self._items[first]
            np.testing.assert_allclose(actual, desired, rtol=rtol_, atol=atol_, err_msg=err_msg)
            raise AssertionError(f"not close (numpy's test passed on a re-check): {err_msg}")


@contextlib.contextmanager
def x64():
    """Run the block with 64-bit JAX types, so core and reference compare float64-tight."""
    with jax.enable_x64(True):
        yield


def typed(stream, dtype):
    """A stream of NumPy arrays as JAX arrays: the integer ones int32, the others `dtype`."""
    return jax.tree.map(
        lambda v: jnp.asarray(v, jnp.int32 if v.dtype.kind == "i" else dtype), stream
    )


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


def contract_steps(stream, group, params, dtype):
    """The contract a feature group's GVFs must equal, step by step: `jax.vmap(gtd.update)` over
    them on the dense features of a `make_stream`-style stream (x, x_next, signals,
    signals_next, per-step pi, action, mu). Yields (learner state, δ) after each step."""
    import jax.numpy as jnp
    import numpy as np

    from curio.core import gtd, tiles

    n = group.num_features
    p = params
    learner = jax.vmap(lambda _: gtd.init(n, dtype))(p.gamma)
    sig, sig_next = stream["signals"], stream["signals_next"]
    has_terminal = np.asarray(p.terminal) >= 0
    for t in range(len(stream["action"])):
        x = tiles.to_dense(jnp.asarray(stream["x"][group.name][t]), n, dtype)
        x_next = tiles.to_dense(jnp.asarray(stream["x_next"][group.name][t]), n, dtype)
        gamma = np.where(has_terminal & (sig[t][p.terminal] != 0), 0.0, p.gamma)
        gamma_next = np.where(has_terminal & (sig_next[t][p.terminal] != 0), 0.0, p.gamma)
        rho = stream["pi"][t][p.policy, stream["action"][t]] / stream["mu"][t]

        def update(s, c, gm, gn, r, a, b, lam, x=x, x_next=x_next):
            return gtd.update(
                s,
                x=x,
                x_next=x_next,
                cumulant=c,
                gamma=gm,
                gamma_next=gn,
                rho=r,
                alpha=a,
                beta=b,
                lam=lam,
            )

        scalars = [sig_next[t][p.cumulant], gamma, gamma_next, rho]
        learner, delta = jax.vmap(update)(
            learner, *[jnp.asarray(v, dtype) for v in scalars], p.alpha, p.beta, p.lam
        )
        yield learner, delta
