"""Known-answer problems from the literature, run with the core's GTD(λ) and TD(λ).

- Baird's counterexample (Sutton & Barto 2018, §11.2): off-policy TD(0) diverges, GTD(0) (TDC)
  drives the projected Bellman error to zero.
- An off-policy 5-state random walk with tabular features, whose true values under the target
  policy are solved exactly from the Bellman equation: GTD(λ) converges to them for every λ.

Each run is a pure function of a key under `lax.scan`, so seeds vmap. `run` is
`curio known-answers`: both problems over several seeds, a table, `metrics.json` and a figure.
"""

from __future__ import annotations

import json
import pathlib
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from curio.core import gtd, td

# --- Baird's counterexample ---------------------------------------------------------------------

BAIRD_W0 = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 10.0, 1.0)
BAIRD_GAMMA = 0.99


def baird_features() -> np.ndarray:
    """The 7 × 8 feature matrix: upper states vᵢ = 2wᵢ + w₈, the lower state v₇ = w₇ + 2w₈."""
    x = np.zeros((7, 8))
    for i in range(6):
        x[i, i], x[i, 7] = 2.0, 1.0
    x[6, 6], x[6, 7] = 1.0, 2.0
    return x


def baird_pbe(w, gamma: float = BAIRD_GAMMA) -> np.ndarray:
    """Exact √PBE of weights w [..., 8] under the behaviour's uniform state distribution.

        δ̄ = B_π v_w − v_w,  PBE = δ̄ᵀDX (XᵀDX)⁻¹ XᵀDδ̄,  D = diag(1/7)

    The target policy always takes the solid action to the lower state with reward 0, so
    (B_π v)(s) = γ v(7) for every s.
    """
    x = baird_features()
    d = np.full(7, 1 / 7)
    v = np.asarray(w, dtype=np.float64) @ x.T  # [..., 7]
    bellman_error = gamma * v[..., 6:7] - v
    g = x.T @ (d[:, None] * x)  # XᵀDX
    b = (bellman_error * d) @ x  # (XᵀDδ̄)ᵀ, [..., 8]
    return np.sqrt(np.einsum("...i,...i->...", b, np.linalg.solve(g, b[..., None])[..., 0]))


class BairdRun(NamedTuple):
    """Weights after each step, [steps + 1, 8] (row 0 is w₀)."""

    w: jax.Array


def run_baird(
    key, *, method: str = "gtd", steps: int = 1000, alpha=0.005, beta=0.05, gamma=BAIRD_GAMMA
) -> BairdRun:
    """Baird's counterexample with the behaviour of Sutton & Barto's Figure 11.1.

    The behaviour takes the dashed action (to one of the six upper states, uniformly) with
    probability 6/7 and the solid action (to the lower state) with 1/7; the target policy always
    takes the solid one, so ρ = 7 after a solid action and 0 after a dashed one. Reward 0.

    Args:
      key: PRNG key.
      method: "gtd" (GTD(0), which is TDC) or "td" (off-policy semi-gradient TD(0)).
      steps: number of transitions.
      alpha, beta: step sizes (β unused by TD).
      gamma: the discount, 0.99 in the book.
    """
    if method not in ("gtd", "td"):
        raise ValueError(f"method must be 'gtd' or 'td', got {method!r}")
    feats = jnp.asarray(baird_features(), jnp.float32)
    w0 = jnp.asarray(BAIRD_W0, jnp.float32)
    state0 = gtd.init(8)._replace(w=w0) if method == "gtd" else td.init(8)._replace(w=w0)
    key_start, key_run = jax.random.split(key)
    s0 = jax.random.randint(key_start, (), 0, 7)

    def step(carry, k):
        state, s = carry
        k_action, k_next = jax.random.split(k)
        solid = jax.random.uniform(k_action) < 1 / 7
        s_next = jnp.where(solid, 6, jax.random.randint(k_next, (), 0, 6))
        rho = jnp.where(solid, 7.0, 0.0)
        common = dict(x=feats[s], x_next=feats[s_next], cumulant=0.0, gamma=gamma)
        common.update(gamma_next=gamma, rho=rho, alpha=alpha, lam=0.0)
        if method == "gtd":
            state, _ = gtd.update(state, beta=beta, **common)
        else:
            state, _ = td.update(state, **common)
        return (state, s_next), state.w

    _, ws = jax.lax.scan(step, (state0, s0), jax.random.split(key_run, steps))
    return BairdRun(w=jnp.concatenate([w0[None], ws]))


