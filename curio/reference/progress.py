"""RUPEE and the online MSPBE estimate (White 2015) for one learner, in plain NumPy float64."""

from __future__ import annotations

import math

import numpy as np


def progress_init(num_features: int) -> dict:
    """A zero average ⟨δe⟩ and zero gathered weight."""
    return {"dex": np.zeros(num_features), "weight": 0.0}


def progress_update(state, *, delta, e, h, decay=0.001):
    """Fold δe into the bias-corrected average; returns (state, rupee, mspbe)."""
    weight = (1 - decay) * state["weight"] + decay
    rate = decay / weight
    dex = (1 - rate) * state["dex"] + rate * delta * np.asarray(e, dtype=np.float64)
    mspbe = float(dex @ np.asarray(h, dtype=np.float64))
    return {"dex": dex, "weight": weight}, math.sqrt(abs(mspbe)), mspbe
