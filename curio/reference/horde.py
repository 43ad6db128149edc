"""The horde update, one GVF at a time, in plain NumPy float64: the executable specification.

It takes the same HordeSpec as `curio.core.horde` (read through its attributes only), keeps one
dict of state per question (dicts rather than NamedTuples: the reference is for reading), builds
each feature vector densely from its active indices, and calls the single-learner references in
a loop.
"""

from __future__ import annotations

import math

import numpy as np

from curio.reference.gtd import gtd_init, gtd_update
from curio.reference.progress import progress_init, progress_update
from curio.reference.surprise import surprise_init, surprise_update, surprise_z


def dense(indices, num_features: int) -> np.ndarray:
    """The binary feature vector with ones at `indices` (a repeated index counts twice)."""
    return np.bincount(np.asarray(indices), minlength=num_features).astype(np.float64)


def horde_init(spec) -> list[dict]:
    """One state dict per question, in question order."""
    states = []
    for q in spec.questions:
        n = spec.features[q.features][0]
        states.append(
            {
                "gtd": gtd_init(n),
                "surprise": surprise_init(),
                "progress": progress_init(n),
                "diverged": False,
            }
        )
    return states


def _gamma(q, signals, spec) -> float:
    if q.terminal is not None and signals[spec.signals.index(q.terminal)] != 0:
        return 0.0
    return q.gamma


def horde_update(spec, states, *, x, x_next, signals, signals_next, pi, action, mu):
    """One step of every GVF; returns (new states, info dict of per-GVF lists and policy_z).

    A learner whose state is not finite is `diverged` (for good) and left as it is; a step whose
    δ, ρ or eₜᵀhₜ is not finite is `skipped`: nothing is learned and the trace is cut.
    """
    keys = ("delta", "z", "rupee", "mspbe", "prediction", "rho", "skipped", "diverged")
    info = {k: [] for k in keys}
    new_states = []
    for q, s in zip(spec.questions, states, strict=True):
        n, m = spec.features[q.features]
        xt = dense(x[q.features], n)
        xt1 = dense(x_next[q.features], n)
        cumulant = signals_next[spec.signals.index(q.cumulant)]
        with np.errstate(all="ignore"):  # a bad step may hold inf or NaN; it is judged below
            rho = float(np.float64(pi[spec.policies.index(q.policy)][action]) / np.float64(mu))
            learner, delta = gtd_update(
                s["gtd"],
                x=xt,
                x_next=xt1,
                cumulant=cumulant,
                gamma=_gamma(q, signals, spec),
                gamma_next=_gamma(q, signals_next, spec),
                rho=rho,
                alpha=q.alpha / m,
                beta=q.beta / m,
                lam=q.lam,
            )
            eh = float(learner["e"] @ s["gtd"]["h"])
        state_finite = all(np.all(np.isfinite(v)) for v in s["gtd"].values())
        diverged = s["diverged"] or not state_finite
        skipped = not diverged and not all(math.isfinite(v) for v in (delta, rho, eh))
        if diverged:
            new = dict(s, diverged=True)
            z = rupee = mspbe = math.nan
        elif skipped:
            # nothing is learned; the chain of experience is broken, so the trace is cut
            new = dict(s, gtd=dict(s["gtd"], e=np.zeros(n)))
            z = surprise_z(s["surprise"], eps=spec.surprise_eps, unsigned=spec.unsigned_surprise)
            mspbe = float(s["progress"]["dex"] @ s["gtd"]["h"])
            rupee = math.sqrt(abs(mspbe))
        else:
            if getattr(spec, "surprise_on_policy", False) and rho == 0:
                surp = s["surprise"]  # a step the target policy could not take is not counted
                z = surprise_z(surp, eps=spec.surprise_eps, unsigned=spec.unsigned_surprise)
            else:
                surp, z = surprise_update(
                    s["surprise"],
                    delta,
                    decay=spec.surprise_decay,
                    eps=spec.surprise_eps,
                    unsigned=spec.unsigned_surprise,
                )
            prog, rupee, mspbe = progress_update(
                s["progress"],
                delta=delta,
                e=learner["e"],
                h=learner["h"],
                decay=spec.progress_decay,
            )
            new = {"gtd": learner, "surprise": surp, "progress": prog, "diverged": False}
        new_states.append(new)
        for key, value in (
            ("delta", delta),
            ("z", z),
            ("rupee", rupee),
            ("mspbe", mspbe),
            ("prediction", float(new["gtd"]["w"] @ xt1)),
            ("rho", rho),
            ("skipped", skipped),
            ("diverged", diverged),
        ):
            info[key].append(value)
    policy_z = []
    for p in spec.policies:
        live = [
            z
            for q, z, d in zip(spec.questions, info["z"], info["diverged"], strict=True)
            if q.policy == p and not d
        ]
        policy_z.append(max(live) if live else -math.inf)
    info["policy_z"] = policy_z
    return new_states, info
