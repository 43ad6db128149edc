"""Argument checks that run at trace time.

Shapes are always known while JAX traces a function, so shape errors are raised for every call,
jitted or not. Values are known only when they are concrete (Python numbers, NumPy arrays, or JAX
arrays closed over rather than passed to a jitted function); those are range-checked, and traced
values pass unchecked, since checking them would cost a device-to-host sync every step.
"""

from __future__ import annotations

import operator

import jax
import numpy as np


def concrete(value) -> np.ndarray | None:
    """The value as a NumPy array if it is known at trace time, else None."""
    if isinstance(value, jax.core.Tracer):
        return None
    try:
        return np.asarray(value)
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return None


def shape_of(name: str, value) -> tuple[int, ...]:
    """The shape of an array-like argument, with an error naming it if it has none."""
    try:
        return tuple(np.shape(value))
    except Exception as err:  # pragma: no cover - np.shape accepts nearly anything
        raise ValueError(f"{name}: expected an array, got {type(value).__name__}") from err


def check_shape(name: str, value, expected: tuple[int, ...], what: str = "") -> None:
    """Raise ValueError unless `value` has exactly the `expected` shape."""
    got = shape_of(name, value)
    if got != tuple(expected):
        hint = f" ({what})" if what else ""
        raise ValueError(f"{name}: expected shape {tuple(expected)}{hint}, got {got}")


def check_range(
    name: str,
    value,
    low: float,
    high: float | None = None,
    *,
    closed_low: bool = True,
    closed_high: bool = True,
    finite: bool = False,
) -> None:
    """Raise ValueError if a concrete `value` has an element outside the interval or is NaN.

    The interval runs from `low` to `high` (no upper end when `high` is None); `closed_low` and
    `closed_high` say whether each end is allowed; `finite` also rules out ±inf.
    """
    array = concrete(value)
    if array is None:
        return
    array = np.asarray(array, dtype=np.float64)
    bad = np.isnan(array) | ((array < low) if closed_low else (array <= low))
    if high is not None:
        bad |= (array > high) if closed_high else (array >= high)
    if finite:
        bad |= ~np.isfinite(array)
    if np.any(bad):
        opening = "[" if closed_low else "("
        if high is None:
            allowed = f"{'finite and ' if finite else ''}{'>=' if closed_low else '>'} {low}"
        else:
            allowed = f"in {opening}{low}, {high}{']' if closed_high else ')'}"
        first = array[bad].flat[0]
        raise ValueError(f"{name} must be {allowed}, got {first}")


def check_size(name: str, value) -> int:
    """`value` as a positive int (Python or NumPy integer), else ValueError naming it."""
    if isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    try:
        size = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be a positive int, got {value!r}") from None
    if size < 1:
        raise ValueError(f"{name} must be a positive int, got {size}")
    return size


def check_scalar(name: str, value) -> None:
    """Raise ValueError unless `value` is a scalar (shape ())."""
    check_shape(name, value, (), "a scalar")


def check_transition(n: tuple[int, ...], *, x, x_next, lam, **scalars) -> None:
    """Check one learner's transition: features of shape `n`, scalar arguments in range.

    Shared by the update functions of `gtd` and `td`: `x` and `x_next` must have shape `n`; every
    other argument is a scalar; `gamma`, `gamma_next` and `lam` lie in [0, 1]; `rho` and the step
    sizes `alpha` and `beta` are non-negative.
    """
    check_shape("x", x, n, "the features at t, as state.w")
    check_shape("x_next", x_next, n, "the features at t+1, as state.w")
    check_scalar("lam", lam)
    check_range("lam", lam, 0.0, 1.0)
    for name, value in scalars.items():
        check_scalar(name, value)
        if name in ("gamma", "gamma_next"):
            check_range(name, value, 0.0, 1.0)
        elif name in ("rho", "alpha", "beta"):
            check_range(name, value, 0.0, finite=True)


def check_learner_state(state) -> tuple[int, ...]:
    """Check that every field of a learner's NamedTuple state has the shape [n] of `state.w`.

    Returns:
      The shape (n,).
    """
    n = tuple(np.shape(state.w))
    if len(n) != 1:
        raise ValueError(f"state.w: expected shape (n,), got {n}; vmap over learners")
    for name, value in zip(state._fields, state, strict=True):
        check_shape(f"state.{name}", value, n, "the shape of state.w")
    return n
