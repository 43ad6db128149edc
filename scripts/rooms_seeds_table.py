"""The table of one or more `curio rooms --seeds` runs, merged, with the counts that test seed B.

    python scripts/rooms_seeds_table.py RUN_A RUN_B [--out MERGED] [--policy imitation_curiosity]

Each RUN is a `curio rooms --seeds N --out RUN` directory (or a single `curio rooms` run); the
seeds of all of them are merged (a seed found twice is an error). Printed, per seed: each
policy's mean rooms of 6 with learning off, and the curious policy's while learning (its own
runs, the paper's count); then the mean ± sd over seeds, and the counts written down before the
runs (docs/rooms.md): A. the curious policy's own runs while learning enter ≥ M = 4.75 rooms;
B. its evaluation runs, learning off, enter ≥ 4.75; C. learning off, it enters more than
`imitation` learning off, with a one-sided Wilcoxon signed-rank test over the seeds (SciPy). A
claim is reproduced at ≥ 9 seeds of 10 (≥ 90 %).

`--out MERGED` also writes MERGED/metrics.json (as `curio rooms --seeds` writes it, for the
merged seeds), MERGED/rooms_seeds.png and MERGED/curves_seeds.png.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np
from scipy import stats

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from curio.experiments.rooms.seeds import (  # noqa: E402
    PAPER_M,
    curves_seeds_plot,
    rooms_seeds_plot,
    seeds_metrics,
    spread,
)


def per_seed(runs: list[pathlib.Path]) -> dict[int, dict]:
    """Each seed's metrics.json, from `seed_S/` under each run (or the run itself)."""
    found: dict[int, dict] = {}
    for run in runs:
        dirs = sorted(run.glob("seed_*")) or [run]
        for d in dirs:
            path = d / "metrics.json"
            if not path.exists():
                raise SystemExit(f"{path}: missing (the seed did not finish)")
            m = json.loads(path.read_text())
            seed = (
                int(json.loads((d / "config.json").read_text())["seed"])
                if (d / "config.json").exists()
                else int(d.name.split("_")[-1])
            )
            if seed in found:
                raise SystemExit(f"seed {seed} is in more than one run ({d})")
            found[seed] = m
    return dict(sorted(found.items()))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=pathlib.Path)
    parser.add_argument("--policy", default="imitation_curiosity", help="the curious policy")
    parser.add_argument("--baseline", default="imitation", help="what it must enter more than")
    parser.add_argument("--out", type=pathlib.Path, help="write the merged metrics and figure")
    args = parser.parse_args(argv)
    seeds = per_seed(args.runs)
    first = next(iter(seeds.values()))
    policies = [p for p, e in first["rooms"].items() if e["runs"]]
    for need in (args.policy, args.baseline):
        if need not in policies:
            parser.error(f"policy {need!r} is not in the runs (they have {policies})")
    if not first["rooms_while_learning"].get(args.policy, {}).get("runs"):
        parser.error(f"policy {args.policy!r} has no runs while learning: not a curious policy")
    head = [*policies, f"{args.policy} while learning"]
    print("| seed | " + " | ".join(head) + " |")
    print("|---:|" + "---:|" * len(head))
    table = {p: [] for p in head}
    for seed, m in seeds.items():
        row = [m["rooms"][p]["mean"] for p in policies]
        row.append(m["rooms_while_learning"][args.policy]["mean"])
        for p, v in zip(head, row, strict=True):
            table[p].append(v)
        print(f"| {seed} | " + " | ".join(f"{v:.2f}" for v in row) + " |")
    n = len(seeds)
    spreads = {p: spread(v) for p, v in table.items()}  # as `curio rooms --seeds` sums them up
    print(
        f"| mean ± sd ({n} seeds) | "
        + " | ".join(f"{s['mean']:.2f} ± {s['sd']:.2f}" for s in spreads.values())
        + " |"
    )
    off = np.array(table[args.policy])
    base = np.array(table[args.baseline])
    diff = off - base
    a = spreads[f"{args.policy} while learning"]["seeds_reaching_paper_M"]
    b = spreads[args.policy]["seeds_reaching_paper_M"]
    c = int(np.sum(diff > 0))
    p_c = (
        float(stats.wilcoxon(off, base, alternative="greater").pvalue)
        if n > 1 and np.any(diff != 0)
        else float("nan")
    )
    need = int(np.ceil(0.9 * n))

    def verdict(k):
        return "reproduced" if k >= need else "not reproduced"

    print()
    print(f"| count (seeds of {n}; reproduced at ≥ {need}) | result |")
    print("|---|---|")
    print(f"| A. {args.policy}'s own runs while learning ≥ {PAPER_M} | **{a}/{n}**, {verdict(a)} |")
    print(f"| B. {args.policy} learning off ≥ {PAPER_M} | **{b}/{n}**, {verdict(b)} |")
    print(
        f"| C. {args.policy} learning off > {args.baseline} learning off | **{c}/{n}**, "
        f"{verdict(c)}; {np.mean(diff):+.2f} ± {np.std(diff, ddof=1) if n > 1 else 0:.2f} rooms, "
        f"one-sided Wilcoxon p = {p_c:.3g} |"
    )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        summary = seeds_metrics(seeds, {"merged_from": [str(r) for r in args.runs]})
        (args.out / "metrics.json").write_text(json.dumps(summary, indent=1))
        rooms_seeds_plot(args.out, summary)
        dirs = [d for run in args.runs for d in (sorted(run.glob("seed_*")) or [run])]
        drawn = curves_seeds_plot(args.out, dirs)
        print(
            f"\nmerged: {args.out / 'metrics.json'}, {args.out / 'rooms_seeds.png'}"
            + (f", {args.out / 'curves_seeds.png'}" if drawn else "")
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
