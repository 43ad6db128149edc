"""A compiled replay of a small horde: `Horde.update`'s arithmetic as one Numba loop.

On a CPU a step of a few GVFs costs what its XLA operations cost, whatever their size: some twenty
of them even in `horde_scan`'s packed form, which replays seed A's two GVFs at about 8,600× real
time on a 2-core Xeon, short of the 10,000× the replay aims at (BENCHMARKS.md, "Replay"). A loop
compiled by Numba has no per-operation cost: each step is a few passes over the vectors and
gathers at the active indices, as a C programmer would write it, and replays them at about
26,000×.

The arithmetic is `curio.core.horde._group_update`'s, term for term: the scalars from gathers at
the active indices and one pass over the old vectors (eₜ₋₁ᵀhₜ and Σw, which flags a learner whose
state is no longer finite), the same coefficients for steps that are learned from, skipped
(δ, ρ or eₜᵀhₜ not finite: the trace is cut) or belong to a diverged learner (nothing changes),
then e, w, h and ⟨δe⟩ rewritten as the old vector plus scalar multiples of eₜ and the features.
Sums may be reassociated (so they vectorise) and multiply-adds fused, so the results equal
`Horde.update`'s to floating-point rounding; the tests hold them to it.

Numba is optional (`pip install curio-robot[replay]`, which `make` installs): without it
`available()` is False and `curio.experiments.replay` uses `horde_scan`.
"""

from __future__ import annotations

import functools

import jax
import numpy as np

__all__ = ["available", "run"]


