"""The learner thread beside the 30 ms loop (`curio.robot.trainer.Learning`): it updates when the
agent says one is due, posts the new parameters, and the loop swaps them in between cycles; an
exception in it is reported and stops neither the loop nor the wheels' stop. The same with the
updates in a learner process (`curio.robot.learner.LearnerProcess`): it learns what the thread
learns, and its failure, its death and its parent's end are each told apart."""

from __future__ import annotations

import io
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from curio import log
from curio.robot.loop import make_step
from curio.robot.trainer import Learning
from tests.robot.test_loop import make_loop


class State(NamedTuple):
    count: jax.Array  # cycles so far
    params: jax.Array  # the "networks": updates swapped in so far


class Info(NamedTuple):
    z: jax.Array
    params: jax.Array
    count: jax.Array


class TrainInfo(NamedTuple):
    loss: jax.Array


def act(state, obs, key):
    state = state._replace(count=state.count + 1)
    info = Info(z=jnp.zeros(2), params=state.params, count=state.count)
    return state, jnp.array([0.1, 0.2], jnp.float32), info


class Agent:
    """A stand-in for `RoomsAgent`'s off-cycle half: an update every 4 cycles, params + 1 (with
    `noise`, plus a draw from the update's key, so that two learners agree only where they
    draw alike)."""

    every = 4

    def __init__(self, fail=False, noise=False):
        self.fail = fail
        self.noise = noise

    def ready(self, state, updates):
        return int(state.count) >= (updates + 1) * self.every

    def sample(self, state, key):
        return state.count

    def learn(self, state, batch, key):
        if self.fail:
            raise RuntimeError("the update broke")
        step = 1.0 + (jax.random.uniform(key) if self.noise else 0.0)
        return state._replace(params=state.params + step), TrainInfo(loss=batch * 1.0)

    def swap(self, state, learned):
        return state._replace(params=learned.params)

    def for_learner(self, state):
        return state._replace(params=None)

    def learned(self, state):
        return State(count=None, params=state.params)


def _loop(tmp_path, agent, **kw):
    box = {}
    learning = Learning(
        agent,
        lambda: box["loop"].state,
        lambda update: box["loop"].post(update),
        jax.random.key(0),
        **kw,
    )
    step = make_step(act, jax.random.key(1))
    loop, link, _rec, calls = make_loop(tmp_path, step=step, trainer=learning.run)
    box["loop"] = loop
    loop.state = State(count=jnp.int32(0), params=jnp.float32(0.0))
    if not agent.fail or learning.beside is not None:
        learning.warm(loop.state)  # as the session does: nothing compiles while driving
    return loop, learning, link, calls


def _run_until(loop, done, most_s=30.0):
    """Run the loop until `done()` (checked from a thread) or `most_s` s."""
    import threading
    import time

    def watch():
        end = time.monotonic() + most_s
        while not done() and time.monotonic() < end:
            time.sleep(0.01)
        loop.request_stop()

    threading.Thread(target=watch, daemon=True).start()
    return loop.run(install_signals=False)


def test_updates_are_posted_and_swapped_in_between_cycles(tmp_path):
    seen = []
    loop, learning, _link, _calls = _loop(tmp_path, Agent(), record=lambda i: seen.append(i[0]))
    summary = _run_until(loop, lambda: learning.updates >= 3 and loop.cycle > 20)
    assert summary.reason == "stop" and learning.error is None
    assert seen == list(range(summary.cycles))  # every item recorded, in order
    assert learning.updates >= 3
    r = log.read(tmp_path / "log").records
    params, count = r["params"], r["count"]
    # each update learned from the loop's state with the previous update's params: 1, 2, 3 ...
    assert np.all(np.diff(params) >= 0) and set(np.unique(params)) <= set(range(100))
    assert params[0] == 0 and params[-1] >= learning.updates - 1 >= 1
    # an update is due once `every` cycles more have passed, so it reaches the state only after
    first = np.flatnonzero(params >= 1)[0]
    assert count[first] > Agent.every
    assert learning.summary()["updates"] == learning.updates
    assert float(learning.last.loss) >= Agent.every  # it learned from a state of its time
    assert learning.summary()["update_ms"]["p50"] is not None


def test_an_exception_in_the_update_is_reported_and_the_loop_and_stops_go_on(tmp_path):
    err, seen = io.StringIO(), []
    loop, learning, link, calls = _loop(
        tmp_path, Agent(fail=True), err=err, record=lambda i: seen.append(i[0])
    )
    summary = _run_until(loop, lambda: learning.error is not None and loop.cycle > 20)
    assert summary.reason == "stop"  # the loop ran on until it was told to stop
    assert learning.error == "RuntimeError: the update broke" and learning.updates == 0
    assert "the learner thread failed after 0 updates" in err.getvalue()
    assert "the update broke" in err.getvalue()
    assert learning.summary()["error"] == learning.error
    # the loop drove on with what it had after the failure, and the recording went on
    r = log.read(tmp_path / "log").records
    assert np.all(r["params"] == 0) and len(r["count"]) == summary.cycles
    assert seen == list(range(summary.cycles))
    driven = [t for t, left, right in link.drives if np.allclose([left, right], [0.1, 0.2])]
    assert len(driven) >= summary.cycles - 2  # every cycle's command went out
    assert driven[-1] > loop.watchdog.stops[0][0] - 1.0 and not r["stopped"][-3:].any()
    # and the shutdown stopped the wheels first, as it does without a trainer
    assert calls.index("stop") < calls.index("flush")


