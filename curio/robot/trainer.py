"""Network training beside the 30 ms loop, for an agent that learns off the cycle (seed B's).

`Learning(agent, current, post, key).run` is a `Loop(trainer=...)`: on its own thread it waits for
the loop's cycles, and whenever the agent says an update is due (`agent.ready(state, updates)`)
it takes the loop's newest state, runs one jitted `agent.learn` on a minibatch of the agent's
on-line replay (`agent.sample`), and posts `agent.swap` of the new networks, which the loop
applies between two cycles. The thread never holds a cycle up: JAX runs the update with the GIL
released, the loop only swaps references, and the update's programs are compiled before the
loop starts (`Learning.warm`), so no trace or compile runs while the wheels are driven.

An exception in the thread ends it and is reported at once (on `err`, and in `summary()`); the
loop goes on acting with the networks it has, and its watchdog, the driver's latch and the
shutdown's stop are the loop's and the driver's, which the thread never touches.

With `beside=LearnerProcess(...)` (`curio.robot.learner`; what `curio robot --agent rooms` runs,
`[robot] learner_process`) the thread hands each update to a child process at nice 19 instead of
running it: an update's programs in the agent's own XLA runtime hold the loop's step up (its p99
19.9 ms against 7.4 ms with the process; BENCHMARKS.md), and the thread then only records, sends
the replay and swaps the networks that come back.

The shell knows nothing of how the agent learns: `ready`, `sample`, `learn` and `swap` (and for
a process `for_learner` and `learned`) are the agent's (`curio.agents.rooms.RoomsAgent`). Only
NumPy and the standard library are imported at the top; JAX inside the functions.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["Learning", "decision_recorder"]


class Learning:
    """The learner thread's work and its record (`Loop(trainer=learning.run)`).

    Args:
      agent: has `ready(state, updates) -> bool`, `sample(state, key) -> batch`,
        `learn(state, batch, key) -> (state, info)` and `swap(state, learned) -> state`.
      current: `() -> state`, the loop's newest agent state (`lambda: loop.state`).
      post: `(update) -> None`, the loop's `post`: `update(state) -> state` between cycles.
      key: the updates' PRNG key; update u draws from `fold_in(key, u)`.
      record: optional `(item) -> None` called with every item of the loop's queue first
        (`(cycle, obs, command, info)`, e.g. `decision_recorder`'s).
      err: where the thread's end on an exception is reported (default sys.stderr).
      beside: None to run the updates on this thread, or a `curio.robot.learner.LearnerProcess`
        to run them in (started by `warm`, ended by `close`).

    Attributes:
      updates: updates done.
      update_ms: each update's time (the jitted call, its result ready), ms.
      last: the newest update's info, as NumPy (None before the first).
      error: the exception that ended the thread, as text, or None.
    """

    def __init__(
        self,
        agent,
        current: Callable[[], Any],
        post: Callable,
        key,
        *,
        record=None,
        err=None,
        beside=None,
    ):
        import jax

        self.agent, self.current, self.post, self.key = agent, current, post, key
        self.record = record
        self.err = err
        self.beside = beside
        self._learn = jax.jit(agent.learn)
        self._sample = jax.jit(agent.sample)
        self._mine = None  # the networks and optimiser states this thread learned last
        from curio.robot.loop import Percentiles

        self.updates = 0
        self.update_ms = Percentiles()  # constant memory however long the run
        self.last: Any = None
        self.error: str | None = None

    def warm(self, state) -> None:
        """Compile the update's programs on `state` (its result is dropped), before the loop;
        with a learner process, start it on `state` (it compiles while the loop starts)."""
        import jax

        if self.beside is not None:
            self.beside.start(state, self.key, self.agent.learned(state))
            return
        k_sample, k_learn = jax.random.split(jax.random.fold_in(self.key, 2**31 - 1))
        learned, _ = self._learn(state, self._sample(state, k_sample), k_learn)
        jax.block_until_ready(learned)

    def step(self) -> bool:
        """One update if one is due: whether it ran."""
        import jax

        state = self.current()
        if not self.agent.ready(state, self.updates):
            return False
        t0 = time.perf_counter()
        if self.beside is not None:
            # the learned networks come back on the device (not copied from the host at every
            # cycle's call)
            learned, info = self.beside.update(self.agent.for_learner(state), self.updates)
        else:
            work = state if self._mine is None else self.agent.swap(state, self._mine)
            k_sample, k_learn = jax.random.split(jax.random.fold_in(self.key, self.updates))
            learned, info = self._learn(work, self._sample(work, k_sample), k_learn)
            self._mine = learned
        learned, self.last = jax.block_until_ready(learned), jax.device_get(info)
        self.update_ms.append((time.perf_counter() - t0) * 1e3)
        self.post(lambda s, new=learned: self.agent.swap(s, new))
        self.updates += 1
        return True

    def run(self, items: queue.Queue) -> None:
        """The thread: record the loop's items, update when due, until the loop puts None.

        An exception in an update ends the updates (reported on `err`) and the recording goes
        on; one in the recording ends the thread.
        """
        try:
            while True:
                batch = [items.get()]
                while batch[-1] is not None:  # everything the loop put meanwhile
                    try:
                        batch.append(items.get_nowait())
                    except queue.Empty:
                        break
                if self.record is not None:
                    for item in batch:
                        if item is not None:
                            self.record(item)
                if batch[-1] is None:
                    return
                if self.error is None:
                    try:
                        self.step()
                    except Exception as exc:
                        self._failed(exc, "its updates stopped")
        except Exception as exc:  # the loop goes on with the networks it has; the run says so
            self._failed(exc, "it stopped")

    def close(self) -> None:
        """End the learner process, if there is one (after the loop, which ends the thread)."""
        if self.beside is not None:
            self.beside.close()

    def _failed(self, exc: Exception, what: str) -> None:
        import sys

        self.error = f"{type(exc).__name__}: {exc}"
        print(
            f"\ncurio robot: the learner thread failed after {self.updates} updates ({what}): "
            f"{self.error}; the agent goes on acting with the networks it has",
            file=self.err if self.err is not None else sys.stderr,
        )

    def summary(self) -> dict[str, Any]:
        """For `metrics.json`: updates, their time (p50, p99, max ms) and the last losses."""
        last = {}
        if self.last is not None:
            last = {k: float(v) for k, v in self.last._asdict().items() if np.size(v) == 1}
        out = {
            "updates": self.updates,
            "update_ms": self.update_ms.summary(),
            "last": last,
            "error": self.error,
            "beside": "thread" if self.beside is None else "process",
        }
        if self.beside is not None:
            out["process"] = {
                "pid": self.beside.pid,
                "nice": self.beside.nice,
                "ready_s": self.beside.ready_s,
                "last_compute_ms": self.beside.compute_ms,
            }
        return out


def decision_recorder(writer) -> Callable:
    """`(item) -> None` for `Learning(record=...)`: every decision's frame, the speeds before it,
    the action chosen and whether the transition that ended there was held, in the fields of
    tele-operation's demonstrations (`curio.robot.teleop.recorder`), so `curio rooms` reads the
    directory as `[demo] files`; plus the executed action of that transition
    (`learned_action`, −1 skipped) and its intrinsic reward (`reward`, NaN where none).

    Args:
      writer: a `curio.log.Writer`.
    """
    index = [0]

    def record(item) -> None:
        cycle, obs, _, info = item
        if not bool(info.decision):
            return
        writer.append(
            {
                "decision": np.int64(index[0]),
                "cycle": np.int64(cycle),
                "image": np.asarray(obs["image"], np.uint8).reshape(64, 64, 1),
                "speeds": np.asarray(info.speeds, np.float32).reshape(2),
                "action": np.int32(info.action),
                "held": np.bool_(info.held),
                "learned_action": np.int32(info.learned_action),
                "reward": np.float32(info.reward),
            }
        )
        index[0] += 1

    return record
