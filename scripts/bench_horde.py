"""Time one horde step: M GVFs updated once from one shared binary feature vector.

Each step draws m active indices out of n features (pre-drawn, so drawing is not timed), and every
GVF takes one GTD(λ = 0.9) step on them. Four implementations are timed on the same sizes:

- numpy_reference: `curio.reference.gtd.gtd_update` in a Python loop over GVFs (float64, dense x);
- numpy_vectorised: the same equations on [M, n] float32 arrays in NumPy (dense x);
- jax_dense_vmap: `jax.jit(jax.vmap(gtd.update))` on dense float32 x, state buffers donated;
- horde: `Horde.update` on the active indices, float32, state donated; it also updates surprise,
  RUPEE and the divergence flags, which the others do not.

The figure is the median over at least 20 timed steps after warm-up, in milliseconds.

Usage:
  python scripts/bench_horde.py --gvfs 1000 --features 1600 --active 100 [--json FILE]
  python scripts/bench_horde.py --sweep [--markdown BENCHMARKS.md]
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

from curio.core import gtd, horde
from curio.reference.gtd import gtd_update

METHODS = ("numpy_reference", "numpy_vectorised", "jax_dense_vmap", "horde")
SWEEP = [(1600, 100, m) for m in (10, 100, 1000, 10000)] + [
    (6065, 457, m) for m in (100, 1000, 6000)
]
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
    return (
        f"{cpu}, {os.cpu_count()} cores{mem_s}; jax {jax.__version__} on {dev.platform} ({kind}); "
        f"Python {platform.python_version()}"
    )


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


def bench_horde(n, m, gvfs, steps, warmup):
    idx, _ = _pool(n, m)
    idx = jnp.asarray(idx)
    spec = horde.HordeSpec(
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
    h = horde.Horde(spec)
    f = jax.jit(h.update, donate_argnums=0)
    state = h.init()
    one, pi = jnp.ones(1), jnp.ones((1, 1))

    def step(t):
        nonlocal state
        state, info = f(
            state,
            x={"x": idx[t % POOL]},
            x_next={"x": idx[(t + 1) % POOL]},
            signals=one,
            signals_next=one,
            pi=pi,
            action=jnp.int32(0),
            mu=1.0,
        )
        info.delta.block_until_ready()

    return _time(step, steps, warmup), 4 * n * 4 + 8 * 4


BENCHES = {
    "numpy_reference": bench_numpy_reference,
    "numpy_vectorised": bench_numpy_vectorised,
    "jax_dense_vmap": bench_jax_dense_vmap,
    "horde": bench_horde,
}


def run(n: int, m: int, gvfs: int, methods, steps: int, warmup: int) -> dict:
    result = {"gvfs": gvfs, "features": n, "active": m, "steps": steps}
    for method in methods:
        times, bytes_per_gvf = BENCHES[method](n, m, gvfs, steps, warmup)
        result[method] = {
            "step_ms_median": statistics.median(times),
            "step_ms_min": min(times),
            "bytes_per_gvf": bytes_per_gvf,
        }
    # the headline figure is the horde's own path when it was timed
    main = "horde" if "horde" in methods else methods[-1]
    result["step_ms_median"] = result[main]["step_ms_median"]
    return result


def table(results: list[dict], methods) -> str:
    head = "| GVFs | features | active | " + " | ".join(f"{m} (ms)" for m in methods)
    head += " | horde bytes/GVF |\n|---:|---:|---:|" + "---:|" * len(methods) + "---:|\n"
    rows = []
    for r in results:
        cells = [f"{r[m]['step_ms_median']:.3f}" for m in methods]
        per_gvf = r["horde"]["bytes_per_gvf"] if "horde" in r else ""
        rows.append(
            f"| {r['gvfs']} | {r['features']} | {r['active']} | {' | '.join(cells)} | {per_gvf} |"
        )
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

    command = "python " + " ".join([os.path.relpath(sys.argv[0]), *sys.argv[1:]])
    print(f"machine: {machine()}")
    print(f"command: {command}")
    grid = SWEEP if args.sweep else [(args.features, args.active, args.gvfs)]
    results = []
    for n, m, gvfs in grid:
        r = run(n, m, gvfs, methods, args.steps, args.warmup)
        results.append(r)
        cells = ", ".join(f"{k} {r[k]['step_ms_median']:.3f} ms" for k in methods)
        print(f"M={gvfs:>6} n={n:>5} m={m:>4}: {cells}", flush=True)
    text = table(results, methods)
    print()
    print(text)
    if args.json:
        body = results[0] if len(results) == 1 else {"results": results}
        with open(args.json, "w") as f:
            json.dump({"machine": machine(), "command": command, **body}, f, indent=2)
    if args.markdown:
        stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
        with open(args.markdown, "a") as f:
            f.write(
                f"\n### Horde step, {stamp}\n\n- machine: {machine()}\n- command: `{command}`\n"
            )
            f.write("- median ms per step over the timed steps (lower is better)\n\n")
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