def available() -> bool:
    """Whether Numba can be imported."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


@functools.cache
def _kernel():
    import numba

    # reassociation lets the sums vectorise; NaN and ∞ keep their IEEE meaning (no "nnan"/"ninf"),
    # which the finiteness tests need
    @numba.njit(fastmath={"reassoc", "contract"}, cache=True, nogil=True)
    def group_scan(state, scalars, diverged, idx, known, params, consts, out, col):
        """Every step of one feature group, in place.

        state [4, M, n] (w, h, e, ⟨δe⟩); scalars [3, M] (δ̄, var[δ], progress weight); diverged
        [M]; idx [T + 1, m]; known [T, 4, M] (ρ, γₜ, γₜ₊₁, cumulant); params [3, M] (α, β, λ);
        consts (κ, β₀, 1 if surprise counts on-policy steps only, 0, 1); out [T, ≥ col + M]
        for δ.
        """
        w, h, e, dex = state[0], state[1], state[2], state[3]
        num, n = w.shape
        steps, m = known.shape[0], idx.shape[1]
        kappa, beta0, on_policy = consts[0], consts[1], consts[2] > 0
        zero, one = consts[3], consts[4]  # in the state's dtype, so no step is widened
        for t in range(steps):
            for i in range(num):
                wi, hi, ei, di = w[i], h[i], e[i], dex[i]
                rho, gamma, gamma_next, cumulant = (
                    known[t, 0, i],
                    known[t, 1, i],
                    known[t, 2, i],
                    known[t, 3, i],
                )
                alpha, beta, lam = params[0, i], params[1, i], params[2, i]
                wx = zero
                wx_next = zero
                xh = zero
                for a in range(m):
                    j, k = idx[t, a], idx[t + 1, a]
                    wx += wi[j]
                    xh += hi[j]
                    wx_next += wi[k]
                e_dot_h = zero
                w_sum = zero
                for j in range(n):
                    e_dot_h += ei[j] * hi[j]
                    w_sum += wi[j]
                decay = rho * gamma * lam
                eh = decay * e_dot_h + rho * xh
                delta = cumulant + gamma_next * wx_next - wx
                out[t, col + i] = delta

                gone = diverged[i] or not (np.isfinite(w_sum) and np.isfinite(e_dot_h))
                skipped = (not gone) and not (
                    np.isfinite(delta) and np.isfinite(rho) and np.isfinite(eh)
                )
                learn = not (gone or skipped)
                diverged[i] = gone
                if learn:
                    keep_e, add_x = decay, rho
                    on_e, on_next = alpha * delta, -alpha * gamma_next * (one - lam) * eh
                    h_e, h_x = beta * delta, -beta * xh
                    delta_ok = delta
                else:
                    keep_e = zero if skipped else one
                    add_x = on_e = on_next = h_e = h_x = delta_ok = zero
                mean, var, weight = scalars[0, i], scalars[1, i], scalars[2, i]
                if learn and (rho > zero or not on_policy):
                    diff = delta_ok - mean
                    scalars[0, i] = mean + kappa * diff
                    scalars[1, i] = (one - kappa) * (var + kappa * diff * diff)
                if learn:
                    weight = (one - beta0) * weight + beta0
                    scalars[2, i] = weight
                    rate = beta0 / weight
                else:
                    rate = zero
                keep_dex, on_dex = one - rate, rate * delta_ok

                for j in range(n):  # eₜ = a·eₜ₋₁ + b·xₜ, the dense part
                    ei[j] = keep_e * ei[j]
                for a in range(m):
                    ei[idx[t, a]] += add_x
                for j in range(n):
                    ej = ei[j]
                    wi[j] = wi[j] + on_e * ej
                    hi[j] = hi[j] + h_e * ej
                    di[j] = keep_dex * di[j] + on_dex * ej
                for a in range(m):
                    wi[idx[t + 1, a]] += on_next
                    hi[idx[t, a]] += h_x

    return group_scan


@jax.jit
def _knowns(params, stream, pi):
    """[T, 4, M] for every GVF in group order: `horde_scan.knowns`, compiled."""
    from curio.core import horde_scan

    dtype = params.gamma.dtype
    return horde_scan.knowns(params, stream, pi, jax.numpy.asarray(stream["action"]), dtype)


def run(h, state, stream, pi):
    """Advance a `Horde` over a known stream with the compiled loop.

    Args and returns as `curio.core.horde_scan.scan` (stream rows 0..T; π [P, A] or
    [T, P, A]), in NumPy: (the new HordeState, δ [T, M] in question order, a NumPy array). The
    indices must lie in their groups' ranges (the loop does not check them;
    `curio.experiments.replay` does).
    """
    from curio.core import horde_scan
    from curio.core.horde import HordeState

    group_scan = _kernel()
    steps = len(stream["action"])
    dtype = np.dtype(state.groups[0].learner.w.dtype)
    # ρ, γ and the cumulants of every step, as horde_scan finds them
    knowns = _knowns(
        horde_scan.joined_params(state), {k: stream[k] for k in ("signals", "mu", "action")}, pi
    )
    knowns = np.asarray(knowns)
    spec = h.spec
    consts = np.array(
        [spec.surprise_decay, spec.progress_decay, float(spec.surprise_on_policy), 0.0, 1.0],
        dtype,
    )
    out = np.empty((steps, h.num_gvfs), dtype)
    groups, col = [], 0
    for g, gs in zip(h.groups, state.groups, strict=True):
        gs = jax.device_get(gs)
        p = gs.params
        vectors, scalars = horde_scan.pack(gs, np.stack)
        diverged = np.array(gs.diverged, bool)
        known = np.ascontiguousarray(knowns[:, :, col : col + len(g.questions)])
        coefs = np.stack([p.alpha, p.beta, p.lam]).astype(dtype)
        idx = np.ascontiguousarray(np.asarray(stream["x"][g.name]), np.int64)
        group_scan(vectors, scalars, diverged, idx, known, coefs, consts, out, col)
        groups.append(horde_scan.unpack(gs, vectors, scalars, diverged))
        col += len(g.questions)
    new = HordeState(groups=tuple(jax.tree.map(jax.numpy.asarray, gs) for gs in groups))
    return new, out[:, h.inverse]
