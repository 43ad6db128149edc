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

Per cause it gives the count, p50, p99 and maximum of the stop latency, and for the slowest
stops who decided them (the driver's own hold — latch, stale, camera, port — or the agent's
watchdog, whose stop the driver forwards) and when, from `stops.json` and the fake's receipts;
the driver's and the fake's scheduling (real-time, nice or normal) and the driver's longest
gap between two looks at its deadlines; memory growth from a least-squares line through the
samples after warm-up, over the whole run and over its second half (whether it levels off).

`--probe` runs the agent under `scripts/memory_probe.py`, which watches its memory from inside
(resident memory split into anonymous and file-backed pages, the Python objects `tracemalloc`
traces, glibc malloc's bytes in use and kept free), and adds each part's growth to the table and
the source lines whose Python allocations grew most to the printout: where the agent's growth
comes from. `tracemalloc` slows the agent's Python, so a probed run's step times are not the
plain run's.

`--hogs N` starts N busy Python processes beside it (`while 1: pass`), for a loaded machine that
can be reproduced; the load average before and after is printed either way.

Not in it: agent_kill (it ends the run; `tests/robot/test_driver.py` kills the agent), cliff
and wheel_drop (they hold the wheels until an operator acknowledges).

Usage:
  python scripts/soak_robot.py --minutes 60 [--model create2] [--hogs 2] [--probe]
                                [--markdown BENCHMARKS.md]
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import numpy as np
from bench_horde import command_line, heading, machine
from memory_probe import status_mb

ROOT = pathlib.Path(__file__).resolve().parents[1]


def rss_mb(pid: int) -> float | None:
    """The resident memory of process `pid`, MB (None once it is gone)."""
    try:
        return status_mb(pid).get("rss_mb")
    except OSError:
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


def final_after(minutes: float) -> float:
    """s after the agent's start of the probe's second snapshot: before the loop's end (its
    start-up takes 15-30 s), at least a minute after the baseline's (120 s)."""
    return max(180.0, minutes * 60 - 30)


def growth(samples: list[tuple[float, float]], skip_s: float) -> float | None:
    """MB an hour: the slope of a least-squares line through the samples after `skip_s` s (None
    for less than a minute of them)."""
    late = [(t, m) for t, m in samples if t >= skip_s]
    if len(late) < 3 or late[-1][0] - late[0][0] < 60:
        return None
    t = np.array([x for x, _ in late])
    m = np.array([y for _, y in late])
    return float(np.polyfit(t, m, 1)[0] * 3600)


def second_half(samples: list[tuple[float, float]], skip_s: float) -> float | None:
    """`growth` over the second half of the samples after `skip_s`: near 0 when memory has
    levelled off, near the whole run's when it grows steadily."""
    late = [(t, m) for t, m in samples if t >= skip_s]
    if not late:
        return None
    middle = (late[0][0] + late[-1][0]) / 2
    return growth(late, middle)


CAUSES = {  # fault kind -> the stop cause it is measured under (as curio.robot.cli)
    "stall": "stale_sensors",
    "camera_freeze": "dead_camera",
    "camera_loss": "dead_camera",
    "agent_hang": "agent_hang",
}


class Steal(threading.Thread):
    """Samples the time the hypervisor took this machine's CPUs away (/proc/stat's `steal`)
    every 50 ms: a stop that took long while its processes were not even on a CPU says so."""

    def __init__(self):
        super().__init__(name="steal", daemon=True)
        self.samples: list[tuple[float, float]] = []  # (monotonic s, stolen CPU-seconds so far)
        self.ncpu = os.cpu_count() or 1
        self._done = threading.Event()

    @staticmethod
    def read() -> float:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0

    def run(self) -> None:
        while not self._done.wait(0.05):
            self.samples.append((time.monotonic(), self.read()))

    def close(self) -> None:
        self._done.set()
        self.join(1.0)

    def during(self, t0: float, t1: float) -> float:
        """ms a CPU was stolen on average between t0 and t1 (sampled at 50 ms either side)."""
        times = [t for t, _ in self.samples]
        i = max(bisect.bisect_right(times, t0) - 1, 0)
        j = min(bisect.bisect_left(times, t1), len(times) - 1)
        if not self.samples or j <= i:
            return 0.0
        return (self.samples[j][1] - self.samples[i][1]) / self.ncpu * 1e3

    def total(self) -> float:
        return 0.0 if len(self.samples) < 2 else self.samples[-1][1] - self.samples[0][1]


def fake_stalls(out: pathlib.Path) -> list[tuple[float, float]]:
    """(start, end) monotonic s of the fake's loop turns that kept it from reading its port for
    over 20 ms (its `slow_turns.jsonl`): a stop received late in one waited on the fake."""
    path = out / "fake" / "slow_turns.jsonl"
    if not path.exists():
        return []
    stalls = []
    with open(path) as f:
        for row in map(json.loads, f):
            ms = sum(v for k, v in row.items() if k != "t" and v > 0)
            stalls.append((row["t"], row["t"] + ms / 1e3))
    return stalls


def stop_trails(out: pathlib.Path) -> dict[str, list[tuple[float, str, float, float]]]:
    """Per cause, each fault's (stop latency ms at the fake's wheels, who decided the stop first
    and when, the fault's time, ms from the fault to that decision), from the run's `stops.json`
    and the fake's `drive_receipts.jsonl`."""
    trail = json.loads((out / "stops.json").read_text())
    with open(out / "fake" / "drive_receipts.jsonl") as f:
        zeros = sorted(r["t"] for r in map(json.loads, f) if r["right"] == 0 == r["left"])
    deciders = sorted(
        [(t, f"driver:{c}") for t, c in trail["driver"]]
        + [(t, f"watchdog:{r}") for t, r in trail["watchdog"]]
    )
    times = [t for t, _ in deciders]

    def first(t0: float) -> tuple[float, str, float, float]:
        k = bisect.bisect_left(zeros, t0)
        latency = (zeros[k] - t0) * 1e3 if k < len(zeros) else math.inf
        j = bisect.bisect_left(times, t0)
        decided = (deciders[j][0] - t0) * 1e3 if j < len(times) else math.inf
        who = f"{deciders[j][1]} at {decided:.0f} ms" if j < len(times) else "-"
        # a stop the wheels already had (the agent's own zero command) was decided by no one
        return latency, who, t0, min(decided, latency)

    out_: dict[str, list[tuple[float, str, float, float]]] = {}
    for event in trail["faults"]:
        cause = CAUSES.get(event["kind"])
        if cause is not None:
            out_.setdefault(cause, []).append(first(event["t_start"]))
    for _, back in trail["outages"]:
        out_.setdefault("port_outage", []).append(first(back))
    return out_


def load() -> str:
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="how long the run lasts")
    parser.add_argument("--model", default="create2", choices=("create1", "create2"))
    parser.add_argument("--sample", type=float, default=10.0, help="s between memory samples")
    parser.add_argument(
        "--hogs", type=int, default=0, help="busy Python processes to run beside it (a load)"
    )
    parser.add_argument(
        "--probe", action="store_true", help="watch the agent's memory from inside (memory_probe)"
    )
    parser.add_argument("--out", help="keep the run here (default: a temporary directory)")
    parser.add_argument("--markdown", metavar="FILE", help="append the table to FILE")
    args = parser.parse_args(argv)
    if not args.minutes > 0:
        parser.error("--minutes must be positive")
    invocation = command_line()
    print(f"machine: {machine()}\ncommand: {invocation}")
    tmp = None
    if args.out:
        out = pathlib.Path(args.out)
    else:
        tmp = tempfile.TemporaryDirectory()
        out = pathlib.Path(tmp.name) / "soak"
    duration = args.minutes * 60
    probe_path = out.parent / f"{out.name}.memory.jsonl"
    prefix = [sys.executable]
    if args.probe:
        probe_path.parent.mkdir(parents=True, exist_ok=True)
        probe_path.unlink(missing_ok=True)
        prefix += [
            str(ROOT / "scripts" / "memory_probe.py"), "--out", str(probe_path),
            "--every", str(args.sample), "--baseline-after", "120",
            # the second snapshot before the loop's end (its start-up takes 15-30 s)
            "--final-after", str(final_after(args.minutes)), "--",
        ]  # fmt: skip
    command = [
        *prefix, "-m", "curio.cli", "robot", "--port", "fake", "--camera", "fake",
        "--faults", "all", "--model", args.model, "--duration", str(duration), "--out",
        str(out), "--quiet", "--overwrite",
    ]  # fmt: skip
    hogs = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(args.hogs)]
    load_before = load()
    steal = Steal()
    steal.start()
    started = time.monotonic()
    log_path = out.parent / f"{out.name}.stderr"
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        code = _soak(args, command, out, log_path, started, load_before, invocation, steal)
    finally:
        steal.close()
        for hog in hogs:
            hog.kill()
            hog.wait()
        if tmp is not None:
            tmp.cleanup()
    return code


