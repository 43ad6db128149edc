"""Time one horde step: M GVFs updated once from one shared binary feature vector.

Each step draws m active indices out of n features (pre-drawn, so drawing is not timed), and every
GVF takes one GTD(λ = 0.9) step on them. Four implementations are timed on the same sizes:

- numpy_reference: `curio.reference.gtd.gtd_update` in a Python loop over GVFs (float64, dense x);
- numpy_vectorised: the same equations on [M, n] float32 arrays in NumPy (dense x);
- jax_dense_vmap: `jax.jit(jax.vmap(gtd.update))` on dense float32 x, state buffers donated;
- horde: `Horde.update` on the active indices, float32, state donated; it also updates surprise,
  RUPEE and the divergence flags, which the others do not;
- fast_horde: `FastHorde.update` (the same outputs as `horde`), rank-one updates deferred over a
  window of W steps (`--window`), 1/W of the GVFs materialised each step, state donated.

Each row also gives the state's bytes per GVF, the bytes a fast-horde step moves (counted from
its algorithm: the row sums at the active features, the slice it materialises, the coefficient
matrices) and the share of this machine's memory bandwidth that reaches, the bandwidth measured
by the same script as the rate of `y = a·x + b` over 512 MiB arrays (read and written).

The figure is the median over at least 20 timed steps after warm-up (for the fast horde, at least
two windows of warm-up, so each slice of its state has been rewritten once), in milliseconds.

Usage:
  python scripts/bench_horde.py --gvfs 1000 --features 1600 --active 100 [--json FILE]
  python scripts/bench_horde.py --sweep [--markdown BENCHMARKS.md]
  python scripts/bench_horde.py --gvfs 10000 --methods jax_dense_vmap,fast_horde --window 64
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import curio  # noqa: F401  (sets XLA's CPU copy insertion before JAX starts; see curio/__init__)
from curio.core import gtd, horde
from curio.core.fast_horde import FastHorde
from curio.reference.gtd import gtd_update

METHODS = ("numpy_reference", "numpy_vectorised", "jax_dense_vmap", "horde", "fast_horde")
SWEEP = [(1600, 100, m) for m in (100, 1000, 10000)] + [(6065, 457, m) for m in (100, 1000, 6000)]
WINDOW = None  # the fast horde's window: its default (fast_horde.default_window); --window sets it
CARRY = True  # whether the fast horde carries a stream's sums at xₜ₊₁ on (--no-carry: not)
LAM, GAMMA, POOL = 0.9, 0.95, 8
# the per-step numbers every GVF of every path is updated with, so all time the same problem
_TRANSITION = dict(cumulant=1.0, gamma=GAMMA, gamma_next=GAMMA, rho=1.0, lam=LAM)


def machine() -> str:
    """CPU model, cores, memory, and the JAX device, in one line."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
        mem_s = f", {mem:.0f} GiB"
    except (ValueError, OSError, AttributeError):
        mem_s = ""
    dev = jax.devices()[0]
    kind = getattr(dev, "device_kind", dev.platform)
    # `taskset -c 0 python scripts/...` runs on one core of the machine's: say so, since the
    # command line the script sees does not show it
    allowed = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    pinned = f" (this run pinned to {allowed} of them)" if allowed != os.cpu_count() else ""
    return (
        f"{cpu}, {os.cpu_count()} cores{pinned}{mem_s}; jax {jax.__version__} on {dev.platform} "
        f"({kind}); Python {platform.python_version()}"
    )


def command_line() -> str:
    """This run's command as a reader would type it: python, the script's path relative to the
    working directory, and the arguments."""
    return "python " + " ".join([os.path.relpath(sys.argv[0]), *sys.argv[1:]])


def heading(title: str, command: str, level: str = "###") -> str:
    """The Markdown every benchmark's results start with: title and UTC time, machine, command."""
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return f"\n{level} {title}, {stamp}\n\n- machine: {machine()}\n- command: `{command}`\n"


