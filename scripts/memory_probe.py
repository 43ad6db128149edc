"""Run a Python module with its memory watched from inside: where the resident memory goes.

    python scripts/memory_probe.py --out FILE.jsonl [--every 10] [--baseline-after 120] \\
        [--final-after S] [--frames 1] [--top 25] -- -m curio.cli robot --port fake ...

The probe starts `tracemalloc` before the module is imported, then runs it (`runpy`) in this
process, as `python -m MODULE ARGS` would, with a daemon thread that writes one JSON line every
`--every` seconds:

- `rss_mb`, `anon_mb`, `file_mb`, `shmem_mb`: the process's resident memory and its split into
  anonymous pages (heaps, arenas, buffers), file-backed pages (libraries, mapped files) and
  shared memory, from /proc/self/status;
- `python_mb`: the Python objects' memory that `tracemalloc` traces (everything Python allocated
  after the probe started, pymalloc's small objects included);
- `malloc_used_mb`, `malloc_free_mb`, `malloc_mmap_mb`: glibc malloc's own account
  (`mallinfo2`: bytes in use in its arenas, bytes free in them but kept, and bytes in chunks it
  mapped whole), which also holds the native libraries' allocations (XLA's buffers, NumPy's
  arrays) that `tracemalloc` does not see;
- `threads`, `gc_objects` (the objects the cyclic collector tracks; counted every tenth sample,
  since counting them walks every object).

`--baseline-after` seconds in, it takes a `tracemalloc` snapshot, and `--final-after` seconds in
(or when the module ends, if sooner) a second one, and writes FILE.top.json: the `--top` source
lines whose Python allocations grew most between the two, with their size and block counts.
Taking the second while the module still runs keeps its shutdown (a last checkpoint, a log's
flush) out of what "grew". Each snapshot pauses the module's threads while it is taken (the
GIL is held) and is a copy of every trace, which the resident memory then counts (52 MB in
`curio robot`'s agent: samples after the second snapshot are not the module's own growth).
`tracemalloc` itself slows every Python allocation, so a run under the probe is slower than
without it (`curio robot`'s step p99 in a loaded soak: BENCHMARKS.md).

Not part of CI: `scripts/soak_robot.py --probe` runs its soak under it.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import os
import runpy
import sys
import threading
import time
import tracemalloc


class _Mallinfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


def _mallinfo():
    """glibc's `mallinfo2` as a function, or None where there is none (not glibc, glibc < 2.33)."""
    try:
        libc = ctypes.CDLL(None)
        fn = libc.mallinfo2
    except (OSError, AttributeError):
        return None
    fn.restype = _Mallinfo2
    return fn


def status_mb(pid: int | str = "self") -> dict[str, float]:
    """VmRSS and its RssAnon / RssFile / RssShmem split, MB, and the thread count, of process
    `pid` (this one by default), from /proc/PID/status; OSError once the process is gone."""
    keys = {"VmRSS": "rss_mb", "RssAnon": "anon_mb", "RssFile": "file_mb", "RssShmem": "shmem_mb"}
    out: dict[str, float] = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            name, _, rest = line.partition(":")
            if name in keys:
                out[keys[name]] = int(rest.split()[0]) / 1024
            elif name == "Threads":
                out["threads"] = int(rest)
    return out


def sample(mallinfo, count_objects: bool) -> dict:
    row = {"t": round(time.monotonic(), 3), **status_mb()}
    current, peak = tracemalloc.get_traced_memory()
    row["python_mb"] = current / 2**20
    row["python_peak_mb"] = peak / 2**20
    if mallinfo is not None:
        info = mallinfo()
        row["malloc_used_mb"] = info.uordblks / 2**20
        row["malloc_free_mb"] = info.fordblks / 2**20
        row["malloc_mmap_mb"] = info.hblkhd / 2**20
    if count_objects:
        row["gc_objects"] = len(gc.get_objects())
    return row


