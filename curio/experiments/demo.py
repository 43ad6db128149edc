"""The known-answer demo: Baird's counterexample and the off-policy random walk, as a table.

Until the surprise experiment runs end to end, this is what `make demo` shows: the core's GTD(λ)
solving problems whose answers are known, beside off-policy TD(λ) failing on Baird's.
"""

from __future__ import annotations

import json
import pathlib
import time

import jax
import numpy as np

from curio.experiments import known_answers as ka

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
        runs = jax.jit(jax.vmap(lambda k, m=method: ka.run_baird(k, method=m, steps=baird_steps)))
        w = np.asarray(runs(keys).w)  # [seeds, steps+1, 8]
        pbe[method] = ka.baird_pbe(w)  # [seeds, steps+1]
        final = pbe[method][:, -1]
        norm = np.linalg.norm(w[:, -1], axis=-1)
        metrics[f"baird_{method}"] = {
            "sqrt_pbe_start": float(pbe[method][0, 0]),
            "sqrt_pbe_end_mean": float(final.mean()),
            "sqrt_pbe_end_sd": float(final.std()),
            "weight_norm_end_mean": float(norm.mean()),
        }
        print(
            f"  {label:<24} √PBE {pbe[method][0, 0]:.2f} -> {final.mean():8.3f} ± {final.std():.3f}"
            f"   ‖w‖ -> {norm.mean():8.2f}"
        )

    true = ka.random_walk_true_values(0.75)
    print(
        f"\nOff-policy 5-state random walk: target π(right)=0.75, behaviour 0.5, {walk_steps} steps"
    )
    print(f"  true values v_π = {np.round(true, 4).tolist()}")
    walk_err = {}
    for lam in LAMBDAS:
        runs = jax.jit(
            jax.vmap(lambda k, lam=lam: ka.run_random_walk(k, lam=lam, steps=walk_steps))
        )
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

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for method, label, colour in (("gtd", "GTD(0)", "C0"), ("td", "TD(0)", "C3")):
        for i, curve in enumerate(pbe[method]):
            left.plot(curve, color=colour, alpha=0.6, label=label if i == 0 else None)
    left.set(yscale="log", xlabel="step", ylabel="√PBE", title="Baird's counterexample")
    left.legend()
    stride = max(1, walk_err[LAMBDAS[0]].shape[1] // 2000)
    for j, (lam, err) in enumerate(walk_err.items()):
        steps = np.arange(err.shape[1])[::stride]
        right.plot(steps, err.mean(axis=0)[::stride], color=f"C{j}", label=f"GTD(λ={lam})")
    right.axhline(0.03, color="grey", ls="--", lw=1, label="0.03")
    right.set(
        yscale="log",
        xlabel="step",
        ylabel="max |w − v_π|",
        title="Off-policy random walk (mean over seeds)",
    )
    right.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
