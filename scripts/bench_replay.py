"""Time `curio replay` over a simulated log: seed A's two GVFs with each engine, and 1,000 GVFs.

The log is `--steps` cycles (30 ms each) of seed A's agent in the simulated pen, written once by
`curio replay LOG --simulate STEPS` in the robot's log format. Each figure comes from the command
itself, run as a user runs it (a fresh process, so its pinning to one core for small hordes and
its compiling first call are as shipped): `--repeats` runs per engine, the median and the range
of the replay's wall time (after its compiling first call) and of its real-time factor.

Usage:
  python scripts/bench_replay.py [--steps 100000] [--repeats 3] [--markdown BENCHMARKS.md]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile

from bench_horde import heading, machine

ENGINES = ("compiled", "scan", "exact")


def replay(log: pathlib.Path, *args: str) -> dict:
    """One `curio replay` run; its --json figures."""
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "figures.json"
        command = [sys.executable, "-m", "curio.cli", "replay", str(log), *args, "--json", str(out)]
        subprocess.run(command, check=True, capture_output=True, text=True)
        return json.loads(out.read_text())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--log", default="runs/bench-replay-log", help="the log (simulated if absent)")
    p.add_argument("--steps", type=int, default=100_000, help="cycles of the simulated log")
    p.add_argument("--repeats", type=int, default=3, help="runs per engine")
    p.add_argument("--gvfs", type=int, default=1000, help="questions of the wide replay (0: none)")
    p.add_argument("--markdown", metavar="FILE", help="append the table to this Markdown file")
    args = p.parse_args()
    log = pathlib.Path(args.log)
    if not log.exists():
        print(f"simulating {args.steps} cycles into {log} ...", flush=True)
        simulate = [sys.executable, "-m", "curio.cli", "replay", str(log)]
        subprocess.run([*simulate, "--simulate", str(args.steps), "--chunk", "50000"], check=True)
    print(f"machine: {machine()}")
    rows = []
    for engine in ENGINES:
        runs = [replay(log, "--chunk", "50000", "--engine", engine) for _ in range(args.repeats)]
        seconds = [r["seconds"] for r in runs]
        factor = [r["real_time_factor"] for r in runs]
        row = {
            "horde": f"the agent's, `--engine {engine}`",
            "gvfs": runs[0]["gvfs"],
            "transitions": runs[0]["transitions"],
            "seconds": f"{statistics.median(seconds):.3f} ({min(seconds):.3f}–{max(seconds):.3f})",
            "steps_s": f"{runs[0]['transitions'] / statistics.median(seconds):,.0f}",
            "factor": f"{statistics.median(factor):,.0f} ({min(factor):,.0f}–{max(factor):,.0f})",
            "error": f"{max(r['max_delta_error'] for r in runs):.3g}",
        }
        rows.append(row)
        print(row, flush=True)
    if args.gvfs:
        r = replay(log, "--gvfs", str(args.gvfs), "--chunk", "5000")
        rows.append(
            {
                "horde": "`--gvfs` (`FastHorde`)",
                "gvfs": r["gvfs"],
                "transitions": r["transitions"],
                "seconds": f"{r['seconds']:.1f}",
                "steps_s": f"{r['steps_per_second']:,.0f}",
                "factor": f"{r['real_time_factor']:,.0f}",
                "error": "—",
            }
        )
        print(rows[-1], flush=True)
    head = (
        "| horde | GVFs | transitions | wall s, median (range) | steps/s | × real time, median "
        "(range) | max \\|replayed δ − logged δ\\| |\n|---|---:|---:|---:|---:|---:|---:|\n"
    )
    body = "".join(
        f"| {r['horde']} | {r['gvfs']} | {r['transitions']:,} | {r['seconds']} | {r['steps_s']} | "
        f"{r['factor']} | {r['error']} |\n"
        for r in rows
    )
    print(head + body)
    if args.markdown:
        command = "python scripts/bench_replay.py " + " ".join(sys.argv[1:])
        with open(args.markdown, "a") as f:
            f.write(
                heading("Replay", command, level="####") + f"- {args.repeats} runs per engine of "
                f"`curio replay {log} --chunk 50000 --engine E`\n\n" + head + body
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