class Probe(threading.Thread):
    def __init__(self, out, every, baseline_after, top, final_after=None):
        super().__init__(name="memory-probe", daemon=True)
        self.out, self.every, self.baseline_after, self.top = out, every, baseline_after, top
        self.final_after = final_after
        self.final: tracemalloc.Snapshot | None = None
        self.final_t: float | None = None
        self.baseline: tracemalloc.Snapshot | None = None
        self.baseline_t: float | None = None
        self._done = threading.Event()
        self._mallinfo = _mallinfo()
        self._t0 = time.monotonic()

    def run(self) -> None:
        n = 0
        with open(self.out, "a") as f:
            while not self._done.wait(self.every):
                since = time.monotonic() - self._t0
                if self.baseline is None and since >= self.baseline_after:
                    self.baseline = _snapshot()
                    self.baseline_t = time.monotonic()
                elif (
                    self.final is None
                    and self.baseline is not None
                    and self.final_after is not None
                    and since >= self.final_after
                ):
                    self.final, self.final_t = _snapshot(), time.monotonic()
                f.write(json.dumps(sample(self._mallinfo, n % 10 == 0)) + "\n")
                f.flush()
                n += 1

    def finish(self) -> None:
        """Stop sampling and write the lines whose allocations grew most since the baseline."""
        self._done.set()
        self.join(self.every + 5)
        top_path = os.path.splitext(self.out)[0] + ".top.json"
        if self.baseline is None:
            result = {"baseline": None, "why": f"the module ended before {self.baseline_after} s"}
        else:
            if self.final is None:
                self.final, self.final_t = _snapshot(), time.monotonic()
            diff = self.final.compare_to(self.baseline, "lineno")
            diff.sort(key=lambda d: d.size_diff, reverse=True)  # the most grown first
            result = {
                "seconds_since_baseline": round(self.final_t - self.baseline_t, 1),
                "final_at_exit": self.final_after is None
                or self.final_t - self._t0 < self.final_after,
                "python_growth_mb": sum(d.size_diff for d in diff) / 2**20,
                "top": [
                    {
                        "where": f"{d.traceback[0].filename}:{d.traceback[0].lineno}",
                        "size_mb": d.size / 2**20,
                        "growth_mb": d.size_diff / 2**20,
                        "blocks": d.count,
                        "blocks_growth": d.count_diff,
                    }
                    for d in diff[: self.top]
                ],
            }
        with open(top_path, "w") as f:
            json.dump(result, f, indent=1)


def _snapshot() -> tracemalloc.Snapshot:
    ignore = (tracemalloc.Filter(False, tracemalloc.__file__), tracemalloc.Filter(False, __file__))
    return tracemalloc.take_snapshot().filter_traces(ignore)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--" not in argv or argv[argv.index("--") + 1 : argv.index("--") + 2] != ["-m"]:
        print(
            "usage: memory_probe.py [options] -- -m MODULE [ARGS]: the module to run comes "
            "after '--', as 'python -m' would take it",
            file=sys.stderr,
        )
        return 2
    split = argv.index("--")
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="the JSON-lines file of samples")
    parser.add_argument("--every", type=float, default=10.0, help="s between samples")
    parser.add_argument(
        "--baseline-after", type=float, default=120.0, help="s before the baseline snapshot"
    )
    parser.add_argument(
        "--final-after",
        type=float,
        default=None,
        help="s before the second snapshot (default: at exit)",
    )
    parser.add_argument("--frames", type=int, default=1, help="tracemalloc's frames a block")
    parser.add_argument("--top", type=int, default=25, help="lines in FILE.top.json")
    args = parser.parse_args(argv[:split])
    if not args.every > 0 or args.baseline_after < 0 or args.frames < 1 or args.top < 1:
        parser.error("--every must be > 0, --baseline-after ≥ 0, --frames and --top ≥ 1")
    module, rest = argv[split + 2], argv[split + 3 :]
    tracemalloc.start(args.frames)
    probe = Probe(args.out, args.every, args.baseline_after, args.top, args.final_after)
    probe.start()
    sys.argv = [module, *rest]
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as stop:
        return stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    finally:
        probe.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main())
