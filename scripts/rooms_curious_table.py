"""The table of a curious-phase ablation over seeds, from `scripts/rooms_curious.py --json` files.

    python scripts/rooms_curious_table.py --reward R0.json R1.json ... --control C0.json C1.json ...

Each `--reward` file is one seed's curious phase with the reward, run with `--evaluate-start`;
each `--control` file the same seed's with `--eta 0` (no reward), in the same order. Printed:
per seed the starting network's rooms (under `imitation`'s key, under the curious policy's key,
and at the curious phase's ε), the rooms of the curious phase's own runs and of the evaluation
after it, with and without the reward; then the mean ± sd over seeds and the counts decided
before the runs were looked at (docs/rooms.md): A. while learning ≥ 4.75 (the paper's M),
B. learning off ≥ 4.75, C. learning off after > the start under the same key, D. with the
reward > without it; C and D with a paired Wilcoxon test over seeds.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from scipy import stats


def _last(path):
    return json.loads(open(path).read())[-1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reward", nargs="+", required=True)
    parser.add_argument("--control", nargs="+", required=True)
    args = parser.parse_args()
    if len(args.reward) != len(args.control):
        parser.error("--reward and --control need one file per seed each, in the same order")
    rows = []
    for a, b in zip(args.reward, args.control, strict=True):
        e1, e0 = _last(a), _last(b)
        if e1["seed"] != e0["seed"]:
            parser.error(f"{a} is seed {e1['seed']} and {b} seed {e0['seed']}")
        start = e1.get("start_evaluation")
        if start is None:
            parser.error(f"{a} has no starting network's evaluation: run it with --evaluate-start")
        rows.append(
            {
                "seed": e1["seed"],
                "imitation": np.mean(start["imitation"]),
                "start": np.mean(start[e1["policy"]]),
                "start_eps": np.mean(start["epsilon_0.1"]),
                "learn": np.mean(e1["while_learning"]),
                "off": np.mean(e1["evaluation"]),
                "learn_control": np.mean(e0["while_learning"]),
                "off_control": np.mean(e0["evaluation"]),
            }
        )
    cols = ("imitation", "start", "start_eps", "learn", "off", "learn_control", "off_control")
    print(
        "| seed | imitation (its key) | start (curious key) | start, ε = 0.1 | reward: while "
        "learning | reward: learning off | η = 0: while learning | η = 0: learning off |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['seed']} | " + " | ".join(f"{r[c]:.2f}" for c in cols) + " |")
    x = {c: np.array([r[c] for r in rows]) for c in cols}
    n = len(rows)
    print(
        f"| mean ± sd ({n} seeds) | "
        + " | ".join(f"{x[c].mean():.2f} ± {x[c].std(ddof=1) if n > 1 else 0:.2f}" for c in cols)
        + " |"
    )

    def paired(a, b):
        d = a - b
        p = stats.wilcoxon(d).pvalue if np.any(d != 0) else float("nan")
        return int(np.sum(d > 0)), float(d.mean()), float(p)

    print(f"A. while learning ≥ 4.75: {int(np.sum(x['learn'] >= 4.75))}/{n}")
    print(f"B. learning off ≥ 4.75: {int(np.sum(x['off'] >= 4.75))}/{n}")
    k, d, p = paired(x["off"], x["start"])
    print(
        f"C. learning off after > the start (same key): {k}/{n}; mean {d:+.2f}; "
        f"Wilcoxon p = {p:.3f}"
    )
    k, d, p = paired(x["off"], x["off_control"])
    print(f"D. with the reward > without (η = 0): {k}/{n}; mean {d:+.2f}; Wilcoxon p = {p:.3f}")


if __name__ == "__main__":
    main()