# --- Off-policy random walk ---------------------------------------------------------------------

WALK_STATES = 5


def random_walk_true_values(p_right: float, num_states: int = WALK_STATES) -> np.ndarray:
    """Exact values of the target policy that steps right with probability `p_right`.

    States 0..N−1 from the start in the middle; stepping left of state 0 ends the episode with
    reward 0, stepping right of state N−1 ends it with reward 1; undiscounted. Solves
    (I − P_π) v = r_π for the non-terminal states.
    """
    p = np.zeros((num_states, num_states))
    r = np.zeros(num_states)
    for s in range(num_states):
        if s > 0:
            p[s, s - 1] = 1 - p_right
        if s < num_states - 1:
            p[s, s + 1] = p_right
        else:
            r[s] = p_right
    return np.linalg.solve(np.eye(num_states) - p, r)


class WalkRun(NamedTuple):
    """Weights after each step [steps + 1, N] and the transitions' TD errors [steps]."""

    w: jax.Array
    delta: jax.Array


def run_random_walk(
    key,
    *,
    lam: float,
    steps: int = 400_000,
    alpha: float = 0.002,
    beta: float = 0.002,
    p_right_target: float = 0.75,
    p_right_behavior: float = 0.5,
    num_states: int = WALK_STATES,
) -> WalkRun:
    """GTD(λ) on the off-policy random walk as one continuing stream with episode boundaries.

    Tabular (one-hot) features. When an episode ends the stream goes on from the start state:
    that transition has the terminal reward as cumulant and γₜ₊₁ = 0, so nothing bootstraps
    across the boundary, and the next transition has γₜ = 0, so its trace starts afresh.
    ρ = π(a|s)/μ(a|s) for the step actually taken.
    """
    start = num_states // 2
    eye = jnp.eye(num_states, dtype=jnp.float32)
    rho_right = p_right_target / p_right_behavior
    rho_left = (1 - p_right_target) / (1 - p_right_behavior)

    def step(carry, k):
        state, s, gamma = carry
        right = jax.random.uniform(k) < p_right_behavior
        s_moved = s + jnp.where(right, 1, -1)
        done = (s_moved < 0) | (s_moved >= num_states)
        s_next = jnp.where(done, start, s_moved)
        cumulant = jnp.where(done & right, 1.0, 0.0)
        gamma_next = jnp.where(done, 0.0, 1.0)
        state, delta = gtd.update(
            state,
            x=eye[s],
            x_next=eye[s_next],
            cumulant=cumulant,
            gamma=gamma,
            gamma_next=gamma_next,
            rho=jnp.where(right, rho_right, rho_left),
            alpha=alpha,
            beta=beta,
            lam=lam,
        )
        return (state, s_next, gamma_next), (state.w, delta)

    carry0 = (gtd.init(num_states), jnp.int32(start), jnp.float32(0.0))
    _, (ws, deltas) = jax.lax.scan(step, carry0, jax.random.split(key, steps))
    return WalkRun(w=jnp.concatenate([jnp.zeros((1, num_states)), ws]), delta=deltas)


# --- curio known-answers ------------------------------------------------------------------------

LAMBDAS = (0.0, 0.5, 0.9)


