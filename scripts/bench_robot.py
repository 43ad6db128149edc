"""Run `curio robot` on the fake Create with every fault and check the robot shell's targets.

For each model it runs

    curio robot --port fake --camera fake --faults all --duration S --model M --quiet

with seed A's surprise agent (`configs/robot_create.toml`), reads the run's `metrics.json` and
prints it against the targets: cycle period p99 ≤ 31 ms, agent step p99 ≤ 10 ms, wheels
stopped ≤ 100 ms after every fault, by cause (measured by the fake from the fault's start, or
for a port outage from the moment the port was back, to the first Drive Direct (0, 0) it
receives), no crash, and every cycle logged. The fake runs in a
child process on the same machine, so its simulation shares the cores with the loop.

Usage:
  python scripts/bench_robot.py [--duration 60] [--models create1,create2] [--markdown FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shlex
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_horde import command_line, heading, machine

ROOT = pathlib.Path(__file__).resolve().parents[1]
TARGETS = {"period_p99_ms": 31.0, "compute_p99_ms": 10.0, "stop_latency_ms": 100.0}


def run_one(model: str, duration: float, out: pathlib.Path) -> tuple[list[str], int, dict, float]:
    command = [
        sys.executable,
        "-m",
        "curio.cli",
        "robot",
        "--port",
        "fake",
        "--camera",
        "fake",
        "--faults",
        "all",
        "--model",
        model,
        "--duration",
        str(duration),
        "--out",
        str(out),
        "--quiet",
    ]
    started = time.perf_counter()
    proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr[-4000:])
    path = out / "metrics.json"
    metrics = json.loads(path.read_text()) if path.exists() else {}
    return command, proc.returncode, metrics, wall


def sleep_lateness(seconds: float = 10.0, period: float = 0.03) -> dict[str, float]:
    """How late a bare `time.sleep` loop on absolute deadlines wakes on this machine now, ms.

    The loop cannot start its cycles more punctually than the OS wakes a sleeping process: on
    a busy machine this, not the loop, decides the period's p99.
    """
    import numpy as np

    t0, late = time.monotonic(), []
    for k in range(1, round(seconds / period)):
        deadline = t0 + k * period
        time.sleep(max(0.0, deadline - time.monotonic()))
        late.append((time.monotonic() - deadline) * 1e3)
    return {
        "p50": float(np.percentile(late, 50)),
        "p99": float(np.percentile(late, 99)),
        "max": float(max(late)),
    }


def worst_stops(m: dict) -> dict[str, float | None]:
    """The longest stop of each cause, ms (from `metrics.json`'s `stop_latency_ms`)."""
    by_cause = m.get("stop_latency_ms") or {}
    return {
        cause: (None if s["never_stopped"] else s["max"]) for cause, s in sorted(by_cause.items())
    }


def verdicts(code: int, m: dict) -> dict[str, bool]:
    worst = worst_stops(m)
    return {
        "period p99 ≤ 31 ms": bool(m) and m["cycle_period_ms"]["p99"] <= TARGETS["period_p99_ms"],
        "step p99 ≤ 10 ms": bool(m) and m["compute_ms"]["p99"] <= TARGETS["compute_p99_ms"],
        "every stop ≤ 100 ms": bool(worst)
        and all(v is not None and v <= TARGETS["stop_latency_ms"] for v in worst.values()),
        "no crash": code == 0,
        "every cycle logged": bool(m) and m["log_records"] == m["cycles"],
    }


def _met(ok: dict[str, bool]) -> str:
    missed = [name for name, good in ok.items() if not good]
    return "no: " + ", ".join(missed) if missed else "yes"


def _f(value) -> str:
    return "-" if value is None else f"{value:.1f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="seconds a run")
    parser.add_argument("--models", default="create1,create2", help="comma-separated models")
    parser.add_argument("--markdown", metavar="FILE", help="append the table to FILE")
    args = parser.parse_args(argv)
    models = [m for m in args.models.split(",") if m]
    if not models or not set(models) <= {"create1", "create2"} or not args.duration > 0:
        parser.error("--models: create1 and/or create2; --duration: positive seconds")

    invocation = command_line()
    print(f"machine: {machine()}")
    print(f"command: {invocation}")
    load = os.getloadavg()
    load_before = f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    print(f"load average before: {load_before}")
    base = sleep_lateness()
    baseline = (
        f"a bare 30 ms sleep loop wakes late by p50 {base['p50']:.2f} / p99 {base['p99']:.2f} / "
        f"max {base['max']:.1f} ms"
    )
    print(f"baseline: {baseline}")
    rows, all_ok = [], True
    with tempfile.TemporaryDirectory() as tmp:
        for model in models:
            command, code, m, wall = run_one(model, args.duration, pathlib.Path(tmp) / model)
            shown = shlex.join(["curio", *command[3:]]).replace(str(tmp), "TMP")
            print(f"\n{model}: {shown}  (exit {code}, {wall:.0f} s wall)")
            if m:
                print(json.dumps(m, indent=2))
            ok = verdicts(code, m)
            all_ok &= all(ok.values())
            for name, good in ok.items():
                print(f"  {'ok  ' if good else 'MISS'} {name}")
            if m:
                rows.append(
                    f"| {model} | {m['cycles']} | {_f(m['cycle_period_ms']['p50'])} / "
                    f"{_f(m['cycle_period_ms']['p99'])} / {_f(m['cycle_period_ms']['max'])} | "
                    f"{_f(m['compute_ms']['p50'])} / {_f(m['compute_ms']['p99'])} / "
                    f"{_f(m['compute_ms']['max'])} | {m['overruns']} | "
                    f"{sum(m['faults_injected'].values())} | {m['stale_stops']} | "
                    f"{', '.join(f'{c} {_f(v)}' for c, v in worst_stops(m).items())} | "
                    f"{m['parse_errors']} | {m['reconnects']} | "
                    f"{m['log_records']} | {_met(ok)} |"
                )
            else:
                rows.append(f"| {model} | crashed (exit {code}) |" + " |" * 10)
    load = os.getloadavg()
    print(f"\nload average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    head = (
        "| model | cycles | period ms p50 / p99 / max | step ms p50 / p99 / max | overruns "
        "| faults | stale stops | longest stop by cause, ms | parse errors | reconnects | records "
        "| targets met |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n"
    )
    text = head + "\n".join(rows) + "\n"
    print()
    print(text)
    if args.markdown:
        title = f"Robot shell on the fake Create, every fault, {args.duration:.0f} s"
        with open(args.markdown, "a") as f:
            f.write(
                heading(title, invocation)
                + f"- load average before: {load_before}; baseline: {baseline}\n"
                f"- targets: period p99 ≤ 31 ms, step p99 ≤ 10 ms, every stop ≤ 100 ms after "
                "its fault, no crash, log_records == cycles\n\n"
            )
            f.write(text)
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
