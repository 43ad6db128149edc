"""Surprise (White, Modayil & Sutton 2014, Eq. 1) for one learner, in plain Python floats."""

from __future__ import annotations

import numpy as np


def surprise_init() -> dict[str, float]:
    """Zero mean and variance."""
    return {"mean": 0.0, "var": 0.0}


def surprise_z(state, *, eps=1e-8, unsigned=False) -> float:
    """Z = mean / √(var + ε) of a state (|Z| if unsigned); ±inf or NaN when var + ε is 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        z = float(np.float64(state["mean"]) / np.sqrt(np.float64(state["var"] + eps)))
    return abs(z) if unsigned else z


def surprise_update(state, delta, *, decay=0.01, eps=1e-8, unsigned=False):
    """One step of the exponentially weighted mean and variance of δ; returns (state, Z)."""
    diff = delta - state["mean"]
    mean = state["mean"] + decay * diff
    var = (1 - decay) * (state["var"] + decay * diff * diff)
    new = {"mean": mean, "var": var}
    return new, surprise_z(new, eps=eps, unsigned=unsigned)
