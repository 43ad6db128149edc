"""Checkpoints of a long experiment's state, so a stopped run resumes bit-for-bit.

A run that scans over chunks saves its whole carry after each chunk; a new process makes a new
`Checkpointer` on the same directory, restores `latest_step()` into the shape of its initial
state, and carries on. Finishing that way gives exactly the arrays of a run never stopped,
provided everything the run depends on (PRNG keys included) lives in the saved state.

Built on orbax-checkpoint's `CheckpointManager`: a save is written under
`<step>.orbax-checkpoint-tmp` and renamed to `<step>` only once complete, so a process killed
mid-save leaves a temporary folder that `latest_step` never counts. Saving that step again
replaces the leftover.
"""

from __future__ import annotations

import logging
import operator
import pathlib
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

__all__ = ["Checkpointer"]


class _NoWaitWarning(logging.Filter):
    """Drops orbax's "Waiting for previous save to complete took N seconds" warning.

    orbax's `CheckpointManager.save` logs it (through absl's logger) when the previous,
    asynchronous save took over a second to finish. A run that saves after every chunk while
    the next chunk keeps the CPU busy waits that long as a matter of course; the wait is what
    makes each checkpoint whole before the next, so the warning says nothing to act on, and on a
    terminal it lands in the middle of the progress bar.
    """

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("Waiting for previous save to complete")


logging.getLogger("absl").addFilter(_NoWaitWarning())

# What orbax may raise while reading a checkpoint that does not fit: wrapped into one ValueError
# that names the directory and the step. Others (MemoryError, KeyboardInterrupt) pass untouched.
_RESTORE_ERRORS = (ValueError, TypeError, KeyError, OSError)

# Differences listed in an error message; the rest are counted.
_MAX_LISTED = 8


class Checkpointer:
    """Saves and restores the pytree state of one run, one checkpoint per step.

    Leaves may be JAX or NumPy arrays of any dtype (bool, uint32 raw PRNG keys, typed
    `jax.random.key` arrays), NumPy scalars or Python numbers; containers may be dicts, lists,
    tuples, NamedTuples and `flax.struct` dataclasses. Static dataclass fields
    (`pytree_node=False`) are not saved: they come back from `like` on restore.

    Example:

    >>> import tempfile
    >>> import jax.numpy as jnp
    >>> with tempfile.TemporaryDirectory() as d, Checkpointer(d) as ckpt:
    ...     ckpt.save(3, {"w": jnp.arange(3.0)})
    ...     print(ckpt.latest_step(), ckpt.restore(3, like={"w": jnp.zeros(3)})["w"])
    3 [0. 1. 2.]

    Args:
      directory: folder of this run's checkpoints; created if missing. A relative path is
        resolved against the working directory now, as orbax needs an absolute one.
      max_to_keep: how many of the newest checkpoints to keep; older ones are deleted after
        each save. None keeps all.
    """

    def __init__(self, directory: str | pathlib.Path, *, max_to_keep: int | None = 2):
        if max_to_keep is not None and (
            isinstance(max_to_keep, bool) or operator.index(max_to_keep) < 1
        ):
            raise ValueError(f"max_to_keep must be a positive int or None, got {max_to_keep!r}")
        self._directory = pathlib.Path(directory).expanduser().resolve()
        self._directory.mkdir(parents=True, exist_ok=True)
        options = ocp.CheckpointManagerOptions(
            create=True,
            preservation_policy=ocp.checkpoint_managers.LatestN(n=max_to_keep),
        )
        # Register the handler for orbax's single unnamed item up front: otherwise a manager
        # learns it only from its own first save, and a new process could not read metadata.
        registry = ocp.handlers.DefaultCheckpointHandlerRegistry()
        for args in (ocp.args.StandardSave, ocp.args.StandardRestore):
            registry.add(ocp.checkpoint_manager.DEFAULT_ITEM_NAME, args)
        self._manager = ocp.CheckpointManager(
            self._directory, options=options, handler_registry=registry
        )
        self._closed = False

    @property
    def directory(self) -> pathlib.Path:
        """The absolute folder holding the checkpoints."""
        return self._directory

    def save(self, step: int, state: Any) -> None:
        """Saves `state` as checkpoint `step` and returns once it is finalised on disk.

        Args:
          step: a non-negative int, greater than every step already saved here.
          state: a pytree of arrays.

        Raises:
          ValueError: `step` is negative or not after `latest_step()` (orbax would skip such
            a save silently), or orbax cannot save a leaf of `state`.
        """
        step = _as_step(step)
        latest = self.latest_step()
        if latest is not None and step <= latest:
            raise ValueError(
                f"cannot save step {step} in {self._directory}: the latest step there is "
                f"{latest}, and steps must increase"
            )
        try:
            # `force` skips orbax's save-interval policy: the caller decides when to save.
            self._manager.save(step, args=ocp.args.StandardSave(state), force=True)
            # Finalisation (the rename of the temporary folder) runs on a background thread;
            # the caller may be killed as soon as this returns, so wait for it. This also
            # re-raises any error from the background write.
            self._manager.wait_until_finished()
        except (ValueError, TypeError) as err:
            raise ValueError(f"cannot save step {step} in {self._directory}: {err}") from err

    def latest_step(self) -> int | None:
        """The newest finalised step, or None when there is none; unfinished saves never count."""
        return self._manager.latest_step()

    def restore(self, step: int, like: Any) -> Any:
        """Reads checkpoint `step` back into the structure, shapes and dtypes of `like`.

        Args:
          step: a step saved here, e.g. `latest_step()`.
          like: an example of the state, e.g. the run's initial state. Its leaves may be
            arrays, scalars or `jax.ShapeDtypeStruct`s; they say where the arrays come back:
            NumPy leaves restore as NumPy, JAX leaves as JAX arrays with their sharding.

        Returns:
          A pytree of `like`'s type whose arrays are bit-identical to those saved.

        Raises:
          ValueError: no checkpoint `step` here, or the checkpoint's paths, shapes or dtypes
            differ from `like`'s. Orbax itself would cast a different dtype and ignore the
            shape of a NumPy leaf, so both are checked here first.
        """
        step = _as_step(step)
        where = f"cannot restore step {step} from {self._directory}"
        steps = list(self._manager.all_steps())
        if step not in steps:
            raise ValueError(f"{where}: no such step; the steps there are {sorted(steps)}")
        try:
            saved = self._manager.item_metadata(step)
        except _RESTORE_ERRORS as err:
            raise ValueError(f"{where}: cannot read its metadata: {err}") from err
        if saved is None:  # pragma: no cover - only for checkpoints written by another tool
            raise ValueError(f"{where}: it has no metadata")
        differences = _differences(ocp.tree.to_flat_dict(saved.tree), like)
        if differences:
            listed = "; ".join(differences[:_MAX_LISTED])
            more = len(differences) - _MAX_LISTED
            listed += f"; and {more} more" if more > 0 else ""
            raise ValueError(f"{where}: the checkpoint and `like` differ: {listed}")
        # orbax restores arrays and Python numbers but not NumPy scalars: read those as 0-d
        # arrays and turn them back into scalars of the same type.
        target = jax.tree.map(lambda x: np.asarray(x) if isinstance(x, np.generic) else x, like)
        try:
            restored = self._manager.restore(step, args=ocp.args.StandardRestore(target))
        except _RESTORE_ERRORS as err:
            raise ValueError(f"{where}: {err}") from err
        return jax.tree.map(
            lambda x, r: type(x)(r[()]) if isinstance(x, np.generic) else r, like, restored
        )

    def close(self) -> None:
        """Waits for any save in flight and releases orbax's threads; safe to call twice."""
        if not self._closed:
            self._closed = True
            self._manager.close()

    def __enter__(self) -> Checkpointer:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Checkpointer({str(self._directory)!r})"


