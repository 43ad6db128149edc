"""Soak the robot shell: a long `curio robot` run on the fake Create with every fault, again and
again at random times, watching what it costs.

It runs

    curio robot --port fake --camera fake --faults all --duration S --model M --quiet

(every fault of `--faults all` once every 15 s, each round jittered with its own seed: noise,
bad checksums, dropped bytes, stalls, port outages, a frozen and a lost camera, the agent hung
with the GIL held, payloads), samples the resident memory of the agent process and of its
driver process every `--sample` seconds, and prints from the run's `metrics.json`: cycles,
stops by cause with their latencies, port outages, records lost, parse errors, and memory
growth (from the first sample after warm-up to the last, MB an hour). Not part of CI.

Not in it: agent_kill (it ends the run; `tests/robot/test_driver.py` kills the agent), cliff
and wheel_drop (they hold the wheels until an operator acknowledges).

Usage:
  python scripts/soak_robot.py --minutes 60 [--model create2] [--markdown BENCHMARKS.md]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_horde import heading, machine

ROOT = pathlib.Path(__file__).resolve().parents[1]


def rss_mb(pid: int) -> float | None:
    """The resident memory of process `pid`, MB (None once it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def children(pid: int) -> list[int]:
    out = []
    for task in pathlib.Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def driver_pid(pid: int) -> int | None:
    for child in children(pid):
        try:
            cmd = pathlib.Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"curio.robot.driver" in cmd:
            return child
    return None


def growth(samples: list[tuple[float, float]], skip_s: float) -> float | None:
    """MB an hour from the first sample after `skip_s` s to the last."""
    late = [(t, m) for t, m in samples if t >= skip_s]
    if len(late) < 2 or late[-1][0] - late[0][0] < 60:
        return None
    (t0, m0), (t1, m1) = late[0], late[-1]
    return (m1 - m0) / (t1 - t0) * 3600


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="how long the run lasts")
    parser.add_argument("--model", default="create2", choices=("create1", "create2"))
    parser.add_argument("--sample", type=float, default=10.0, help="s between memory samples")
    parser.add_argument("--out", help="keep the run here (default: a temporary directory)")
    parser.add_argument("--markdown", metavar="FILE", help="append the table to FILE")
    args = parser.parse_args(argv)
    if not args.minutes > 0:
        parser.error("--minutes must be positive")
    invocation = "python " + " ".join([os.path.relpath(sys.argv[0]), *sys.argv[1:]])
    print(f"machine: {machine()}\ncommand: {invocation}")
    tmp = None
    if args.out:
        out = pathlib.Path(args.out)
    else:
        tmp = tempfile.TemporaryDirectory()
        out = pathlib.Path(tmp.name) / "soak"
    duration = args.minutes * 60
    command = [
        sys.executable, "-m", "curio.cli", "robot", "--port", "fake", "--camera", "fake",
        "--faults", "all", "--model", args.model, "--duration", str(duration), "--out",
        str(out), "--quiet", "--overwrite",
    ]  # fmt: skip
    started = time.monotonic()
    log_path = out.parent / f"{out.name}.stderr"
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "w") as stderr:
        proc = subprocess.Popen(command, cwd=ROOT, stdout=stderr, stderr=stderr)
        agent_mem: list[tuple[float, float]] = []
        driver_mem: list[tuple[float, float]] = []
        running_at = None
        while proc.poll() is None:
            time.sleep(args.sample)
            t = time.monotonic() - started
            if running_at is None and "curio robot: running" in log_path.read_text():
                running_at = t
            for pid, series in ((proc.pid, agent_mem), (driver_pid(proc.pid), driver_mem)):
                mb = rss_mb(pid) if pid else None
                if mb is not None:
                    series.append((t, mb))
    wall = time.monotonic() - started
    metrics_path = out / "metrics.json"
    if proc.returncode != 0 or not metrics_path.exists():
        print(f"the run failed (exit {proc.returncode}); its stderr:")
        print(log_path.read_text()[-4000:])
        return 1
    m = json.loads(metrics_path.read_text())
    warm = (running_at or 0.0) + 60.0  # a minute after the loop started: JAX's caches are full
    agent_growth, driver_growth = growth(agent_mem, warm), growth(driver_mem, warm)
    stops = m.get("stop_latency_ms") or {}
    lost = m["log_lost"]
    print(f"\nran {args.minutes:g} min of cycles ({wall / 60:.1f} min wall with start-up)")
    print(json.dumps(m, indent=2))
    rows = [
        f"| cycles | {m['cycles']} (period p99 {m['cycle_period_ms']['p99']:.1f} ms, "
        f"step p99 {m['compute_ms']['p99']:.1f} ms, {m['overruns']} overruns) |",
        f"| faults injected | {sum(m['faults_injected'].values())}: "
        + ", ".join(f"{k} {v}" for k, v in sorted(m["faults_injected"].items()))
        + " |",
    ]
    for cause, s in sorted(stops.items()):
        rows.append(
            f"| stops: {cause} | {s['count']} (never stopped {s['never_stopped']}), p50 "
            f"{_f(s['p50'])} ms, max {_f(s['max'])} ms |"
        )
    outages = m["port_outages_ms"]
    if outages:
        rows.append(
            f"| port outages | {len(outages)}, {min(outages):.0f}–{max(outages):.0f} ms long |"
        )
    rows += [
        f"| records lost | {lost['appended'] - lost['read_back']} of {lost['appended']} "
        f"(failed chunks {lost['failed_chunks']}, skipped {lost['skipped_chunks']}, "
        f"gaps {len(lost['gaps'])}) |",
        f"| parse errors | {m['parse_errors']} frames, {m['discarded_bytes']} bytes discarded, "
        f"{m['out_of_range_frames']} frames out of range |",
        f"| reconnects, driver restarts | {m['reconnects']}, {m['driver_restarts']} |",
        f"| memory, agent | {_mem(agent_mem)}, growth {_f(agent_growth)} MB/h after warm-up |",
        f"| memory, driver | {_mem(driver_mem)}, growth {_f(driver_growth)} MB/h |",
    ]
    text = "| what | measured |\n|---|---|\n" + "\n".join(rows) + "\n"
    print()
    print(text)
    if args.markdown:
        title = f"Robot soak on the fake Create ({args.model}), every fault, {args.minutes:g} min"
        with open(args.markdown, "a") as f:
            f.write(heading(title, invocation) + "\n" + text)
    if tmp is not None:
        tmp.cleanup()
    return 0


def _f(value) -> str:
    return "-" if value is None else f"{value:.1f}"


def _mem(series) -> str:
    if not series:
        return "-"
    return f"{series[0][1]:.0f} → {series[-1][1]:.0f} MB (max {max(m for _, m in series):.0f})"


if __name__ == "__main__":
    sys.exit(main())
