"""Argument checks that run at trace time.

Shapes are always known while JAX traces a function, so shape errors are raised for every call,
jitted or not. Values are known only when they are concrete (Python numbers, NumPy arrays, or JAX
arrays closed over rather than passed to a jitted function); those are range-checked, and traced
values pass unchecked, since checking them would cost a device-to-host sync every step.
"""

from __future__ import annotations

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
    name: str, value, low: float, high: float | None = None, *, closed_high: bool = True
) -> None:
    """Raise ValueError if a concrete `value` has an element outside [low, high] or is NaN."""
    array = concrete(value)
    if array is None:
        return
    array = np.asarray(array, dtype=np.float64)
    bad = np.isnan(array) | (array < low)
    if high is not None:
        bad |= (array > high) if closed_high else (array >= high)
    if np.any(bad):
        bracket = "]" if closed_high else ")"
        allowed = f"[{low}, {high}{bracket}" if high is not None else f">= {low}"
        first = array[bad].flat[0]
        raise ValueError(f"{name} must be in {allowed}, got {first}")


def check_scalar(name: str, value) -> None:
    """Raise ValueError unless `value` is a scalar (shape ())."""
    check_shape(name, value, (), "a scalar")