def _soak(args, command, out, log_path, started, load_before, invocation, steal) -> int:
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
    load_after = load()
    metrics_path = out / "metrics.json"
    if proc.returncode != 0 or not metrics_path.exists():
        print(f"the run failed (exit {proc.returncode}); its stderr:")
        print(log_path.read_text()[-4000:])
        return 1
    m = json.loads(metrics_path.read_text())
    warm = (running_at or 0.0) + 60.0  # a minute after the loop started: JAX's caches are full
    # the samples while the loop ran: its end (the last checkpoint, the log's flush, the
    # metrics) allocates for a few seconds, which is not growth over the hours
    end = (running_at or 0.0) + args.minutes * 60
    if args.probe:  # and before the probe's second snapshot, whose copy of the traces is RSS too
        end = min(end, final_after(args.minutes))
    agent_mem = [(t, mb) for t, mb in agent_mem if t <= end]
    driver_mem = [(t, mb) for t, mb in driver_mem if t <= end]
    agent_growth, driver_growth = growth(agent_mem, warm), growth(driver_mem, warm)
    agent_late = second_half(agent_mem, warm)
    trail = json.loads((out / "stops.json").read_text())
    trails = stop_trails(out)
    lost = m["log_lost"]
    print(f"\nran {args.minutes:g} min of cycles ({wall / 60:.1f} min wall with start-up)")
    print(json.dumps(m, indent=2))
    stalls = fake_stalls(out)

    def fake_stalled(t0: float, decided: float, latency: float) -> bool:
        """Whether the fake's loop was stalled between the stop's decision and its receipt."""
        a, b = t0 + decided / 1e3, t0 + min(latency, 1e4) / 1e3
        return any(s < b and e > a for s, e in stalls)

    print("\nthe slowest stops per cause (latency, who decided first, CPU stolen meanwhile):")
    for cause, values in sorted(trails.items()):
        for latency, who, t0, decided in sorted(values, key=lambda v: -v[0])[:3]:
            stolen = steal.during(t0, t0 + min(latency, 1e4) / 1e3)
            late = (
                ", the fake's loop stalled before it read it"
                if fake_stalled(t0, decided, latency)
                else ""
            )
            print(f"  {cause}: {latency:.1f} ms, {who}, {stolen:.0f} ms stolen{late}")
    slow = [
        (
            latency,
            steal.during(t0, t0 + min(latency, 1e4) / 1e3),
            fake_stalled(t0, decided, latency),
        )
        for values in trails.values()
        for latency, _, t0, decided in values
        if latency > 100
    ]
    rows = [
        f"| cycles | {m['cycles']} (period p99 {m['cycle_period_ms']['p99']:.1f} ms, "
        f"step p99 {m['compute_ms']['p99']:.1f} ms, {m['overruns']} overruns) |",
        f"| faults injected | {sum(m['faults_injected'].values())}: "
        + ", ".join(f"{k} {v}" for k, v in sorted(m["faults_injected"].items()))
        + " |",
    ]
    for cause, values in sorted(trails.items()):
        finite = np.array([v for v, _, _, _ in values if math.isfinite(v)])
        decided = np.array([d for _, _, _, d in values if math.isfinite(d)])
        never = len(values) - len(finite)
        p50, p99, top = (
            (np.percentile(finite, 50), np.percentile(finite, 99), finite.max())
            if len(finite)
            else (None, None, None)
        )
        rows.append(
            f"| stops: {cause} | {len(values)} (never stopped {never}), p50 {_f(p50)} ms, "
            f"p99 {_f(p99)} ms, max {_f(top)} ms; decided by max "
            f"{_f(decided.max() if len(decided) else None)} ms |"
        )
    for cause, s in sorted((m.get("stop_latency_ms") or {}).items()):
        if cause not in trails:  # the loop's own holds, measured from when it saw them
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
        f"| memory, agent | {_mem(agent_mem)}, growth {_f(agent_growth)} MB/h after warm-up, "
        f"{_f(agent_late)} MB/h over its second half |",
        f"| memory, driver | {_mem(driver_mem)}, growth {_f(driver_growth)} MB/h |",
        *probe_rows(out.parent / f"{out.name}.memory.jsonl", started, warm, end),
        f"| scheduling | driver {trail['priority']['driver']}, fake "
        f"{trail['priority']['fake']}; the driver's longest gap between looks "
        f"{_f(trail['driver_max_gap_ms'])} ms |",
        f"| stops over 100 ms at the wheels | {len(slow)}: {sum(f for _, _, f in slow)} waited "
        f"on the fake's own loop (a turn of it over 20 ms between the decision and the receipt), "
        f"{sum(st >= 20 for _, st, _ in slow)} had ≥ 20 ms of CPU stolen by the hypervisor; "
        f"{len(stalls)} turns of the fake's loop over 20 ms, the longest "
        f"{max(((e - s) * 1e3 for s, e in stalls), default=0):.0f} ms |",
        f"| load average | {load_before} before, {load_after} after"
        + (f"; {args.hogs} busy Python processes beside it" if args.hogs else "")
        + " |",
    ]
    text = "| what | measured |\n|---|---|\n" + "\n".join(rows) + "\n"
    print()
    print(text)
    if args.markdown:
        title = f"Robot soak on the fake Create ({args.model}), every fault, {args.minutes:g} min"
        with open(args.markdown, "a") as f:
            f.write(heading(title, invocation) + "\n" + text)
    return 0


