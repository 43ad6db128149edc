"""Does where the load lands in the behaviour decide seed A's load spike? (issue 15)

Reads finished `curio surprise` runs of the same config with the load at different times
(`[run] curious_minutes`, so the load lands 3, 6, 9 s later), classes each seed's curious run
by what its behaviour was doing at the load's first step ("mid-rotation": the rotate policy,
else "forward"), and compares `load_spike_above_forward` (the rotation GVF's peak Z after the
load ≥ 3 × the forward GVF's) and the rotation GVF's peak between the classes: Fisher's exact
test on holds/fails and a Mann-Whitney U test on the peaks, both one-sided (forward larger).

Usage (the shipped config with curious_minutes = 2.05, 2.10, 2.15 written to c05.toml, ...):
  curio surprise --config c05.toml --seeds 10 --out runs/load_at_3s
  python scripts/surprise_load_timing.py runs/surprise10 runs/load_at_3s runs/load_at_6s ...
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np
from scipy.stats import fisher_exact, mannwhitneyu

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from curio.experiments import surprise  # noqa: E402
from curio.experiments import surprise_metrics as sm  # noqa: E402


def classify(run_dir: pathlib.Path) -> list[dict]:
    """One row per seed: the load's step, the class, the claim, the peaks."""
    rc = surprise.RunConfig(**json.loads((run_dir / "config.json").read_text())["run"])
    start = rc.payload_start
    ts = np.load(run_dir / "timeseries.npz")
    if not (ts["payload"][:, start] > 0).all() or (ts["payload"][:, start - 1] > 0).any():
        raise ValueError(f"{run_dir}: the load does not start at step {start}")
    metrics = json.loads((run_dir / "metrics.json").read_text())
    holds = metrics["claims"]["load_spike_above_forward"]["holds_per_seed"]
    spike = metrics["metrics"]["rotation_z_peak_after_payload"]["per_seed"]
    ratio = metrics["metrics"]["rotation_peak_over_forward_peak"]["per_seed"]
    rows = []
    for s in range(ts["policy"].shape[0]):
        rotating = ts["policy"][s, start] == sm.POLICY_ROTATE
        rows.append(
            dict(
                run=str(run_dir),
                load_at_s=start * rc.dt,
                seed=s,
                cls="mid-rotation" if rotating else "forward",
                holds=bool(holds[s]),
                spike=float(spike[s]),
                ratio=float(ratio[s]),
            )
        )
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="curio surprise run directories")
    p.add_argument("--json", help="write the rows and the tests to this file")
    args = p.parse_args(argv)
    rows = [r for d in args.runs for r in classify(pathlib.Path(d))]
    print("| run | load at (s) | seeds mid-rotation | `load_spike_above_forward` holds |")
    print("|---|---:|---:|---:|")
    for d in args.runs:
        sel = [r for r in rows if r["run"] == str(d)]
        mid = sum(r["cls"] == "mid-rotation" for r in sel)
        n_holds = sum(r["holds"] for r in sel)
        print(f"| {d} | {sel[0]['load_at_s']:.2f} | {mid}/{len(sel)} | {n_holds}/{len(sel)} |")
    print()
    print(
        "| class | runs | claim holds | rotation peak after the load (mean ± sd) "
        "| rotation / forward peak (claim: ≥ 3) |"
    )
    print("|---|---:|---:|---:|---:|")
    table, peaks = [], {}
    for cls in ("forward", "mid-rotation"):
        sel = [r for r in rows if r["cls"] == cls]
        n_holds = sum(r["holds"] for r in sel)
        table.append([n_holds, len(sel) - n_holds])
        peaks[cls] = [r["spike"] for r in sel]
        sd = np.std(peaks[cls], ddof=1) if len(sel) > 1 else float("nan")
        ratio = np.mean([r["ratio"] for r in sel]) if sel else float("nan")
        peak = f"{np.mean(peaks[cls]):.3f} ± {sd:.3f}"
        print(f"| {cls} | {len(sel)} | {n_holds} | {peak} | {ratio:.2f} |")
    tests = {}
    if all(sum(t) for t in table):
        tests["fisher_p"] = float(fisher_exact(table, alternative="greater").pvalue)
        tests["mannwhitney_p"] = float(
            mannwhitneyu(peaks["forward"], peaks["mid-rotation"], alternative="greater").pvalue
        )
        print(
            f"\nforward holds more often: Fisher's exact p = {tests['fisher_p']:.2f}; its peak is "
            f"larger: Mann-Whitney p = {tests['mannwhitney_p']:.2f} (one-sided)"
        )
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"rows": rows, "tests": tests}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