def _as_step(step: int) -> int:
    if isinstance(step, bool):
        raise TypeError(f"step must be an int, got {step!r}")
    step = operator.index(step)
    if step < 0:
        raise ValueError(f"step must be non-negative, got {step}")
    return step


def _describe(shape: tuple[int, ...], dtype: Any) -> str:
    return f"{np.dtype(dtype).name}[{', '.join(map(str, shape))}]"


def _stored_shape_dtype(leaf: Any) -> tuple[tuple[int, ...], np.dtype]:
    """The shape and dtype a leaf of `like` has on disk: typed keys are stored as their data."""
    if isinstance(leaf, (int, float, complex)):  # bool is an int
        value = np.asarray(leaf)
        return value.shape, value.dtype
    if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
        data = jax.eval_shape(jax.random.key_data, leaf)
        return tuple(data.shape), np.dtype(data.dtype)
    return tuple(leaf.shape), np.dtype(leaf.dtype)


def _differences(saved: dict[tuple[str, ...], Any], like: Any) -> list[str]:
    """Every path missing on one side, and every leaf whose shape or dtype differs."""
    wanted = ocp.tree.to_flat_dict(like)
    name = ".".join
    found = [f"{name(p)} is in `like` but not in the checkpoint" for p in wanted if p not in saved]
    found += [f"{name(p)} is in the checkpoint but not in `like`" for p in saved if p not in wanted]
    for path, leaf in wanted.items():
        meta = saved.get(path)
        if meta is None:
            continue
        if not hasattr(leaf, "dtype") and not isinstance(leaf, (int, float, complex)):
            found.append(f"{name(path)}: `like` has a {type(leaf).__name__}, not an array")
            continue
        shape, dtype = _stored_shape_dtype(leaf)
        meta_shape, meta_dtype = getattr(meta, "shape", None), getattr(meta, "dtype", None)
        if meta_shape is None or meta_dtype is None:
            found.append(f"{name(path)}: the checkpoint holds {type(meta).__name__}, not an array")
        elif (tuple(meta_shape), np.dtype(meta_dtype)) != (shape, dtype):
            found.append(
                f"{name(path)}: saved {_describe(meta_shape, meta_dtype)}, "
                f"`like` has {_describe(shape, dtype)}"
            )
    return found
