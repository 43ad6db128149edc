"""metrics.json: the rooms entered per policy with their tests against random (section III), the
counts of the curious phase's own runs, and the final losses."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from curio.experiments.rooms.config import NUM_ROOMS
from curio.experiments.rooms.stats import binomial_test, z_test


def rooms_entry(counts: np.ndarray, p0: float | None) -> dict[str, Any]:
    """metrics.json's summary of rooms entered per run; the tests against random only with its
    rate `p0`, and the paper's z against p = 0.5 always.

    `p_value_vs_random` is the exact one-sided binomial test against `p0`; `z_vs_random` and
    `p_z_vs_random` the z-test against it; `z_vs_half`, `p_z_vs_half` the paper's z-test
    against 0.5. `sd` is the sample standard deviation over runs (`sd_ddof` = 1), `ci95` the
    95 % confidence interval of the mean (Student's t over runs).
    """
    c = np.asarray(counts)
    n = len(c)
    entry: dict[str, Any] = {
        "mean": float(c.mean()) if n else None,
        "sd": float(c.std(ddof=1)) if n > 1 else (0.0 if n else None),
        "sd_ddof": 1,
        "runs": n,
        "p_value_vs_random": None,
        "z_vs_random": None,
        "p_z_vs_random": None,
        "z_vs_half": None,
        "p_z_vs_half": None,
        "rate": float(c.sum() / (NUM_ROOMS * n)) if n else None,
        "per_run": c.astype(int).tolist(),
        "ci95": None,
    }
    if n > 1:
        from scipy import stats

        half = float(stats.t.ppf(0.975, n - 1) * c.std(ddof=1) / math.sqrt(n))
        entry["ci95"] = [float(c.mean()) - half, float(c.mean()) + half]

    def finite(z):
        return z if math.isfinite(z) else str(z)

    if n:
        k, trials = int(c.sum()), NUM_ROOMS * n
        z, p = z_test(k, trials, 0.5)
        entry["z_vs_half"], entry["p_z_vs_half"] = finite(z), p
        if p0 is not None:
            entry["p_value_vs_random"] = binomial_test(k, trials, p0)
            z, p = z_test(k, trials, p0)
            entry["z_vs_random"], entry["p_z_vs_random"] = finite(z), p
    return entry


def build_metrics(
    config,
    rooms,
    ae_train,
    fm_train,
    ae_test,
    imit_loss,
    curves,
    agreement,
    demo_rooms,
    timings,
    learning_rooms,
):
    runs = config.evaluation.runs
    counts = {p: np.sum(r, axis=-1) for p, r in rooms.items()}
    if "random" not in counts:
        raise ValueError(
            "evaluation.policies must include 'random': every p-value is against the rate "
            f"random shows (got {sorted(counts)})"
        )
    p0 = float(counts["random"].sum() / (NUM_ROOMS * runs))
    out: dict[str, Any] = {"rooms": {p: rooms_entry(c, p0) for p, c in counts.items()}}
    out["random_rate"] = p0
    out["paper_M_reached"] = {p: bool(v["mean"] >= 4.75) for p, v in out["rooms"].items()}
    # the paper's own count: the runs of the curious phase itself; tested against random's
    # rate only when a run lasts as long as an evaluation run
    w, cc = config.world, config.curiosity
    same_length = cc.run_decisions == w.decisions(config.evaluation.seconds)
    out["rooms_while_learning"] = {
        p: rooms_entry(c, p0 if same_length else None) for p, c in learning_rooms.items()
    }
    out["rooms_while_learning_seconds"] = cc.run_decisions * w.decision_seconds

    def last(x, n=100):
        x = np.asarray(x)
        return float(np.mean(x[-n:])) if len(x) else float("nan")

    final = {
        "imitation_loss": last(imit_loss),
        "imitation_agreement_test": agreement["test"],
        "imitation_agreement_train": agreement["train"],
        "dagger_on_policy_agreement": agreement["on_policy"],
        "ae_train_loss": last(ae_train),
        "ae_test_loss": float(ae_test[-1]) if ae_test else float("nan"),
        "fm_train_loss": last(fm_train),
    }
    for policy, c in curves.items():
        final[f"{policy}_q_loss"] = last(c["q_loss"])
        final[f"{policy}_prediction_error"] = last(c["fm_loss"])
        final[f"{policy}_ae_loss"] = last(c["ae_loss"])
        final[f"{policy}_reward"] = last(c["reward"])
        if "margin_loss" in c:
            final[f"{policy}_margin_loss"] = last(c["margin_loss"])
        if config.dream_learner().dream_horizon and policy == "dream":
            final["dream_imagined_reward"] = last(c["dream_reward"])
    out["final"] = final
    out["settings"] = {
        "decision_seconds": w.decision_seconds,
        "eval_seconds": config.evaluation.seconds,
        "eval_decisions": w.decisions(config.evaluation.seconds),
        "demo_rooms_entered_mean": demo_rooms,
    }
    out["timings_s"] = timings
    return out
