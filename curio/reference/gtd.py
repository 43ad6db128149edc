"""GTD(λ) and TD(λ) for one learner, in plain NumPy float64: the executable specification.

Transcribed from White, Modayil & Sutton (2014), Background, and Maei (2011). Written for
reading, not speed: each line is one line of the update.
"""

from __future__ import annotations

import numpy as np


def gtd_init(num_features: int) -> dict[str, np.ndarray]:
    """Zero w, h and e."""
    return {k: np.zeros(num_features) for k in ("w", "h", "e")}


def gtd_update(state, *, x, x_next, cumulant, gamma, gamma_next, rho, alpha, beta, lam):
    """One GTD(λ) step; returns (new state dict, δ). Every right-hand side uses the old w, h."""
    w = np.asarray(state["w"], dtype=np.float64)
    h = np.asarray(state["h"], dtype=np.float64)
    e_old = np.asarray(state["e"], dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    x_next = np.asarray(x_next, dtype=np.float64)

    # e_t = rho_t * (x_t + gamma(x_t) * lambda * e_{t-1})
    e = rho * (x + gamma * lam * e_old)
    # delta_t = c_{t+1} + gamma(x_{t+1}) w_t.x_{t+1} - w_t.x_t
    delta = cumulant + gamma_next * (w @ x_next) - (w @ x)
    # w_{t+1} = w_t + alpha (delta_t e_t - gamma(x_{t+1}) (1 - lambda) (e_t.h_t) x_{t+1})
    w_new = w + alpha * (delta * e - gamma_next * (1 - lam) * (e @ h) * x_next)
    # h_{t+1} = h_t + beta (delta_t e_t - (x_t.h_t) x_t)
    h_new = h + beta * (delta * e - (x @ h) * x)
    return {"w": w_new, "h": h_new, "e": e}, float(delta)


def td_init(num_features: int) -> dict[str, np.ndarray]:
    """Zero w and e."""
    return {k: np.zeros(num_features) for k in ("w", "e")}


def td_update(state, *, x, x_next, cumulant, gamma, gamma_next, rho, alpha, lam):
    """One off-policy TD(λ) step; returns (new state dict, δ)."""
    w = np.asarray(state["w"], dtype=np.float64)
    e_old = np.asarray(state["e"], dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    x_next = np.asarray(x_next, dtype=np.float64)
    e = rho * (x + gamma * lam * e_old)
    delta = cumulant + gamma_next * (w @ x_next) - (w @ x)
    return {"w": w + alpha * delta * e, "e": e}, float(delta)
