"""How much ground each policy's evaluation runs cover, per seed: claim C′ of docs/rooms.md.

    python scripts/rooms_coverage.py R_a/seed_0 R_a/seed_1 ... [--cell 0.25] [--json FILE]

Each argument is a single `curio rooms` run directory (a seed's, under `curio rooms --seeds`)
whose step-1 checkpoint holds the networks of its trained policies, `imitation` and
`imitation_curiosity` among them. Each
policy's Q-network drives the evaluation's runs again, learning off, with ε `evaluation.epsilon`
and the key `curio rooms` gives that policy (`fold_in(k_eval, POLICIES.index(name))`), on the
worlds of the code that runs this script. A run's coverage is the number of distinct cells of a
`--cell` m grid its (x, y) after each decision falls in; a policy's, the mean over its runs.
Printed per seed: each policy's coverage and rooms entered (the latter to check the runs against
the run's own `metrics.json`); then the count of seeds on which `imitation_curiosity` covers more
than `imitation`, reproduced at ≥ 9 of 10, with a one-sided Wilcoxon signed-rank test (SciPy).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import textwrap

import jax
import numpy as np
from scipy import stats

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from curio.agents.checkpoint import Checkpointer  # noqa: E402
from curio.experiments import rooms  # noqa: E402
from curio.experiments.rooms.config import POLICIES  # noqa: E402

COMPARED = ("imitation", "imitation_curiosity")


def coverage(poses: np.ndarray, cell: float) -> np.ndarray:
    """Distinct grid cells visited per run, from (x, y) [decisions, runs, 2]."""
    cells = np.floor(poses / cell).astype(np.int64)  # [T, R, 2]
    return np.array(
        [len({(int(a), int(b)) for a, b in cells[:, r]}) for r in range(cells.shape[1])]
    )


def one_seed(run: pathlib.Path, cell: float) -> dict:
    config = rooms.with_world_speeds(rooms.load_config(run / "config.toml"))
    setup = rooms.make_setup(config)
    # the run's keys as `curio rooms` splits them: demo, init, model, imitation, curious, eval
    _, k_init, _, _, _, k_eval = jax.random.split(jax.random.key(config.seed), 6)
    fresh = setup.learner.init(k_init)
    # step 1 holds every trained policy of the run's list (`curio rooms` saves them all)
    trained = [n for n in config.evaluation.policies if n not in ("random", "demonstrator")]
    missing = [n for n in COMPARED if n not in trained]
    if missing:
        raise SystemExit(f"{run}: its policies {trained} lack {missing}; this compares {COMPARED}")
    like = {name: {"model": fresh.model, "q": fresh.q} for name in trained}
    with Checkpointer(run / "checkpoints", max_to_keep=None) as ckpt:
        saved = ckpt.restore(1, like)
    logged = json.loads((run / "metrics.json").read_text())["rooms"]
    out = {"seed": config.seed, "run": str(run)}
    for name in COMPARED:
        k_policy = jax.random.fold_in(k_eval, POLICIES.index(name))
        entered, poses = rooms.evaluate(k_policy, saved[name]["q"], setup=setup, kind="q")
        covered = coverage(np.asarray(poses), cell)
        out[name] = {
            "coverage": float(covered.mean()),
            "coverage_per_run": covered.tolist(),
            "rooms": float(np.sum(np.asarray(entered), -1).mean()),
            "rooms_logged": logged[name]["mean"],
        }
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="`curio rooms` run directories, one a seed")
    p.add_argument("--cell", type=float, default=0.25, help="the grid's cell, m (default 0.25)")
    p.add_argument("--json", default=None, help="write the per-seed results to this file")
    p.add_argument("--figure", default=None, help="draw the per-seed coverage to this PNG")
    args = p.parse_args(argv)
    if not args.cell > 0:
        p.error(f"--cell must be a positive number of metres, got {args.cell}")
    rows = []
    print(
        f"{'seed':>4}  {'imitation':>22}  {'imitation_curiosity':>22}   "
        "(coverage in cells of "
        f"{args.cell} m, mean of the runs; rooms entered now / in the run's metrics.json)"
    )
    for run in map(pathlib.Path, args.runs):
        r = one_seed(run, args.cell)
        rows.append(r)
        a, b = r["imitation"], r["imitation_curiosity"]
        print(
            f"{r['seed']:>4}  {a['coverage']:7.1f} ({a['rooms']:.2f}/{a['rooms_logged']:.2f})"
            f"      {b['coverage']:7.1f} ({b['rooms']:.2f}/{b['rooms_logged']:.2f})",
            flush=True,
        )
    diff = np.array(
        [r["imitation_curiosity"]["coverage"] - r["imitation"]["coverage"] for r in rows]
    )
    more = int(np.sum(diff > 0))
    line = f"C′: imitation_curiosity covers more than imitation on {more} of {len(rows)} seeds"
    line += (
        f" (difference {diff.mean():+.1f} ± {diff.std(ddof=1) if len(rows) > 1 else 0:.1f} cells)"
    )
    if len(rows) > 1 and np.any(diff != 0):
        p_value = stats.wilcoxon(diff, alternative="greater").pvalue
        line += f"; one-sided Wilcoxon p = {p_value:.3g}"
    reproduced = len(rows) >= 10 and more >= 0.9 * len(rows)
    print(line + ("; reproduced" if reproduced else "; not reproduced"))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"cell": args.cell, "seeds": rows}, indent=2))
    if args.figure:
        draw(rows, args.cell, line, args.figure)
    return 0


def draw(rows: list[dict], cell: float, title: str, path: str) -> None:
    """Each seed's coverage under both policies (a line joins a seed's pair), runs as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    rng = np.random.default_rng(0)
    for x, name in enumerate(COMPARED):
        for r in rows:
            runs = r[name]["coverage_per_run"]
            ax.scatter(
                x + 0.25 + rng.uniform(-0.05, 0.05, len(runs)), runs, s=6, alpha=0.25, color="grey"
            )
    for r in rows:
        ax.plot([0, 1], [r[n]["coverage"] for n in COMPARED], "o-", color="tab:blue", alpha=0.7)
    ax.set_xticks([0, 1], list(COMPARED))
    ax.set_xlim(-0.4, 1.5)
    ax.set_ylabel(f"cells of {cell} m visited in a 240 s run")
    ax.set_title(
        f"Coverage, learning off: each seed's mean of its runs (blue, {len(rows)} seeds)\n"
        "and the runs themselves (grey)",
        fontsize=10,
    )
    fig.text(0.5, 0.01, "\n".join(textwrap.wrap(title, 95)), ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