def _pool(n: int, m: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    idx = np.stack([rng.choice(n, m, replace=False) for _ in range(POOL)]).astype(np.int32)
    dense = np.zeros((POOL, n), np.float32)
    np.put_along_axis(dense, idx, 1.0, axis=1)
    return idx, dense


def _time(step, steps: int, warmup: int) -> list[float]:
    times = []
    for t in range(warmup + steps):
        start = time.perf_counter()
        step(t)
        if t >= warmup:
            times.append((time.perf_counter() - start) * 1e3)
    return times


def bench_numpy_reference(n, m, gvfs, steps, warmup):
    _, dense = _pool(n, m)
    states = [{k: np.zeros(n) for k in ("w", "h", "e")} for _ in range(gvfs)]
    alpha, beta = 0.05 / m, 0.0005 / m

    def step(t):
        x, x_next = dense[t % POOL], dense[(t + 1) % POOL]
        for i in range(gvfs):
            states[i], _ = gtd_update(
                states[i], x=x, x_next=x_next, alpha=alpha, beta=beta, **_TRANSITION
            )

    return _time(step, steps, warmup), 3 * n * 8


def bench_numpy_vectorised(n, m, gvfs, steps, warmup):
    _, dense = _pool(n, m)
    w, h, e = (np.zeros((gvfs, n), np.float32) for _ in range(3))
    alpha, beta = np.float32(0.05 / m), np.float32(0.0005 / m)
    c, g, lam = np.float32(1.0), np.float32(GAMMA), np.float32(LAM)

    def step(t):
        nonlocal w, h, e
        x, x_next = dense[t % POOL], dense[(t + 1) % POOL]
        e = x + (g * lam) * e
        delta = c + g * (w @ x_next) - w @ x
        eh = np.einsum("ij,ij->i", e, h)
        w_new = w + alpha * (delta[:, None] * e - (g * (1 - lam) * eh)[:, None] * x_next)
        h = h + beta * (delta[:, None] * e - (h @ x)[:, None] * x)
        w = w_new

    return _time(step, steps, warmup), 3 * n * 4


def bench_jax_dense_vmap(n, m, gvfs, steps, warmup):
    _, dense = _pool(n, m)
    dense = jnp.asarray(dense)
    alpha, beta = 0.05 / m, 0.0005 / m

    def one(s, x, x_next):
        return gtd.update(s, x=x, x_next=x_next, alpha=alpha, beta=beta, **_TRANSITION)

    f = jax.jit(jax.vmap(one, in_axes=(0, None, None)), donate_argnums=0)
    state = jax.vmap(lambda _: gtd.init(n))(jnp.arange(gvfs))

    def step(t):
        nonlocal state
        state, delta = f(state, dense[t % POOL], dense[(t + 1) % POOL])
        delta.block_until_ready()

    return _time(step, steps, warmup), 3 * n * 4


def _spec(n, m, gvfs):
    return horde.HordeSpec(
        signals=("one",),
        policies=("target",),
        features={"x": (n, m)},
        questions=tuple(
            horde.Question(
                f"q{i}", cumulant="one", policy="target", features="x", gamma=GAMMA, lam=LAM
            )
            for i in range(gvfs)
        ),
    )


def step_inputs(idx, t: int) -> dict:
    """The keyword arguments of `update` at step t: xₜ and xₜ₊₁ from the pool `idx` [POOL, m]
    (`_pool`), the one signal 1 at both, the one policy's action taken with μ = 1."""
    return dict(
        x={"x": idx[t % POOL]},
        x_next={"x": idx[(t + 1) % POOL]},
        signals=jnp.ones(1),
        signals_next=jnp.ones(1),
        pi=jnp.ones((1, 1)),
        action=jnp.int32(0),
        mu=1.0,
    )


def _time_horde(h, n, m, steps, warmup):
    """Time `h.update` (a Horde or a FastHorde), jitted with its state donated."""
    idx, _ = _pool(n, m)
    idx = jnp.asarray(idx)
    f = jax.jit(h.update, donate_argnums=0)
    state = h.init()

    def step(t):
        nonlocal state
        state, info = f(state, **step_inputs(idx, t))
        info.delta.block_until_ready()

    return _time(step, steps, warmup)


def bench_horde(n, m, gvfs, steps, warmup):
    times = _time_horde(horde.Horde(_spec(n, m, gvfs)), n, m, steps, warmup)
    return times, 4 * n * 4 + 8 * 4


def fast_moved_bytes(fast: FastHorde, n: int, m: int) -> float:
    """Bytes one fast-horde step reads and writes, counted from its algorithm (float32).

    Per step, with M GVFs padded to Mp in G slices: the row sums read m rows of 4 vectors at
    xₜ₊₁ (4·m·Mp numbers; the bench's steps are a stream, so those at xₜ are the last step's),
    or without `carry` m rows of 4 at xₜ and of 2 at xₜ₊₁ (6·m·Mp); the slice materialised is
    read, its pending terms written and read, and it is written back (16·n·Mp/G); the
    coefficient matrices [2G, 4, Mp] are read about 3.5 times (ring products and updates,
    28·G·Mp); ~30 per-GVF scalars.
    """
    lay = fast._layouts[0]
    G, mp = lay.slices, lay.slices * lay.per_slice
    rows = 4 if fast.carry else 6
    return 4.0 * mp * (rows * m + 16 * n / G + 28 * G + 30)


def bench_fast_horde(n, m, gvfs, steps, warmup):
    fast = FastHorde(_spec(n, m, gvfs), window=WINDOW, carry=CARRY)
    # warm up over two windows, so every slice has been rewritten (its pages touched) before timing
    times = _time_horde(fast, n, m, steps, max(warmup, 2 * fast._layouts[0].slices))
    return times, fast.bytes_per_gvf(), fast_moved_bytes(fast, n, m)


def measure_bandwidth(mib: int = 512) -> float:
    """GB/s of y = a·x + b over float32 arrays of `mib` MiB, read and written (best of 5)."""
    x = jnp.ones(mib * 2**20 // 4, jnp.float32)
    f = jax.jit(lambda x: x * 1.0001 + 1.0, donate_argnums=0)
    x = f(x).block_until_ready()
    best = float("inf")
    for _ in range(5):
        start = time.perf_counter()
        x = f(x).block_until_ready()
        best = min(best, time.perf_counter() - start)
    return 2 * mib * 2**20 / best / 1e9


BENCHES = {
    "numpy_reference": bench_numpy_reference,
    "numpy_vectorised": bench_numpy_vectorised,
    "jax_dense_vmap": bench_jax_dense_vmap,
    "horde": bench_horde,
    "fast_horde": bench_fast_horde,
}


def run(n: int, m: int, gvfs: int, methods, steps: int, warmup: int, bandwidth=None) -> dict:
    result = {"gvfs": gvfs, "features": n, "active": m, "steps": steps}
    for method in methods:
        times, bytes_per_gvf, *moved = BENCHES[method](n, m, gvfs, steps, warmup)
        result[method] = {
            "step_ms_median": statistics.median(times),
            "step_ms_p99": float(np.percentile(times, 99)),
            "step_ms_min": min(times),
            "bytes_per_gvf": bytes_per_gvf,
        }
        if moved:
            rate = moved[0] / (statistics.median(times) / 1e3) / 1e9
            result[method]["moved_bytes_per_step"] = moved[0]
            result[method]["gb_per_s"] = rate
            if bandwidth:
                result[method]["bandwidth_share"] = rate / bandwidth
    # the headline figure is the fastest horde path timed
    main = next((k for k in ("fast_horde", "horde") if k in methods), methods[-1])
    result["step_ms_median"] = result[main]["step_ms_median"]
    if "jax_dense_vmap" in methods and main != "jax_dense_vmap":
        result["speedup_vs_dense_vmap"] = (
            result["jax_dense_vmap"]["step_ms_median"] / result[main]["step_ms_median"]
        )
    return result


def table(results: list[dict], methods) -> str:
    fast = "fast_horde" in methods
    head = "| GVFs | features | active | " + " | ".join(f"{m} (ms)" for m in methods)
    extra = (
        ["fast p99 (ms)", "× dense vmap", "fast bytes/GVF", "fast GB/s moved", "bandwidth share"]
        if fast
        else ["horde bytes/GVF"]
    )
    head += " | " + " | ".join(extra) + " |\n|---:|---:|---:|"
    head += "---:|" * (len(methods) + len(extra)) + "\n"
    rows = []
    for r in results:
        cells = [f"{r[m]['step_ms_median']:.3f}" for m in methods]
        if fast:
            f = r["fast_horde"]
            speed = r.get("speedup_vs_dense_vmap")
            share = f.get("bandwidth_share")
            cells += [
                f"{f['step_ms_p99']:.3f}",
                f"{speed:.2f}" if speed else "",
                f"{f['bytes_per_gvf']:.0f}",
                f"{f['gb_per_s']:.1f}",
                f"{share:.0%}" if share else "",
            ]
        else:
            cells.append(str(r["horde"]["bytes_per_gvf"]) if "horde" in r else "")
        rows.append(f"| {r['gvfs']} | {r['features']} | {r['active']} | {' | '.join(cells)} |")
    return head + "\n".join(rows) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gvfs", type=int, default=1000, help="number of GVFs M")
    parser.add_argument("--features", type=int, default=1600, help="number of features n")
    parser.add_argument("--active", type=int, default=100, help="active features per step m")
    parser.add_argument("--steps", type=int, default=20, help="timed steps (at least 20)")
    parser.add_argument("--warmup", type=int, default=3, help="untimed steps first")
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset")
    parser.add_argument("--sweep", action="store_true", help="run the BENCHMARKS.md grid")
    parser.add_argument(
        "--window", type=int, default=None, help="the fast horde's window W (default: its own)"
    )
    parser.add_argument(
        "--no-carry",
        action="store_true",
        help="the fast horde sums v0's rows at xₜ every step (FastHorde(carry=False))",
    )
    parser.add_argument(
        "--hold-memory",
        action="store_true",
        help="keep freed memory for reuse (curio.memory.hold_freed_memory) before JAX starts",
    )
    parser.add_argument("--json", metavar="FILE", help="write the results as JSON")
    parser.add_argument("--markdown", metavar="FILE", help="append the table to FILE")
    args = parser.parse_args(argv)

    methods = tuple(s for s in args.methods.split(",") if s)
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        parser.error(f"--methods: unknown {unknown}; choose from {list(METHODS)}")
    if args.steps < 20:
        parser.error("--steps must be at least 20 (the figure is a median over >= 20 steps)")
    if not args.sweep and not 1 <= args.active <= args.features:
        parser.error("--active must be between 1 and --features")
    if args.gvfs < 1:
        parser.error("--gvfs must be at least 1")

    if args.window is not None and args.window < 1:
        parser.error("--window must be at least 1")
    globals()["WINDOW"] = args.window
    globals()["CARRY"] = not args.no_carry
    from curio import memory

    if args.hold_memory and not memory.held() and not memory.hold_freed_memory():
        parser.error("--hold-memory: this C library has no glibc mallopt")
    command = command_line()
    print(f"machine: {machine()}")
    print(f"command: {command}")
    if memory.held():
        print("malloc: freed memory held for reuse (curio.memory.hold_freed_memory)")
    bandwidth = measure_bandwidth() if "fast_horde" in methods else None
    if bandwidth:
        print(f"memory bandwidth (y = a·x + b over 512 MiB, read + write): {bandwidth:.1f} GB/s")
    grid = SWEEP if args.sweep else [(args.features, args.active, args.gvfs)]
    results = []
    for n, m, gvfs in grid:
        r = run(n, m, gvfs, methods, args.steps, args.warmup, bandwidth)
        results.append(r)
        cells = ", ".join(f"{k} {r[k]['step_ms_median']:.3f} ms" for k in methods)
        print(f"M={gvfs:>6} n={n:>5} m={m:>4}: {cells}", flush=True)
    text = table(results, methods)
    print()
    print(text)
    if args.json:
        body = results[0] if len(results) == 1 else {"results": results}
        with open(args.json, "w") as f:
            json.dump(
                {"machine": machine(), "command": command, "bandwidth_gb_s": bandwidth, **body},
                f,
                indent=2,
            )
    if args.markdown:
        with open(args.markdown, "a") as f:
            f.write(heading("Horde step", command))
            f.write("- median ms per step over the timed steps (lower is better)\n")
            if bandwidth:
                window = (
                    args.window
                    or "default (64 above 2,048 features; up to that 32, or 48 from 2,000 GVFs on)"
                )
                f.write(
                    f"- fast_horde window {window}; memory bandwidth {bandwidth:.1f} GB/s "
                    "(y = a·x + b over 512 MiB, read + write)\n"
                )
            f.write("\n")
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