# --- the updates in a learner process -------------------------------------------------------------


def _process(**kw):
    import functools

    from curio.robot.learner import LearnerProcess

    return LearnerProcess(functools.partial(Agent, **kw), nice=19)


def test_a_learner_process_learns_what_the_thread_learns(tmp_path):
    """The same updates, drawn from the same keys, on a thread and in a process: the same
    networks; the process is started by `warm` and ends when its parent's socket closes."""
    runs = {}
    for name, beside in (("thread", None), ("process", _process(noise=True))):
        loop, learning, _link, _calls = _loop(tmp_path / name, Agent(noise=True), beside=beside)
        summary = _run_until(loop, lambda learning=learning: learning.updates >= 3)
        assert summary.reason == "stop" and learning.error is None, learning.error
        runs[name] = (learning, log.read(tmp_path / name / "log").records)
        if beside is not None:
            assert beside.ready_s is not None and beside.compute_ms is not None
            assert learning.summary()["beside"] == "process"
            assert learning.summary()["process"]["nice"] == 19
            # its socket's end is its parent's end, however the parent ends: the socket closes
            # alone (no message, no close) and the child exits 0 at once
            beside._sock.close()
            assert beside._proc.wait(30.0) == 0
            assert learning.close() is None and beside.close() == 0
    # every logged params value is one of the chain p_u = p_{u-1} + 1 + U(fold_in(key, u)),
    # the chain both learners compute from the same key (two posts may reach the loop between
    # the same two cycles, so a value may be skipped)
    key = runs["thread"][0].key
    chain = [0.0]
    for u in range(100):
        _, k_learn = jax.random.split(jax.random.fold_in(key, u))
        chain.append(chain[-1] + 1.0 + float(jax.random.uniform(k_learn)))
    for name, (_, records) in runs.items():
        seen = np.unique(records["params"])
        assert seen.size >= 2, name
        nearest = np.abs(seen[:, None] - np.asarray(chain)[None, :]).min(axis=1)
        np.testing.assert_allclose(nearest, 0.0, atol=1e-5, err_msg=f"{name}: {seen}")


def test_a_learner_process_whose_parent_closes_with_its_reply_unread_exits_0():
    """A run shorter than the child's compile: the parent closes its socket with the child's
    "ready" unread, which resets the connection; the child ends as at end-of-file (exit 0),
    not with a traceback."""
    import select

    beside = _process()
    state = State(count=jnp.int32(0), params=jnp.float32(0.0))
    beside.start(state, jax.random.key(0), Agent().learned(state))
    readable, _, _ = select.select([beside._sock], [], [], 120.0)
    assert readable  # "ready" is in the parent's buffer, unread
    assert beside.close() == 0


def test_a_learner_process_that_fails_is_reported_with_its_traceback(tmp_path):
    err = io.StringIO()
    loop, learning, _link, _calls = _loop(tmp_path, Agent(), err=err, beside=_process(fail=True))
    summary = _run_until(loop, lambda: learning.error is not None and loop.cycle > 10)
    learning.close()
    assert summary.reason == "stop" and learning.updates == 0
    assert learning.error.startswith("LearnerError: the learner process failed during its start")
    assert "RuntimeError: the update broke" in learning.error  # the child's traceback
    assert "the learner thread failed after 0 updates" in err.getvalue()
    assert np.all(log.read(tmp_path / "log").records["params"] == 0)


def test_a_learner_process_that_dies_is_reported_and_the_loop_goes_on(tmp_path):
    import os
    import signal

    err = io.StringIO()
    beside = _process()
    loop, learning, _link, _calls = _loop(tmp_path, Agent(), err=err, beside=beside)

    def kill_after_one():
        if learning.updates >= 1 and beside._proc.poll() is None:
            os.kill(beside.pid, signal.SIGKILL)
        return learning.error is not None

    summary = _run_until(loop, kill_after_one)
    learning.close()
    assert summary.reason == "stop" and learning.updates >= 1
    assert "LearnerError: the learner process" in learning.error
    assert f"exit status {-signal.SIGKILL}" in learning.error
    r = log.read(tmp_path / "log").records
    assert len(r["count"]) == summary.cycles and r["params"][-1] >= 1  # it kept what it had


def test_a_learner_process_refuses_a_niceness_out_of_range():
    from curio.robot.learner import LearnerProcess

    for nice in (-1, 20, 1.5, True):
        try:
            LearnerProcess(Agent, nice=nice)
        except ValueError as exc:
            assert "nice must be an integer in 0–19" in str(exc)
        else:
            raise AssertionError(f"nice={nice!r} was accepted")


def test_a_learner_process_that_does_not_start_in_time_is_named():
    from curio.robot.learner import LearnerError

    beside = _process()
    beside.start(
        State(count=jnp.int32(0), params=jnp.float32(0.0)),
        jax.random.key(0),
        State(count=None, params=jnp.float32(0.0)),
    )
    try:
        beside.wait_ready(timeout=0.001)  # a fresh interpreter with JAX takes seconds
    except LearnerError as exc:
        assert "did not start within 0 s" in str(exc)
    else:
        raise AssertionError("a start of under 1 ms was reported ready")
    finally:
        assert beside.close() is not None  # killed or ended, and not left behind
