"""Checkpoints: bit-identical round trips, resuming a stopped run, and unfinished saves."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from absl import logging as absl_logging
from flax import struct
from jax import lax

from curio.agents.checkpoint import Checkpointer


@pytest.fixture(autouse=True)
def _quiet_orbax():
    """orbax logs every save at INFO through absl; keep warnings and errors only."""
    verbosity = absl_logging.get_verbosity()
    absl_logging.set_verbosity(absl_logging.WARNING)
    yield
    absl_logging.set_verbosity(verbosity)


class Learner(NamedTuple):
    w: jax.Array  # weights, [3] float32
    count: jax.Array  # updates so far, [] int32


@struct.dataclass
class World:
    position: jax.Array  # [2] float32
    done: jax.Array  # [] bool
    size: int = struct.field(pytree_node=False, default=5)


class RunState(NamedTuple):
    learner: Learner
    world: World
    key: jax.Array  # raw PRNG key, [2] uint32
    extras: dict


def _run_state(seed: int) -> RunState:
    key = jax.random.PRNGKey(seed)
    return RunState(
        learner=Learner(w=jax.random.normal(key, (3,)), count=jnp.int32(seed)),
        world=World(position=jnp.array([0.5, -1.25]) * seed, done=jnp.array(seed % 2 == 1)),
        key=jax.random.fold_in(key, 1),
        extras={
            "keys": jax.random.split(jax.random.fold_in(key, 2), 3),  # [3, 2] uint32
            "specials": jnp.array([jnp.nan, -0.0, jnp.inf]) * seed,
            "mask": np.array([True, False, True]) ^ bool(seed % 2),
            "steps": np.arange(4, dtype=np.int64) + seed,
            "scale": np.float32(seed / 4),
        },
    )


def _raw(x):
    if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
        return np.asarray(jax.random.key_data(x))
    return np.asarray(x)


def assert_bitwise_equal(a, b):
    """Same pytree type and structure, same leaf types, dtypes and shapes, and the same bytes."""
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert type(x) is type(y)
        assert (x.dtype, x.shape) == (y.dtype, y.shape)
        assert _raw(x).tobytes() == _raw(y).tobytes()


def test_round_trip_is_bit_identical_with_the_same_types(tmp_path):
    saved, like = _run_state(3), _run_state(0)
    with Checkpointer(tmp_path / "run") as ckpt:
        ckpt.save(7, saved)
        restored = ckpt.restore(7, like=like)
    assert_bitwise_equal(restored, saved)
    assert type(restored) is RunState
    assert type(restored.learner) is Learner
    assert type(restored.world) is World
    assert type(restored.extras["steps"]) is np.ndarray
    assert type(restored.extras["scale"]) is np.float32
    assert isinstance(restored.key, jax.Array) and restored.key.dtype == jnp.uint32


def test_typed_keys_and_shape_dtype_structs(tmp_path):
    saved = {"key": jax.random.key(1), "keys": jax.random.split(jax.random.key(2), 3)}
    like = {"key": jax.random.key(0), "keys": jax.eval_shape(lambda: saved["keys"])}
    with Checkpointer(tmp_path) as ckpt:
        ckpt.save(0, saved)
        restored = ckpt.restore(0, like=like)
    assert_bitwise_equal(restored, saved)


@pytest.mark.parametrize("max_to_keep", [1, 3, None])
def test_latest_step_and_max_to_keep(tmp_path, max_to_keep):
    steps = [0, 10, 20, 30, 40]
    with Checkpointer(tmp_path, max_to_keep=max_to_keep) as ckpt:
        assert ckpt.latest_step() is None
        for step in steps:
            ckpt.save(step, {"step": np.int32(step)})
            assert ckpt.latest_step() == step
    kept = steps[-max_to_keep:] if max_to_keep else steps
    assert sorted(int(p.name) for p in tmp_path.iterdir() if p.name.isdigit()) == kept
    with Checkpointer(tmp_path, max_to_keep=max_to_keep) as ckpt:  # as a new process sees it
        assert ckpt.latest_step() == 40
        assert ckpt.restore(kept[0], like={"step": np.int32(0)}) == {"step": kept[0]}


def test_save_refuses_a_step_not_after_the_latest(tmp_path):
    with Checkpointer(tmp_path) as ckpt:
        ckpt.save(5, {"x": np.zeros(2)})
        for step in (5, 4):
            with pytest.raises(ValueError, match=rf"cannot save step {step} in .*latest step .* 5"):
                ckpt.save(step, {"x": np.ones(2)})
        with pytest.raises(ValueError, match="non-negative"):
            ckpt.save(-1, {"x": np.ones(2)})
        assert ckpt.latest_step() == 5


def test_relative_directory_is_resolved_and_created(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with Checkpointer(os.path.join("runs", "a")) as ckpt:
        assert ckpt.directory == tmp_path / "runs" / "a"
        assert ckpt.directory.is_dir()
        ckpt.save(0, {"x": np.zeros(1)})
    assert (tmp_path / "runs" / "a" / "0").is_dir()


# A toy long run: a random walk scanned in chunks, the whole trace kept in the carry.
CHUNKS, CHUNK_LENGTH = 4, 16


class Walk(NamedTuple):
    key: jax.Array  # raw PRNG key, [2] uint32
    position: jax.Array  # [] float32
    trace: jax.Array  # positions so far, [CHUNKS, CHUNK_LENGTH] float32


def _walk_init() -> Walk:
    return Walk(
        key=jax.random.PRNGKey(11),
        position=jnp.float32(0.0),
        trace=jnp.zeros((CHUNKS, CHUNK_LENGTH)),
    )


@jax.jit
def _walk_chunk(walk: Walk, chunk: jax.Array) -> Walk:
    def step(carry, _):
        key, position = carry
        key, sub = jax.random.split(key)
        position = position + jax.random.normal(sub)
        return (key, position), position

    (key, position), positions = lax.scan(
        step, (walk.key, walk.position), None, length=CHUNK_LENGTH
    )
    return walk._replace(key=key, position=position, trace=walk.trace.at[chunk].set(positions))


def _walk(walk: Walk, chunks: range, ckpt: Checkpointer | None = None) -> Walk:
    for chunk in chunks:
        walk = _walk_chunk(walk, chunk)
        if ckpt is not None:
            ckpt.save(chunk + 1, walk)  # step n: n chunks done
    return walk


def test_a_stopped_and_resumed_run_ends_as_an_uninterrupted_one(tmp_path):
    straight = _walk(_walk_init(), range(CHUNKS))

    first = Checkpointer(tmp_path)  # the first process, stopped after chunk 2 ...
    try:
        at_stop = _walk(_walk_init(), range(2), first)
        # ... and a new process, with its own Checkpointer, picks up from the directory
        with Checkpointer(tmp_path) as second:
            start = second.latest_step()
            assert start == 2
            walk = second.restore(start, like=_walk_init())
            assert_bitwise_equal(walk, at_stop)
            resumed = _walk(walk, range(start, CHUNKS), second)
            assert second.latest_step() == CHUNKS
    finally:
        first.close()
    assert_bitwise_equal(resumed, straight)
    assert np.all(np.asarray(straight.trace) != 0)  # every chunk ran


# Observed with orbax-checkpoint 0.12.13: a save of step N writes `N.orbax-checkpoint-tmp/`
# (holding `_CHECKPOINT_METADATA` and `default.orbax-checkpoint-tmp/`, with `_sharding` and
# the array data) and renames it to `N/` when complete; a SIGKILL in between leaves the
# temporary folder. Older orbax releases appended a timestamp: `N.orbax-checkpoint-tmp-<ms>`.
@pytest.mark.parametrize(
    "stale", ["3.orbax-checkpoint-tmp", "3.orbax-checkpoint-tmp-1767225600000"]
)
def test_a_stale_temporary_folder_is_not_a_checkpoint(tmp_path, stale):
    with Checkpointer(tmp_path) as ckpt:
        for step in (1, 2):
            ckpt.save(step, {"x": np.full(3, step, np.float32)})
    leftover = tmp_path / stale
    (leftover / "default.orbax-checkpoint-tmp").mkdir(parents=True)
    (leftover / "_CHECKPOINT_METADATA").write_text("{}")
    (leftover / "default.orbax-checkpoint-tmp" / "_sharding").write_text("{}")

    with Checkpointer(tmp_path) as ckpt:
        assert ckpt.latest_step() == 2
        with pytest.raises(ValueError, match=r"step 3 .*no such step"):
            ckpt.restore(3, like={"x": np.zeros(3, np.float32)})
        np.testing.assert_array_equal(ckpt.restore(2, like={"x": np.zeros(3, np.float32)})["x"], 2)
        ckpt.save(3, {"x": np.full(3, 3, np.float32)})  # saving step 3 again works
        assert ckpt.latest_step() == 3
        np.testing.assert_array_equal(ckpt.restore(3, like={"x": np.zeros(3, np.float32)})["x"], 3)


def test_only_temporary_folders_means_no_checkpoint(tmp_path):
    (tmp_path / "0.orbax-checkpoint-tmp" / "default.orbax-checkpoint-tmp").mkdir(parents=True)
    with Checkpointer(tmp_path) as ckpt:
        assert ckpt.latest_step() is None


# A process that dies at the last moment of a save: every byte written, only orbax's final
# rename of `2.orbax-checkpoint-tmp` to `2` left to do.
_DIE_BEFORE_COMMIT = textwrap.dedent(
    """
    import os, sys
    import numpy as np
    from curio.agents.checkpoint import Checkpointer

    ckpt = Checkpointer(sys.argv[1])
    ckpt.save(1, {"x": np.arange(3.0)})
    rename = os.rename

    def die_on_commit(src, dst, *args, **kwargs):
        if os.path.basename(os.fspath(dst)).isdigit():
            os._exit(17)  # no cleanup, no finally: as abrupt as SIGKILL
        return rename(src, dst, *args, **kwargs)

    os.rename = die_on_commit
    ckpt.save(2, {"x": np.arange(3.0) + 1})
    sys.exit(0)  # never reached
    """
)


def test_a_process_killed_before_orbax_commits_leaves_no_step(tmp_path):
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    run = subprocess.run(
        [sys.executable, "-c", _DIE_BEFORE_COMMIT, str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 17, run.stderr[-3000:]
    assert (tmp_path / "2.orbax-checkpoint-tmp").is_dir()
    assert not (tmp_path / "2").exists()
    with Checkpointer(tmp_path) as ckpt:
        assert ckpt.latest_step() == 1
        np.testing.assert_array_equal(ckpt.restore(1, like={"x": np.zeros(3)})["x"], [0, 1, 2])
        ckpt.save(2, {"x": np.arange(3.0) + 1})
        assert ckpt.latest_step() == 2
    assert not (tmp_path / "2.orbax-checkpoint-tmp").exists()


def _mismatched(name: str) -> RunState:
    like = _run_state(0)
    if name == "numpy shape":  # orbax alone would ignore this one
        return like._replace(extras={**like.extras, "steps": np.arange(5, dtype=np.int64)})
    if name == "jax shape":
        return like._replace(learner=like.learner._replace(w=jnp.zeros(4)))
    if name == "dtype":  # orbax alone would cast silently
        return like._replace(learner=like.learner._replace(w=jnp.zeros(3, jnp.int32)))
    if name == "extra leaf":
        return like._replace(extras={**like.extras, "extra": np.zeros(2)})
    if name == "missing leaf":
        return like._replace(extras={k: v for k, v in like.extras.items() if k != "mask"})
    raise AssertionError(name)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("numpy shape", r"extras\.steps: saved int64\[4\], `like` has int64\[5\]"),
        ("jax shape", r"learner\.w: saved float32\[3\], `like` has float32\[4\]"),
        ("dtype", r"learner\.w: saved float32\[3\], `like` has int32\[3\]"),
        ("extra leaf", r"extras\.extra is in `like` but not in the checkpoint"),
        ("missing leaf", r"extras\.mask is in the checkpoint but not in `like`"),
    ],
)
def test_restore_into_a_mismatched_like_names_the_step_and_the_difference(tmp_path, name, message):
    with Checkpointer(tmp_path) as ckpt:
        ckpt.save(1, _run_state(1))
        with pytest.raises(ValueError, match=message) as raised:
            ckpt.restore(1, like=_mismatched(name))
    assert f"cannot restore step 1 from {tmp_path}" in str(raised.value)


def test_restore_of_a_missing_step_names_it(tmp_path):
    with Checkpointer(tmp_path) as ckpt:
        with pytest.raises(
            ValueError, match=r"step 4 from .*no such step; the steps there are \[\]"
        ):
            ckpt.restore(4, like={"x": np.zeros(1)})
        ckpt.save(1, {"x": np.zeros(1)})
        with pytest.raises(ValueError, match=r"step 4 from .*the steps there are \[1\]") as raised:
            ckpt.restore(4, like={"x": np.zeros(1)})
    assert str(tmp_path) in str(raised.value)
