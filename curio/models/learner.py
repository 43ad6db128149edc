"""Seed B's learner: the curiosity module (autoencoder + forward model) and the Q-network.

All training is pure functions of a `LearnerState` (parameters as `nnx.State` pytrees, optax
states, the reward's running statistics), so each step jits and scans:

- `model_step`: pre-training of the curiosity module, L = ½‖s − φ′(φ(s))‖² + ½‖φ(s′) − θ(φ(s), a)‖²;
- `imitation_step`: the Q-network to the demonstrator's one-hot targets;
- `train_step`: the curious phase, one fully jitted step of autoencoder, forward model and
  Q-network on one batch: rewards recomputed with the current models, normalised, the Q-learning
  loss, (with a dream horizon) Q-learning on imagined roll-outs too, and (given demonstrations
  and a weight) DQfD's large-margin loss on them.

Example:

>>> import jax
>>> learner = Learner(LearnerConfig(code_size=8), streams=1)
>>> state = learner.init(jax.random.key(0))
>>> learner.q_values(state.q, jax.numpy.zeros((2, 64, 64, 1), "uint8"),
...                  jax.numpy.zeros((2, 2))).shape
(2, 4)
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import nnx

from curio.models import dqn, dream, replay
from curio.models import reward as rw
from curio.models.imitation import imitation_loss, margin_loss
from curio.models.networks import Autoencoder, ForwardModel, QNetwork, to_float

__all__ = [
    "RANGES",
    "REWARDS",
    "Learner",
    "LearnerConfig",
    "LearnerState",
    "TrainInfo",
    "learner_config",
]


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """The learner's sizes and step sizes (the paper gives n = 32; the rest are ours).

    Attributes:
      code_size: n, the code's size (32).
      members: K, forward models in the ensemble (1 is the paper's; ≥ 2 for dreams).
      eta: η, the reward's scale.
      gamma: γ of Q-learning and of the return whose running std normalises the reward.
      model_learning_rate: Adam's step for the autoencoder and forward model.
      q_learning_rate: Adam's step for the Q-network.
      target_period: Q-learning updates between refreshes of the target network.
      stop_gradient_encoder: stop the forward loss's gradient into the encoder.
      normalise_reward: divide rewards by the running std of the intrinsic return.
      speed_input: the forward model and Q-network also read the wheel speeds.
      dream_horizon: imagined steps per roll-out (0: no dreams).
      dream_batch: roll-outs started per training step, from the batch's first states.
      dream_weight: weight of the imagined transitions' Q-loss.
      dream_epsilon: ε of the imagined policy.
      speed_step: the action's speed change, m/s.
      max_speed: the wheels' limit, m/s.
      reward: which intrinsic reward rₜ Q-learning maximises (each η/2 times):
        "error", the paper's ‖φ(sₜ₊₁) − θ(φ(sₜ), aₜ)‖² (the members' mean);
        "disagreement", the ensemble's variance Σ Var_k θₖ(φ(sₜ), aₜ) (Pathak et al. 2019);
        "progress", the error of the models as they were up to `target_period` updates ago
        minus their error now (learning progress, in the spirit of seed A's RUPEE);
        "novelty", the squared distance from φ(sₜ₊₁) to the nearest code in an episodic
        memory of this run's last `novelty_memory` codes (Savinov et al. 2019; Badia et al.
        2020), emptied at every reset.
      novelty_memory: codes the episodic memory holds.
    """

    code_size: int = 32
    members: int = 1
    eta: float = 1.0
    gamma: float = 0.95
    model_learning_rate: float = 1e-3
    q_learning_rate: float = 3e-4
    target_period: int = 100
    stop_gradient_encoder: bool = False
    normalise_reward: bool = True
    speed_input: bool = True
    dream_horizon: int = 0
    dream_batch: int = 8
    dream_weight: float = 1.0
    dream_epsilon: float = 0.1
    speed_step: float = 0.05
    max_speed: float = 0.5
    reward: str = "error"
    novelty_memory: int = 256

    def __post_init__(self):
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {self.reward!r}")
        if self.reward == "disagreement" and self.members < 2:
            raise ValueError(
                f"reward 'disagreement' needs an ensemble: members must be at least 2, "
                f"got {self.members}"
            )


# the intrinsic rewards a learner can maximise: the paper's prediction error, and three meant
# not to pay for what the models cannot learn (in the rooms all three still pay most for turning
# fast on the spot: docs/rooms.md)
REWARDS = ("error", "disagreement", "progress", "novelty")

# (low, high) of each number of `LearnerConfig`, None for no bound: every `[learner]` table
# (`configs/curious_rooms.toml`, its `[dream]`, `configs/robot_rooms.toml`) is checked against these
RANGES: dict[str, tuple] = {
    "code_size": (1, 4096),
    "members": (1, 64),
    "eta": (0.0, None),
    "gamma": (0.0, 0.9999),
    "model_learning_rate": (0.0, 1.0),
    "q_learning_rate": (0.0, 1.0),
    "target_period": (1, None),
    "dream_horizon": (0, 1000),
    "dream_batch": (1, 4096),
    "dream_weight": (0.0, None),
    "dream_epsilon": (0.0, 1.0),
    "speed_step": (1e-3, 0.5),
    "max_speed": (0.01, 0.5),
    "novelty_memory": (1, 10**6),
}


def learner_config(table, path="<config>", section: str = "learner", **changes) -> LearnerConfig:
    """A `[learner]` TOML table (a dict) as a LearnerConfig, checked against `RANGES`.

    Args:
      table: the table's keys and values; `reward` is one of REWARDS.
      path, section: what errors name.
      **changes: fields set after the table's (e.g. the world's speeds).

    Raises:
      ValueError: naming `path`, the key and what is allowed.
    """
    from curio.config import check_table

    table = dict(table)
    reward = table.pop("reward", LearnerConfig.reward)
    if reward not in REWARDS:
        raise ValueError(f"{path}: {section}.reward must be one of {list(REWARDS)}, got {reward!r}")
    values = {**check_table(path, section, LearnerConfig, table, RANGES), **changes}
    try:
        return LearnerConfig(**values, reward=reward)
    except ValueError as err:
        raise ValueError(f"{path}: [{section}] {err}") from err


class LearnerState(NamedTuple):
    """Everything the learner changes."""

    model: Any  # nnx.State of the curiosity module: {"ae": …, "fm": …}
    q: Any  # nnx.State of the Q-network
    target_q: Any  # the target network's copy
    model_opt: Any  # optax state of the curiosity module
    q_opt: Any  # optax state of the Q-network
    reward_std: rw.RunningStd  # running statistics of the intrinsic return
    step: jax.Array  # Q-learning updates so far, int32 []
    model_lag: Any = None  # the curiosity module `target_period` updates ago ("progress")
    episodic: Any = None  # this run's codes [M, n] ("novelty")
    episodic_size: Any = None  # codes written this run, int32 [] (all M slots filled once ≥ M)


class TrainInfo(NamedTuple):
    """Diagnostics of one training step (all [])."""

    ae_loss: jax.Array  # ½‖s − φ′(φ(s))‖², batch mean
    fm_loss: jax.Array  # ½‖φ(s′) − θ(φ(s), a)‖², batch and member mean
    q_loss: jax.Array  # ½(y − Q(s, a))², batch mean (and the dreams'; without λ J_E)
    reward: jax.Array  # the raw intrinsic reward, batch mean
    dream_reward: jax.Array  # the imagined reward, mean (0 without dreams)
    margin_loss: Any = 0.0  # DQfD's J_E on the demonstrations, batch mean (0 without them)


class _Curiosity(nnx.Module):
    def __init__(self, config: LearnerConfig, rngs: nnx.Rngs):
        self.ae = Autoencoder(config.code_size, rngs=rngs)
        self.fm = ForwardModel(
            config.code_size, members=config.members, speed_input=config.speed_input, rngs=rngs
        )


class Learner:
    """Builds the networks once; its methods are pure functions of states and batches.

    Args:
      config: the learner's settings.
      streams: parallel streams of experience (worlds) whose returns the reward's running std
        follows.
    """

    def __init__(self, config: LearnerConfig = LearnerConfig(), *, streams: int = 1):
        if config.dream_horizon > 0 and config.members < 2:
            raise ValueError(
                f"dreams need an ensemble: members must be at least 2 with dream_horizon = "
                f"{config.dream_horizon}, got {config.members}"
            )
        self.config = config
        self.streams = int(streams)
        # the graph definitions only: shapes are traced, no parameters are drawn (drawing them
        # here compiled every initialiser once more, about as long as `init` itself)
        self._model_def = nnx.graphdef(nnx.eval_shape(lambda: _Curiosity(config, nnx.Rngs(0))))
        self._q_def = nnx.graphdef(nnx.eval_shape(lambda: self._qnet(nnx.Rngs(0))))
        self.model_tx = optax.adam(config.model_learning_rate)
        self.q_tx = optax.adam(config.q_learning_rate)

    def _qnet(self, rngs: nnx.Rngs) -> QNetwork:
        c = self.config
        return QNetwork(
            speed_input=c.speed_input, speed_step=c.speed_step, max_speed=c.max_speed, rngs=rngs
        )

    # --- state ----------------------------------------------------------------------------------

    def init(self, key: jax.Array) -> LearnerState:
        """Fresh networks drawn from `key`."""
        k_model, k_q = jax.random.split(key)
        model = nnx.state(_Curiosity(self.config, nnx.Rngs(params=k_model)))
        q = nnx.state(self._qnet(nnx.Rngs(params=k_q)))
        return LearnerState(
            model=model,
            q=q,
            target_q=q,
            model_opt=self.model_tx.init(model),
            q_opt=self.q_tx.init(q),
            reward_std=rw.running_std_init(self.streams),
            step=jnp.int32(0),
            model_lag=model,
            episodic=jnp.zeros((self.config.novelty_memory, self.config.code_size), jnp.float32),
            episodic_size=jnp.int32(0),
        )

    def modules(self, state: LearnerState) -> tuple[Autoencoder, ForwardModel, QNetwork]:
        """The NNX modules of a state (for plots and inspection)."""
        cur = nnx.merge(self._model_def, state.model)
        return cur.ae, cur.fm, nnx.merge(self._q_def, state.q)

    # --- pure pieces ----------------------------------------------------------------------------

    def q_values(self, q_params, image: jax.Array, speeds: jax.Array) -> jax.Array:
        """Q(s, ·) [B, 4] of uint8 frames [B, 64, 64, 1] at speeds [B, 2]."""
        return self._q(q_params, to_float(image), speeds)

    def _q(self, q_params, frames, speeds):
        return nnx.merge(self._q_def, q_params)(frames, speeds)

    def _losses(self, model_params, batch: replay.Batch):
        cur = nnx.merge(self._model_def, model_params)
        s, s_next = to_float(batch.image), to_float(batch.next_image)
        z = cur.ae.encode(s)
        ae_loss = 0.5 * jnp.mean(jnp.sum((s - cur.ae.decode(z)) ** 2, axis=(1, 2, 3)))
        z_next = cur.ae.encode(s_next)
        z_in = jax.lax.stop_gradient(z) if self.config.stop_gradient_encoder else z
        if self.config.stop_gradient_encoder:
            z_next = jax.lax.stop_gradient(z_next)
        predicted = cur.fm(z_in, batch.action, batch.next_speeds)
        err = jnp.sum((z_next[None] - predicted) ** 2, axis=-1)  # [K, B]
        fm_loss = 0.5 * jnp.mean(err)
        reward = 0.5 * self.config.eta * jnp.mean(err, axis=0)
        return ae_loss, fm_loss, jax.lax.stop_gradient(reward), (cur, z)

    def reward(self, model_params, batch: replay.Batch) -> jax.Array:
        """The raw intrinsic reward rₜ = η/2 ‖φ(sₜ₊₁) − θ(φ(sₜ), aₜ)‖² of each transition, [B]."""
        return self._losses(model_params, batch)[2]

    def online_reward(self, state: LearnerState, batch: replay.Batch) -> jax.Array:
        """The configured intrinsic reward (`LearnerConfig.reward`) of each transition, [B]."""
        return self._reward(state, state.model, batch)

    def _reward(self, state: LearnerState, model_params, batch: replay.Batch) -> jax.Array:
        cfg = self.config
        if cfg.reward == "error":
            return self._losses(model_params, batch)[2]
        cur = nnx.merge(self._model_def, model_params)
        s, s_next = to_float(batch.image), to_float(batch.next_image)
        z, z_next = cur.ae.encode(s), cur.ae.encode(s_next)
        if cfg.reward == "disagreement":
            r = rw.disagreement(cur.fm(z, batch.action, batch.next_speeds), cfg.eta)
        elif cfg.reward == "progress":
            then = self._losses(state.model_lag, batch)[2]
            r = then - self._losses(model_params, batch)[2]
        else:  # novelty
            d2 = jnp.sum((z_next[:, None, :] - state.episodic[None]) ** 2, axis=-1)  # [B, M]
            filled = jnp.arange(cfg.novelty_memory) < state.episodic_size  # all once full
            nearest = jnp.min(jnp.where(filled[None], d2, jnp.inf), axis=-1)
            r = 0.5 * cfg.eta * jnp.where(state.episodic_size > 0, nearest, 0.0)
        return jax.lax.stop_gradient(r)

    def remember(self, state: LearnerState, batch: replay.Batch) -> LearnerState:
        """Add the codes of `batch`'s next frames to the episodic memory ("novelty" only)."""
        if self.config.reward != "novelty":
            return state
        cur = nnx.merge(self._model_def, state.model)
        codes = jax.lax.stop_gradient(cur.ae.encode(to_float(batch.next_image)))
        m = self.config.novelty_memory
        b = codes.shape[0]
        slots = (state.episodic_size + jnp.arange(b)) % m  # a ring, oldest overwritten
        return state._replace(
            episodic=state.episodic.at[slots].set(codes),
            episodic_size=(state.episodic_size + b).astype(jnp.int32),
        )

    def forget(self, state: LearnerState, reset) -> LearnerState:
        """Empty the episodic memory where `reset` (bool []): a new run begins."""
        return state._replace(episodic_size=jnp.where(reset, 0, state.episodic_size))

    def observe(self, state: LearnerState, reward: jax.Array) -> LearnerState:
        """Fold one on-line step's rewards, one per stream [streams], into the running std."""
        return state._replace(
            reward_std=rw.running_std_update(state.reward_std, reward, self.config.gamma)
        )

    def scale(self, state: LearnerState) -> jax.Array:
        """What rewards are divided by: the running std of the return (1 without it), []."""
        if not self.config.normalise_reward:
            return jnp.float32(1.0)
        return jnp.sqrt(state.reward_std.var) + 1e-8

    def ae_loss(self, model_params, image: jax.Array) -> jax.Array:
        """½‖s − φ′(φ(s))‖², mean over uint8 frames [B, 64, 64, 1] (for the test set)."""
        ae = nnx.merge(self._model_def, model_params).ae
        s = to_float(image)
        return 0.5 * jnp.mean(jnp.sum((s - ae(s)) ** 2, axis=(1, 2, 3)))

    # --- training steps -------------------------------------------------------------------------

    def model_step(self, state: LearnerState, batch: replay.Batch):
        """One Adam step of the curiosity module on L_AE + L_FM; returns (state, TrainInfo)."""

        def loss_fn(params):
            ae_loss, fm_loss, reward, _ = self._losses(params, batch)
            return ae_loss + fm_loss, (ae_loss, fm_loss, reward)

        (_, (ae_loss, fm_loss, reward)), grads = jax.value_and_grad(loss_fn, has_aux=True)(
            state.model
        )
        updates, opt = self.model_tx.update(grads, state.model_opt, state.model)
        model = optax.apply_updates(state.model, updates)
        zero = jnp.float32(0.0)
        info = TrainInfo(ae_loss, fm_loss, zero, jnp.mean(reward), zero)
        return state._replace(model=model, model_opt=opt), info

    def imitation_step(self, state: LearnerState, batch: replay.Batch):
        """One Adam step of the Q-network towards one-hot targets of `batch.action`.

        The target network follows, so Q-learning afterwards starts from the imitation.
        Returns (state, loss).
        """

        def loss_fn(q_params):
            return imitation_loss(self.q_values(q_params, batch.image, batch.speeds), batch.action)

        loss, grads = jax.value_and_grad(loss_fn)(state.q)
        updates, opt = self.q_tx.update(grads, state.q_opt, state.q)
        q = optax.apply_updates(state.q, updates)
        return state._replace(q=q, target_q=q, q_opt=opt), loss

    def train_step(
        self,
        state: LearnerState,
        batch: replay.Batch,
        key: jax.Array,
        demo: replay.Batch | None = None,
        *,
        demo_weight: float = 0.0,
        demo_margin: float = 0.8,
    ):
        """The curious phase's step: autoencoder, forward model and Q-network, one Adam step each.

        Rewards come from the current models (before this step's update), divided by the
        running std of the return; the Q-target is yₜ = rₜ + γ maxₐ Q̄(sₜ₊₁, a). With a dream
        horizon H, `dream_batch` roll-outs of H imagined steps start from the batch's first
        states and their transitions add `dream_weight` × their Q-loss. Given a batch of
        demonstrations `demo` and `demo_weight` λ > 0, the Q-network's loss is

            L = L_Q + λ J_E,   J_E = mean over demo of maxₐ [Q(s, a) + l(a_E, a)] − Q(s, a_E)

        with l = `demo_margin` for a ≠ a_E, 0 else (DQfD's supervised loss, Hester et al.
        2018, eq. 3 and 5, without its n-step and L2 terms). With λ = 0 or no `demo` the step
        is the one without them, operation for operation.

        Args:
          state: the learner's state.
          batch: on-line transitions [B, ...].
          key: the dream roll-outs' key.
          demo: demonstrations [B_E, ...] whose `action` is the demonstrator's, or None.
          demo_weight: λ (a Python float: it is part of the compiled step).
          demo_margin: the margin l (a Python float).

        Returns:
          (state, TrainInfo).

        Note:
          The paper switches from imitation to Q-learning and keeps nothing of the first;
          `demo_weight` is curio's (docs/rooms.md).
        """
        cfg = self.config
        scale = self.scale(state)

        def model_loss(params):
            ae_loss, fm_loss, reward, (_, z) = self._losses(params, batch)
            return ae_loss + fm_loss, (ae_loss, fm_loss, reward, z)

        (_, (ae_loss, fm_loss, reward, z)), m_grads = jax.value_and_grad(model_loss, has_aux=True)(
            state.model
        )
        if cfg.reward != "error":
            reward = self._reward(state, state.model, batch)
        z = jax.lax.stop_gradient(z)
        y = dqn.td_target(
            reward / scale,
            self.q_values(state.target_q, batch.next_image, batch.next_speeds),
            cfg.gamma,
        )
        dream_reward = jnp.float32(0.0)
        if cfg.dream_horizon > 0:
            cur = nnx.merge(self._model_def, state.model)
            b = min(cfg.dream_batch, batch.action.shape[0])
            imagined = dream.rollout(
                key,
                code=z[:b],
                speeds=batch.speeds[:b],
                decode=cur.ae.decode,
                forward=cur.fm,
                q_values=lambda f, v: self._q(state.q, f, v),
                horizon=cfg.dream_horizon,
                epsilon=cfg.dream_epsilon,
                eta=cfg.eta,
                speed_step=cfg.speed_step,
                max_speed=cfg.max_speed,
            )
            dream_reward = jnp.mean(imagined.reward)
            # put imagined rewards on the real ones' scale: their means match
            r_img = imagined.reward * jnp.mean(reward / scale) / (dream_reward + 1e-8)
            y_img = dqn.td_target(
                r_img,
                self._q(state.target_q, imagined.next_image, imagined.next_speeds),
                cfg.gamma,
            )
        frames = to_float(batch.image)
        supervised = demo is not None and demo_weight > 0

        def q_loss_fn(q_params):
            loss = dqn.q_loss(self._q(q_params, frames, batch.speeds), batch.action, y)
            if cfg.dream_horizon > 0:
                q_img = self._q(q_params, imagined.image, imagined.speeds)
                loss = loss + cfg.dream_weight * dqn.q_loss(q_img, imagined.action, y_img)
            return loss

        if supervised:
            demo_frames = to_float(demo.image)

            def total_loss_fn(q_params):
                q_demo = self._q(q_params, demo_frames, demo.speeds)
                j_e = margin_loss(q_demo, demo.action, demo_margin)
                loss = q_loss_fn(q_params)
                return loss + demo_weight * j_e, (loss, j_e)

            (_, (q_loss, j_e)), q_grads = jax.value_and_grad(total_loss_fn, has_aux=True)(state.q)
        else:  # the paper's step, unchanged
            q_loss, q_grads = jax.value_and_grad(q_loss_fn)(state.q)
            j_e = jnp.float32(0.0)
        m_updates, model_opt = self.model_tx.update(m_grads, state.model_opt, state.model)
        q_updates, q_opt = self.q_tx.update(q_grads, state.q_opt, state.q)
        model = optax.apply_updates(state.model, m_updates)
        q = optax.apply_updates(state.q, q_updates)
        count = state.step + 1
        target = dqn.refresh_target(count, q, state.target_q, cfg.target_period)
        lag = state.model_lag
        if cfg.reward == "progress":  # the lagged models refresh with the target
            lag = dqn.refresh_target(count, model, lag, cfg.target_period)
        new = state._replace(
            model=model,
            q=q,
            target_q=target,
            model_opt=model_opt,
            q_opt=q_opt,
            step=count,
            model_lag=lag,
        )
        info = TrainInfo(ae_loss, fm_loss, q_loss, jnp.mean(reward), dream_reward, j_e)
        return new, info
