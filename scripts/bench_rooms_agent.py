"""Time seed B's agent as the robot runs it: `RoomsAgent.act` each 30 ms cycle (a decision every
`decision_cycles`), and its update (`sample` + `learn`) on the learner thread beside it.

Figures, ms (after a warm-up that compiles every program):

- `act, alone`: the jitted step with its result fetched, as `curio.robot.loop` calls it, over
  `--cycles` cycles, p50 / p99 / max; split into decision cycles and the others;
- `act, learning beside`: the same while a thread runs updates back to back (the worst case:
  the robot's learner updates once every `decisions_per_update` decisions);
- `update`: one `sample` + `learn` with its result ready, p50 / max;
- each `act` row split in two: `dispatch`, until the jitted call returns (Python, the pytree,
  the interpreter lock), and `wait`, from there until its result is fetched (XLA running it);
  and a probe thread's `sleep(1 ms)`, whose oversleep is how long it waited for the interpreter
  lock (or a core).

`--beside process` runs the updates back to back in a second process of their own (its own
JAX and XLA runtime, on a replay it filled the same way), at `nice --nice` (default 19), with
no exchange of networks: the bound a learner process can reach, where `update` is the learner
thread (`[robot] learner_process = false`). `curio robot --agent rooms` runs a learner process
(`curio.robot.learner`, which also sends the replay and gets the networks back); its own
figures are in its `metrics.json` (docs/robot.md).

`--beside numpy` or `--beside xla` runs a CPU-bound loop in place of the updates (a 700×700
NumPy matrix product on its BLAS threads; a jitted 900×900 product chain on XLA's): a load as
heavy that is not the learner's programs, to tell a shortage of cores from what the learner's
programs in particular hold up.

The jitted step is handed `RoomsAgent.acting(state)`, as the robot hands it; `--whole-state`
hands it the whole state instead (the target network and optimiser states too), for comparison.

Usage:
  python scripts/bench_rooms_agent.py [--cycles 600] [--config configs/robot_rooms.toml]
                                      [--whole-state]
                                      [--beside update|process|numpy|xla] [--nice 19]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time

import jax
import numpy as np

from curio.agents.rooms import RoomsAgent, rooms_config

CONFIG = os.path.join(os.path.dirname(__file__), "..", "configs", "robot_rooms.toml")


def _p(values) -> str:
    v = np.asarray(values)
    return f"{np.percentile(v, 50):.2f} / {np.percentile(v, 99):.2f} / {v.max():.2f}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=600)
    p.add_argument("--config", default=CONFIG)
    p.add_argument(
        "--whole-state", action="store_true", help="hand the step the whole state, not acting's"
    )
    p.add_argument(
        "--beside",
        choices=("update", "process", "numpy", "xla"),
        default="update",
        help="what runs beside the step: the agent's updates (default) or a CPU-bound loop",
    )
    p.add_argument("--nice", type=int, default=19, help="the learner process's niceness")
    p.add_argument("--learner-child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    with open(args.config) as f:
        agent_config, learner_config = rooms_config(f.read(), args.config)
    agent = RoomsAgent(agent_config, learner_config)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (64, 64, 64, 1), dtype=np.uint8)
    state = agent.init(jax.random.PRNGKey(0), {"image": frames[0]})
    # as the robot runs it (`curio.robot.loop.make_step(advance=..., view=...)`)
    cycle = jax.jit(agent.cycle)
    view = (lambda s: s) if args.whole_state else agent.acting

    def step(state, obs, key):
        change, command, info = cycle(view(state), obs, key)
        return agent.advance(state, change), command, info

    learn, sample = jax.jit(agent.learn), jax.jit(agent.sample)

    def cycles(state, n, offset):
        times, decisions, dispatch = [], [], []
        for t in range(n):
            obs = {"image": frames[t % len(frames)]}
            t0 = time.perf_counter()
            state, command, info = step(state, obs, jax.random.key(offset + t))
            t1 = time.perf_counter()
            command, info = jax.device_get((command, info))
            times.append((time.perf_counter() - t0) * 1e3)
            dispatch.append((t1 - t0) * 1e3)
            decisions.append(bool(info.decision))
            time.sleep(max(0.0, 0.03 - (time.perf_counter() - t0)))
        split[offset] = np.asarray(dispatch)
        return state, np.asarray(times), np.asarray(decisions)

    split = {}
    probe, probing = [], threading.Event()

    def prober():  # how long a thread that asks for the interpreter lock each 1 ms waits
        while not probing.is_set():
            t0 = time.perf_counter()
            time.sleep(0.001)
            probe.append((time.perf_counter() - t0 - 0.001) * 1e3)

    # warm: fill the replay past min_memories, compile act, sample and learn
    state, _, _ = cycles(state, agent_config.decision_cycles * (agent_config.min_memories + 2), 0)
    jax.block_until_ready(learn(state, sample(state, jax.random.key(0)), jax.random.key(1)))
    if args.learner_child:  # --beside process's learner: updates until its stdin closes
        return _learner_child(state, learn, sample)

    threading.Thread(target=prober, daemon=True).start()
    _, alone, dec = cycles(state, args.cycles, 10**6)
    probe_alone = probe[:]
    probe.clear()
    update_ms, stop = [], threading.Event()

    def learner():
        _updates(state, learn, sample, stop, update_ms)

    def numpy_load():
        a = np.random.default_rng(0).normal(size=(700, 700))
        while not stop.is_set():
            t0 = time.perf_counter()
            a @ a
            update_ms.append((time.perf_counter() - t0) * 1e3)

    def xla_load():
        product = jax.jit(lambda a: (a @ a) @ a)
        a = jax.numpy.asarray(np.random.default_rng(0).normal(size=(900, 900)), np.float32)
        product(a).block_until_ready()
        while not stop.is_set():
            t0 = time.perf_counter()
            product(a).block_until_ready()
            update_ms.append((time.perf_counter() - t0) * 1e3)

    if args.beside == "process":
        command = [sys.executable, os.path.abspath(__file__), "--config", args.config]
        child = subprocess.Popen(
            [*command, "--learner-child"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            preexec_fn=lambda: os.nice(args.nice),
        )
        if child.stdout.readline().strip() != "ready":
            raise RuntimeError("the learner process did not start")
        _, beside, dec2 = cycles(state, args.cycles, 2 * 10**6)
        child.stdin.close()
        update_ms = json.loads(child.stdout.read())
        child.wait()
    else:
        load = {"update": learner, "numpy": numpy_load, "xla": xla_load}[args.beside]
        thread = threading.Thread(target=load, daemon=True)
        thread.start()
        _, beside, dec2 = cycles(state, args.cycles, 2 * 10**6)
        stop.set()
        thread.join()
    probing.set()
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; jax {jax.__version__}")
    handed = "the whole state" if args.whole_state else "RoomsAgent.acting(state)"
    print(f"the step is handed {handed}: {len(jax.tree.leaves(view(state)))} arrays")
    at = f" at nice {args.nice}" if args.beside == "process" else ""
    print(f"beside it: {args.beside}{at}")
    print("| what | ms p50 / p99 / max |\n|---|---:|")
    print(f"| act, alone, every cycle | {_p(alone)} |")
    print(f"| act, alone, decisions | {_p(alone[dec])} |")
    print(f"| act, alone, other cycles | {_p(alone[~dec])} |")
    print(f"| act, {args.beside} beside, every cycle | {_p(beside)} |")
    print(f"| act, {args.beside} beside, decisions | {_p(beside[dec2])} |")
    what = {"update": "update (sample + learn)", "process": "update in the learner process"}.get(
        args.beside, f"{args.beside} load's loop"
    )
    print(f"| {what}, {len(update_ms)} of them | {_p(update_ms)} |")
    for name, offset, total in (
        ("alone", 10**6, alone),
        (f"{args.beside} beside", 2 * 10**6, beside),
    ):
        d = split[offset]
        print(f"| act, {name}: dispatch | {_p(d)} |")
        print(f"| act, {name}: wait for XLA | {_p(total - d)} |")
    print(f"| probe's oversleep of 1 ms, act alone | {_p(probe_alone)} |")
    print(f"| probe's oversleep of 1 ms, {args.beside} beside | {_p(probe)} |")
    return 0


def _learner_child(state, learn, sample) -> int:
    """Updates back to back until stdin closes; then their times, ms, as JSON on stdout."""
    done = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
    print("ready", flush=True)
    times = []
    _updates(state, learn, sample, done, times)
    print(json.dumps(times), flush=True)
    return 0


def _updates(state, learn, sample, stop: threading.Event, times: list) -> None:
    """Updates (`sample` + `learn`) back to back until `stop` is set; each one's ms into `times`."""
    k = 0
    while not stop.is_set():
        t0 = time.perf_counter()
        learned, _ = learn(state, sample(state, jax.random.key(k)), jax.random.key(k + 1))
        jax.block_until_ready(learned)
        times.append((time.perf_counter() - t0) * 1e3)
        k += 2


if __name__ == "__main__":
    raise SystemExit(main())
