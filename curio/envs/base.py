"""The `Env` interface and `State` of curio's worlds: brax's, without importing brax.

brax's `brax.envs.base` takes 4–6 s to import (it brings in MuJoCo's MJX and brax's physics
pipelines), and curio's worlds use none of it: they are pure JAX. So the worlds are written
against these two, which have brax's names, fields and methods:

- `State` has brax's `State` fields (`pipeline_state`, `obs`, `reward`, `done`, `metrics`,
  `info`) and is a flax struct dataclass as brax's is, so brax's wrappers (`EpisodeWrapper`,
  `VmapWrapper`, `AutoResetWrapper`), its rollouts and its losses take it as their own.
- `Env` is brax's abstract interface: `reset(rng)`, `step(state, action)`,
  `observation_size`, `action_size`, `backend` and `unwrapped`.

When brax is imported (before or after `curio.envs`, see `curio.envs._brax`), every curio world
becomes a virtual subclass of `brax.envs.Env` (so `isinstance(envs.Pen(), brax.envs.Env)` holds,
as brax's ARS and SAC trainers check) and is registered in brax's registry as "curio_pen" and
"curio_rooms".
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import Any

import jax
from flax import struct

__all__ = ["Env", "State"]


@struct.dataclass
class State:
    """A world's state and what it returns from a step (brax's `State`, field for field).

    Attributes:
      pipeline_state: the world's own state (`CreateState` for curio's worlds).
      obs: the observation, a dict of arrays named after the Create's sensor packets.
      reward: the reward, [] (curio's worlds have none: 0).
      done: 1.0 where the episode ended, [] (curio's worlds never end one by themselves).
      metrics: arrays a wrapper or trainer tracks, by name.
      info: whatever else a wrapper keeps across steps (brax's wrappers keep theirs here).
    """

    pipeline_state: Any
    obs: Any
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
    info: dict[str, Any] = struct.field(default_factory=dict)


class Env(abc.ABC):
    """The interface of a world (brax's `Env`): reset, step and the sizes a trainer needs."""

    @abc.abstractmethod
    def reset(self, rng: jax.Array) -> State:
        """The world's initial state from a key."""

    @abc.abstractmethod
    def step(self, state: State, action: jax.Array) -> State:
        """One step of the world's dynamics under `action`."""

    @property
    @abc.abstractmethod
    def observation_size(self) -> int | Mapping[str, tuple[int, ...] | int]:
        """The shape of the observation `reset` and `step` return."""

    @property
    @abc.abstractmethod
    def action_size(self) -> int:
        """The length of the action vector `step` takes."""

    @property
    @abc.abstractmethod
    def backend(self) -> str:
        """The physics backend: curio's worlds are their own ("curio")."""

    @property
    def unwrapped(self) -> Env:
        return self
