"""curio's worlds in the shape brax's own trainers take: a flat `state` vector, `pixels/` images,
a reward and an episode end.

A `CreateWorld` observes a dict named after the Create's sensor packets and has no reward; brax's
PPO networks want `obs["state"]` (`ppo.networks.make_ppo_networks`, which reads the key
`"state"` of a dict observation) or images under keys that start with `pixels/`
(`ppo.networks_vision.make_ppo_networks_vision`), and something to maximise. `ForBraxTraining`
gives both:

    >>> from curio import envs
    >>> from curio.envs.wrappers import ForBraxTraining
    >>> env = ForBraxTraining(envs.Rooms(fixed_start=True), reward="rooms")
    >>> env.observation_size, env.action_size
    ({'state': (10,), 'pixels/view': (64, 64, 1)}, 2)

brax's PPO networks (`networks_vision.make_ppo_networks_vision`, `networks.make_ppo_networks`),
its rollout (`brax.training.acting.generate_unroll` over `brax.envs.wrappers.training.wrap(env)`)
and its loss (`ppo.losses.compute_ppo_loss`) run on it: `tests/envs/test_wrappers.py` trains a
few updates with them. brax 0.14.2's ready-made `ppo.train.train` does not run under the jax
curio pins (0.10): it calls `jax.device_put_replicated`, which jax 0.10 removed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from curio.envs.world import CreateWorld

try:
    from brax.envs.base import State, Wrapper
except ModuleNotFoundError as _err:
    if (_err.name or "").split(".")[0] != "brax":
        raise
    # one line that says what to install, rather than a traceback that ends in brax's name
    raise ModuleNotFoundError(
        "curio.envs.wrappers (curio's worlds for brax's trainers) needs brax, a dependency of "
        "curio-robot: pip install curio-robot, or pip install 'brax>=0.14,<0.15'",
        name="brax",
    ) from None

__all__ = ["REWARDS", "STATE_FIELDS", "ForBraxTraining"]

# the `state` vector, in this order, in SI units: (observation key, its length, scale to SI)
STATE_FIELDS = (
    ("bump", 2, 1.0),  # [left, right] bumper, 0 or 1
    ("wall", 1, 1.0),  # the wall sensor, 0 or 1
    ("distance", 1, 1.0),  # m driven in the last step
    ("angle", 1, 1.0),  # rad turned in the last step
    ("current", 1, 1e-3),  # A (the observation is in mA; negative while discharging)
    ("voltage", 1, 1e-3),  # V (mV)
    ("charge", 1, 1e-3),  # Ah (mAh)
    ("velocity", 2, 1.0),  # the requested [left, right] wheel speeds, m/s
)

# reward name -> what each step pays
REWARDS = {
    "rooms": "rooms entered for the first time this episode at this step (seed B's measure); "
    "the episode ends once every room has been entered",
    "forward": "metres driven in this step (the odometer, packet 19), negative in reverse; "
    "episodes end only where brax's EpisodeWrapper ends them",
}


class ForBraxTraining(Wrapper):
    """A `CreateWorld` with brax's observation layout, a reward, done, and actions in [−1, 1].

    Observations: `state`, float32 [10] (`STATE_FIELDS`: the non-image sensors in SI units),
    and `pixels/view`, the camera image as float32 [H, W, C] in [0, 1]. Actions: [left, right]
    in [−1, 1], scaled by the body's top speed into a Drive Direct command (m/s), the range of
    brax's tanh-normal policies. Metrics: `rooms_entered`, the rooms entered so far this
    episode.

    Args:
      env: a curio world (`curio.envs.Pen`, `curio.envs.Rooms` or another `CreateWorld`).
      reward: one of `REWARDS`: "rooms" (needs a world with rooms) or "forward".

    Note:
      brax's PPO `train` wraps the environment itself (episodes of `episode_length` steps,
      vmapped, reset when done), so episodes here end only as `REWARDS` says.
    """

    def __init__(self, env: CreateWorld, *, reward: str = "rooms"):
        if not isinstance(env, CreateWorld):
            raise TypeError(f"env must be a curio CreateWorld (Pen, Rooms), got {type(env)!r}")
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {sorted(REWARDS)}, got {reward!r}")
        if reward == "rooms" and len(env.layout.rooms) == 0:
            raise ValueError(
                f"reward 'rooms' needs a world with rooms; {type(env).__name__} has none "
                "(use reward='forward')"
            )
        super().__init__(env)
        self.reward = reward
        self._max_speed = float(env.body.max_speed)

    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        image = self.env.observation_size["image"]
        return {"state": (sum(n for _, n, _ in STATE_FIELDS),), "pixels/view": image}

    @property
    def action_size(self) -> int:
        return 2

    def _obs(self, obs: dict) -> dict[str, jax.Array]:
        parts = [
            jnp.reshape(jnp.asarray(obs[name], jnp.float32), (n,)) * scale
            for name, n, scale in STATE_FIELDS
        ]
        pixels = jnp.asarray(obs["image"], jnp.float32) / 255.0
        return {"state": jnp.concatenate(parts), "pixels/view": pixels}

    def _entered(self, state: State) -> jax.Array:
        return jnp.sum(state.pipeline_state.rooms_entered).astype(jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        zero = jnp.zeros((), jnp.float32)
        return state.replace(
            obs=self._obs(state.obs),
            reward=zero,
            done=zero,
            metrics={"rooms_entered": self._entered(state)},
        )

    def step(self, state: State, action: jax.Array) -> State:
        command = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0) * self._max_speed
        before = self._entered(state)
        state = self.env.step(state, command)
        entered = self._entered(state)
        if self.reward == "rooms":
            reward = entered - before
            done = jnp.all(state.pipeline_state.rooms_entered).astype(jnp.float32)
        else:
            reward = jnp.asarray(state.obs["distance"], jnp.float32)
            done = jnp.zeros((), jnp.float32)
        metrics = {**state.metrics, "rooms_entered": entered}
        return state.replace(obs=self._obs(state.obs), reward=reward, done=done, metrics=metrics)
