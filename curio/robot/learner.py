"""Seed B's network updates in a process of their own, beside the robot's 30 ms loop.

A learner thread in the agent's process shares its XLA runtime with the loop's step: while an
update's programs run, the step's program waits behind them (measured: the step's p99 19.9 ms
with a thread updating back to back against 4.0 ms alone, and 7.4 ms with the same updates in
a process at nice 19; `scripts/bench_rooms_agent.py`, BENCHMARKS.md). `LearnerProcess` is that
process:

    agent process (the loop, `trainer.Learning`)         learner process (this module)
        start(state, key, learned)  ---- start ---->  builds the agent, compiles its update
                                    <--- ready -----
        update(part, u)             ---- part ----->  swap(part, its networks); sample; learn
                                    <--- learned ---  the new networks (`agent.learned`)

The process keeps the networks and optimiser states it learned (`LEARNED_FIELDS`), so each
update sends only what the acting state holds besides them (`agent.for_learner`: the on-line
replay, the return's running std; about 1 MB for seed B) and gets back only the learned part.
That comes packed, one buffer per dtype, and is put on the device and unpacked by one jitted
call: seed B's 147 arrays put on the device one by one took 7 ms with the interpreter lock
held, which the loop waited for; packed, 1.3 ms. Update u draws from `fold_in(key, u)` in both
places, so a process and a thread learn alike.

The child is a fresh interpreter (`python -m curio.robot.learner`, as the fake Create and the
driver are), at `nice` (default 19: every update waits for the loop, never the loop for it),
in a session of its own (Ctrl-C is the parent's). Messages are pickles, length-prefixed, on a
Unix socket pair; the child ends when its end of the socket reads end-of-file, so it never
outlives the agent's process however that ends. An exception in the child comes back as its
traceback, and the parent raises it as `LearnerError`; a child that dies is reported with its
exit status.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import socket
import struct
import subprocess
import sys
import time
from typing import Any

from curio.robot import child

__all__ = ["LearnerError", "LearnerProcess"]

READY_TIMEOUT_S = 300.0  # the child's start: a fresh interpreter, JAX, the update's compile
_HEADER = struct.Struct("!Q")


class LearnerError(RuntimeError):
    """The learner process failed (its traceback or exit status in the message)."""


def _send(sock: socket.socket, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=5)
    sock.sendall(_HEADER.pack(len(data)))
    sock.sendall(data)


def _recv(sock: socket.socket) -> Any:
    """The next message, or raise EOFError where the other end closed (ConnectionResetError
    where it closed with a message of this end's unread)."""
    (size,) = _HEADER.unpack(_read(sock, _HEADER.size))
    return pickle.loads(_read(sock, size))


def _read(sock: socket.socket, size: int) -> bytearray:
    buf = bytearray(size)
    view, got = memoryview(buf), 0
    while got < size:
        n = sock.recv_into(view[got:], size - got)
        if n == 0:
            raise EOFError("the other end closed the socket")
        got += n
    return buf


class _Packing:
    """How a pytree of NumPy arrays travels as one buffer per dtype: `pack` in the child,
    `unpack` (jitted: the leaves come out on the device) in the parent."""

    def __init__(self, tree):
        import numpy as np

        leaves, self.treedef = _flatten(tree)
        self.shapes = [tuple(np.shape(x)) for x in leaves]
        self.groups: dict[str, list[int]] = {}
        for i, x in enumerate(leaves):
            dtype = np.dtype(x.dtype)
            if dtype.kind not in "biuf":
                raise TypeError(f"a learned array of dtype {dtype} cannot be packed")
            self.groups.setdefault(dtype.str, []).append(i)

    def signature(self):
        return self.treedef, self.shapes, self.groups

    def pack(self, tree) -> dict:
        import numpy as np

        leaves, _ = _flatten(tree)
        return {
            k: np.concatenate([np.asarray(leaves[i]).ravel() for i in idx])
            for k, idx in self.groups.items()
        }

    def unpacker(self):
        """A jitted `buffers -> tree` (the tree's leaves on the device)."""
        import math

        import jax

        def unpack(buffers):
            leaves = [None] * len(self.shapes)
            for k, idx in self.groups.items():
                at = 0
                for i in idx:
                    n = math.prod(self.shapes[i])
                    leaves[i] = buffers[k][at : at + n].reshape(self.shapes[i])
                    at += n
            return jax.tree.unflatten(self.treedef, leaves)

        return jax.jit(unpack)


def _flatten(tree):
    import jax

    return jax.tree.flatten(tree)


class LearnerProcess:
    """The agent's updates in a child process (`trainer.Learning(beside=LearnerProcess(...))`).

    Args:
      factory: a picklable `() -> agent` that builds, in the child, an agent with the parent's
        `sample`, `learn`, `swap`, `for_learner` and `learned` (for seed B
        `functools.partial(RoomsAgent, agent_config, learner_config)`: pre-trained networks
        come with the first state, not with the factory).
      nice: the child's niceness, 0–19 (19: it runs only where the loop leaves a core idle).

    Attributes:
      pid: the child's process id (None before `start`).
      ready_s: seconds from `start` until the child had compiled its update (None before).
      compute_ms: the newest update's time inside the child, ms.
    """

    def __init__(self, factory, *, nice: int = 19):
        if isinstance(nice, bool) or not isinstance(nice, int) or not 0 <= nice <= 19:
            raise ValueError(f"nice must be an integer in 0–19, got {nice!r}")
        self.factory, self.nice = factory, nice
        self._sock: socket.socket | None = None
        self._proc: subprocess.Popen | None = None
        self._t0 = 0.0
        self._ready = False
        self._packing = self._unpack = None
        self.ready_s: float | None = None
        self.compute_ms: float | None = None

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def start(self, state, key, learned) -> None:
        """Start the child with the agent's whole `state` (its networks the child's first) and
        the updates' `key`; returns once the unpacking of what comes back (the shape of
        `learned`, `agent.learned(state)`) is compiled here, while the child compiles its
        update (`update` waits for it). Raises LearnerError where the child could not be
        started."""
        import jax
        import numpy as np

        if self._proc is not None:
            raise RuntimeError("a LearnerProcess starts once; make a new one")
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "curio.robot.learner", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),),
                stdin=subprocess.DEVNULL,
                env=child.with_compile_cache(dict(os.environ)),
                start_new_session=True,  # Ctrl-C is the parent's; the child ends with its socket
            )
        except OSError as exc:
            mine.close()
            raise LearnerError(f"the learner process could not be started: {exc}") from exc
        finally:
            theirs.close()
        self._sock, self._t0 = mine, time.monotonic()
        key_data = np.asarray(jax.random.key_data(key))
        try:
            _send(mine, ("start", self.factory, jax.device_get(state), key_data, self.nice))
        except OSError:
            self._reply("start")  # the child is gone already: say why
            raise
        # compiled before the loop: not traced on the learner thread while the wheels drive
        learned = jax.device_get(learned)
        self._packing = _Packing(learned)
        self._unpack = self._packing.unpacker()
        jax.block_until_ready(self._unpack(self._packing.pack(learned)))

    def wait_ready(self, timeout: float = READY_TIMEOUT_S) -> None:
        """Block until the child has compiled its update. Raises LearnerError on its failure."""
        if self._ready:
            return
        if self._sock is None:
            raise RuntimeError("start the learner process first")
        self._sock.settimeout(timeout)
        try:
            reply = self._reply("start")
        except TimeoutError:
            raise LearnerError(
                f"the learner process did not start within {timeout:.0f} s"
            ) from None
        finally:
            self._sock.settimeout(None)
        if reply[0] != "ready":
            raise LearnerError(f"the learner process sent {reply[0]!r} where 'ready' was due")
        if reply[1] != self._packing.signature():
            raise LearnerError(
                "the learner process learns networks of another shape than this agent's "
                "(its factory builds another agent)"
            )
        self._ready = True
        self.ready_s = time.monotonic() - self._t0

    def update(self, part, updates: int):
        """Update number `updates` (0-based) on `part` (`agent.for_learner(state)`): returns
        `(learned, info)`, `agent.learned` of the new state on the device and its TrainInfo as
        NumPy, after the child's compile if it is still compiling. Raises LearnerError on the
        child's failure or death."""
        import jax

        self.wait_ready()
        try:
            _send(self._sock, ("update", jax.device_get(part), int(updates)))
        except OSError:
            self._reply("update")  # the child is gone: say why
            raise
        reply = self._reply("update")
        if reply[0] != "learned":
            raise LearnerError(f"the learner process sent {reply[0]!r} where 'learned' was due")
        _, buffers, info, ms = reply
        self.compute_ms = ms
        return self._unpack(buffers), info

    def _reply(self, during: str):
        try:
            reply = _recv(self._sock)
        except TimeoutError:
            raise  # `wait_ready`'s: the child is alive, only slow
        except (EOFError, OSError):
            code = None
            with contextlib.suppress(Exception):
                code = self._proc.wait(5.0)
            raise LearnerError(
                f"the learner process (pid {self.pid}) ended during its {during} "
                f"(exit status {code})"
            ) from None
        if reply[0] == "error":
            raise LearnerError(f"the learner process failed during its {during}:\n{reply[1]}")
        return reply

    def close(self, timeout: float = 5.0) -> int | None:
        """End the child (its socket closes; killed after `timeout` s inside an update).
        Returns its exit status."""
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None
        if self._proc is None:
            return None
        try:
            return self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            return self._proc.wait()