PARTS = {  # memory_probe.py's fields, as the table names them
    "rss_mb": "resident",
    "anon_mb": "anonymous pages",
    "file_mb": "file-backed pages",
    "python_mb": "Python objects (tracemalloc)",
    "malloc_used_mb": "malloc in use",
    "malloc_free_mb": "malloc kept free",
    "malloc_mmap_mb": "malloc's whole mappings",
}


def probe_rows(path: pathlib.Path, started: float, warm: float, end: float) -> list[str]:
    """The table's rows for a probed run (`--probe`): each part of the agent's memory, first and
    last sample and its growth after warm-up and over the second half; the lines whose Python
    allocations grew most are printed. No rows for a run without the probe."""
    if not path.exists():
        return []
    with open(path) as f:
        samples = [json.loads(line) for line in f if line.strip()]
    samples = [s for s in samples if s["t"] - started <= end]  # while the loop ran
    if not samples:
        return []
    parts = []
    for key, name in PARTS.items():
        series = [(s["t"] - started, s[key]) for s in samples if key in s]
        if series:
            parts.append(
                f"{name} {series[0][1]:.0f} → {series[-1][1]:.0f} MB, "
                f"{_f(growth(series, warm))} / {_f(second_half(series, warm))} MB/h"
            )
    # counted after the warm-up: the loop freezes what its start made (gc.freeze), and the
    # collector then tracks only what came after
    objects = [s["gc_objects"] for s in samples if "gc_objects" in s and s["t"] - started >= warm]
    if objects:
        parts.append(f"objects the collector tracks {objects[0]} → {objects[-1]} after warm-up")
    top_path = path.parent / f"{path.stem}.top.json"  # as memory_probe.py names it
    if top_path.exists():
        top = json.loads(top_path.read_text())
        if top.get("top"):
            print(
                f"\nthe agent's Python allocations that grew most over the "
                f"{top['seconds_since_baseline']:.0f} s after its baseline "
                f"({top['python_growth_mb']:+.1f} MB in all):"
            )
            for row in top["top"][:15]:
                print(
                    f"  {row['growth_mb']:+8.2f} MB ({row['blocks_growth']:+d} blocks, now "
                    f"{row['size_mb']:.2f} MB) {row['where']}"
                )
    return [
        "| memory, agent, by part (first → last sample; growth after warm-up / over its second "
        "half) | " + "; ".join(parts) + " |"
    ]


def _f(value) -> str:
    return "-" if value is None else f"{value:.1f}"


def _mem(series) -> str:
    if not series:
        return "-"
    return f"{series[0][1]:.0f} → {series[-1][1]:.0f} MB (max {max(m for _, m in series):.0f})"


if __name__ == "__main__":
    sys.exit(main())
