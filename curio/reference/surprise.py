"""Surprise (White, Modayil & Sutton 2014, Eq. 1) for one learner, in plain Python floats."""

from __future__ import annotations

import math


def surprise_init() -> dict[str, float]:
    """Zero mean and variance."""
    return {"mean": 0.0, "var": 0.0}


def surprise_update(state, delta, *, decay=0.01, eps=1e-8, unsigned=False):
    """One step of the exponentially weighted mean and variance of δ; returns (state, Z)."""
    diff = delta - state["mean"]
    mean = state["mean"] + decay * diff
    var = (1 - decay) * (state["var"] + decay * diff * diff)
    z = mean / math.sqrt(var + eps)
    return {"mean": mean, "var": var}, abs(z) if unsigned else z