# --- the child's side ---------------------------------------------------------------------------


def _serve(sock: socket.socket) -> int:
    """The child: start, then updates until the socket reads end-of-file."""
    import traceback

    try:
        message = _recv(sock)
    except (EOFError, ConnectionResetError):
        return 0
    try:
        kind, factory, state, key_data, nice = message
        if kind != "start":
            raise ValueError(f"the first message must be 'start', got {kind!r}")
        with contextlib.suppress(OSError):
            os.nice(nice - os.nice(0))
        import jax

        agent = factory()
        key = jax.random.wrap_key_data(key_data)
        learn, sample = jax.jit(agent.learn), jax.jit(agent.sample)

        def one(work, updates):
            k_sample, k_learn = jax.random.split(jax.random.fold_in(key, updates))
            new, info = learn(work, sample(work, k_sample), k_learn)
            return jax.block_until_ready(new), info

        mine = jax.device_put(state)
        learned, _ = one(mine, 2**31 - 1)  # compile (the result is dropped)
        packing = _Packing(jax.device_get(agent.learned(learned)))
    except Exception:
        with contextlib.suppress(OSError):
            _send(sock, ("error", traceback.format_exc()))
        return 1
    try:
        _send(sock, ("ready", packing.signature()))
    except OSError:  # the parent went while this compiled
        return 0
    while True:
        try:
            message = _recv(sock)
        except (EOFError, ConnectionResetError):
            # the parent closed the socket (a reset where it closed with this child's "ready"
            # or last reply unread): the run is over, not an error
            return 0
        try:
            kind, part, updates = message
            t0 = time.perf_counter()
            mine, info = one(agent.swap(jax.device_put(part), mine), updates)
            ms = (time.perf_counter() - t0) * 1e3
            learned = packing.pack(jax.device_get(agent.learned(mine)))
            reply = ("learned", learned, jax.device_get(info), ms)
        except Exception:
            with contextlib.suppress(OSError):
                _send(sock, ("error", traceback.format_exc()))
            return 1
        try:
            _send(sock, reply)
        except OSError:
            return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    sock = socket.socket(fileno=int(argv[0]))
    try:
        return _serve(sock)
    finally:
        sock.close()


if __name__ == "__main__":
    raise SystemExit(main())
