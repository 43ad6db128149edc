"""Time seed B's agent as the robot runs it: `RoomsAgent.act` each 30 ms cycle (a decision every
`decision_cycles`), and its update (`sample` + `learn`) on the learner thread beside it.

Figures, ms (after a warm-up that compiles every program):

- `act, alone`: the jitted step with its result fetched, as `curio.robot.loop` calls it, over
  `--cycles` cycles, p50 / p99 / max; split into decision cycles and the others;
- `act, learning beside`: the same while a thread runs updates back to back (the worst case:
  the robot's learner updates once every `decisions_per_update` decisions);
- `update`: one `sample` + `learn` with its result ready, p50 / max.

The jitted step is handed `RoomsAgent.acting(state)`, as the robot hands it; `--whole-state`
hands it the whole state instead (the target network and optimiser states too), for comparison.

Usage:
  python scripts/bench_rooms_agent.py [--cycles 600] [--config configs/robot_rooms.toml]
                                      [--whole-state]
"""

from __future__ import annotations

import argparse
import os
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
        times, decisions = [], []
        for t in range(n):
            obs = {"image": frames[t % len(frames)]}
            t0 = time.perf_counter()
            state, command, info = step(state, obs, jax.random.key(offset + t))
            command, info = jax.device_get((command, info))
            times.append((time.perf_counter() - t0) * 1e3)
            decisions.append(bool(info.decision))
            time.sleep(max(0.0, 0.03 - (time.perf_counter() - t0)))
        return state, np.asarray(times), np.asarray(decisions)

    # warm: fill the replay past min_memories, compile act, sample and learn
    state, _, _ = cycles(state, agent_config.decision_cycles * (agent_config.min_memories + 2), 0)
    jax.block_until_ready(learn(state, sample(state, jax.random.key(0)), jax.random.key(1)))

    _, alone, dec = cycles(state, args.cycles, 10**6)
    update_ms, stop = [], threading.Event()

    def learner():
        k = 0
        while not stop.is_set():
            t0 = time.perf_counter()
            learned, _ = learn(state, sample(state, jax.random.key(k)), jax.random.key(k + 1))
            jax.block_until_ready(learned)
            update_ms.append((time.perf_counter() - t0) * 1e3)
            k += 2

    thread = threading.Thread(target=learner, daemon=True)
    thread.start()
    _, beside, dec2 = cycles(state, args.cycles, 2 * 10**6)
    stop.set()
    thread.join()
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; jax {jax.__version__}")
    handed = "the whole state" if args.whole_state else "RoomsAgent.acting(state)"
    print(f"the step is handed {handed}: {len(jax.tree.leaves(view(state)))} arrays")
    print("| what | ms p50 / p99 / max |\n|---|---:|")
    print(f"| act, alone, every cycle | {_p(alone)} |")
    print(f"| act, alone, decisions | {_p(alone[dec])} |")
    print(f"| act, alone, other cycles | {_p(alone[~dec])} |")
    print(f"| act, updates back to back beside, every cycle | {_p(beside)} |")
    print(f"| act, updates back to back beside, decisions | {_p(beside[dec2])} |")
    print(f"| update (sample + learn), {len(update_ms)} of them | {_p(update_ms)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