def run(
    out: str | pathlib.Path, *, seeds: int = 4, baird_steps: int = 1000, walk_steps: int = 400_000
) -> dict:
    """Run both problems over `seeds` seeds, print the tables, write metrics and a figure."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    keys = jax.random.split(jax.random.key(0), seeds)
    metrics: dict = {"seeds": seeds}
    start = time.perf_counter()

    print(
        f"Baird's counterexample (Sutton & Barto 2018, §11.2): {baird_steps} steps, {seeds} seeds"
    )
    pbe = {}
    for method, label in (("gtd", "GTD(0) α=0.005 β=0.05"), ("td", "TD(0)  α=0.005")):
        runs = jax.jit(jax.vmap(lambda k, m=method: run_baird(k, method=m, steps=baird_steps)))
        w = np.asarray(runs(keys).w)  # [seeds, steps+1, 8]
        pbe[method] = baird_pbe(w)  # [seeds, steps+1]
        final = pbe[method][:, -1]
        norm = np.linalg.norm(w[:, -1], axis=-1)
        sd = float(final.std(ddof=1)) if len(final) > 1 else float("nan")
        metrics[f"baird_{method}"] = {
            "sqrt_pbe_start": float(pbe[method][0, 0]),
            "sqrt_pbe_end_mean": float(final.mean()),
            # the sample sd over seeds (ddof 1), as every spread in curio's metrics
            "sqrt_pbe_end_sd_over_seeds": sd if len(final) > 1 else None,
            "ddof": 1,
            "weight_norm_end_mean": float(norm.mean()),
        }
        print(
            f"  {label:<24} √PBE {pbe[method][0, 0]:.2f} -> {final.mean():8.3f} ± {sd:.3f}"
            f" (sd over seeds)   ‖w‖ -> {norm.mean():8.2f}"
        )

    true = random_walk_true_values(0.75)
    print(
        f"\nOff-policy 5-state random walk: target π(right)=0.75, behaviour 0.5, {walk_steps} steps"
    )
    print(f"  true values v_π = {np.round(true, 4).tolist()}")
    walk_err = {}
    for lam in LAMBDAS:
        runs = jax.jit(jax.vmap(lambda k, lam=lam: run_random_walk(k, lam=lam, steps=walk_steps)))
        w = np.asarray(runs(keys).w)
        walk_err[lam] = np.abs(w - true).max(axis=-1)  # [seeds, steps+1]
        final = walk_err[lam][:, -1]
        metrics[f"walk_lambda_{lam}"] = {
            "max_error_end_mean": float(final.mean()),
            "max_error_end_max": float(final.max()),
        }
        print(
            f"  GTD(λ={lam:.1f}) α=β=0.002   max |w − v_π| = {final.mean():.4f} "
            f"(worst seed {final.max():.4f})"
        )

    figure = out / "known_answers.png"
    _plot(figure, pbe, walk_err)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    print(
        f"\n{time.perf_counter() - start:.1f} s. Figure: {figure}  Metrics: {out / 'metrics.json'}"
    )
    return metrics


def _plot(path, pbe, walk_err) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import EngFormatter, MaxNLocator

    seeds = len(pbe["gtd"])
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for method, label, colour in (("gtd", "GTD(0)", "C0"), ("td", "TD(0)", "C3")):
        for i, curve in enumerate(pbe[method]):
            left.plot(curve, color=colour, alpha=0.6, label=label if i == 0 else None)
    left.set(
        yscale="log",
        xlabel="step",
        ylabel="√PBE",
        title=f"Baird's counterexample (one line per seed, {seeds} seeds)",
    )
    left.legend()
    stride = max(1, walk_err[LAMBDAS[0]].shape[1] // 2000)
    for j, (lam, err) in enumerate(walk_err.items()):
        steps = np.arange(err.shape[1])[::stride]
        right.plot(steps, err.mean(axis=0)[::stride], color=f"C{j}", label=f"GTD(λ={lam})")
    right.axhline(0.03, color="grey", ls="--", lw=1, label="0.03 (the tests' bound)")
    right.set(
        yscale="log",
        xlabel="step",
        ylabel="max over states of |w − v_π|",
        title=f"Off-policy random walk (mean over {seeds} seeds, no error bars)",
    )
    # 400,000 steps written out in full run into each other: 80k, 160k ...
    right.xaxis.set_major_locator(MaxNLocator(6, integer=True))
    right.xaxis.set_major_formatter(EngFormatter(sep=""))
    right.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
