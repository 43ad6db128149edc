"""Seed B's curious phase (section III, Figs. 6 and 7): Q-learning on the intrinsic reward,
on-line, with a 128-memory replay, from the imitation (`imitation_curiosity`, the paper's), from
scratch (`curiosity`), and from the imitation with dream roll-outs (`dream`).

An update is the paper's epoch: `decisions_per_update` decisions in every world, each into the
replay, then one training step. After every `reset_every` updates the worlds go back to the
start pose, so each world's stretch between resets is one run, and its rooms entered are counted
as the paper counted them.

With `[curiosity] imitation_weight` λ > 0 (curio's, off by default) each update's Q-loss also
holds λ × DQfD's large-margin loss on a minibatch of the pre-training demonstrations, so that
Q-learning on the intrinsic reward does not overwrite the imitation it starts from.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from curio.experiments.rooms.view import log
from curio.experiments.rooms.worlds import Setup, take_action
from curio.models import dqn, replay
from curio.models.learner import Learner, LearnerState


@functools.partial(jax.jit, static_argnames=("setup", "learner"))
def curious_update(
    key: jax.Array, carry, t: jax.Array, fresh, demos=None, *, setup: Setup, learner
):
    """One update of the curious phase, a pure function of `key`, `carry` and `t`.

    `decisions_per_update` decisions, each ε-greedy actions in every world, `action_repeat`
    world steps, the new transitions into the replay and their on-line reward into the running
    std; then one `train_step` on a batch sampled from the replay. After every `reset_every`
    updates the worlds go back to `fresh` (the start pose) at rest and the running return
    restarts.

    Args:
      key: the phase's key; update t draws from `fold_in(key, t)`.
      carry: (learner state, replay, world states [W], speeds [W, 2]).
      t: the update's index, int32 [].
      fresh: the world states at the start pose [W].
      demos: the demonstrations' replay (`replay.ReplayState`), or None. With
        `curiosity.imitation_weight` λ > 0 a minibatch of `pretrain.batch` of them is drawn
        each update (from a key folded out of the replay's sample key, so the other draws are
        unchanged) and its large-margin loss joins the Q-loss; with λ = 0 or None they are
        not read and the update is today's.
      setup: the worlds and the config (static).
      learner: the curious learner (static; compiled once per learner).

    Returns:
      (carry, (TrainInfo, the mean on-line reward of its decisions, rooms entered in each
      world [W] before a reset)).
    """
    cc, bs = setup.config.curiosity, setup.config.pretrain.batch
    env, world = setup.env_fixed, setup.config.world

    def decide(c, k_act):
        lstate, memory, states, speeds = c
        images = states.obs["image"]
        q = learner.q_values(lstate.q, images, speeds)
        a = dqn.epsilon_greedy(k_act, q, cc.epsilon)
        new_states, new_speeds = jax.vmap(lambda s, v, x: take_action(world, env, s, v, x))(
            states, speeds, a
        )
        step = replay.Batch(
            image=images,
            speeds=speeds,
            action=a,
            next_image=new_states.obs["image"],
            next_speeds=new_speeds,
        )
        memory = replay.add(memory, step)
        online = learner.online_reward(lstate, step)
        lstate = learner.observe(lstate, online)
        lstate = learner.remember(lstate, step)
        return (lstate, memory, new_states, new_speeds), jnp.mean(online)

    k_act, k_sample, k_train = jax.random.split(jax.random.fold_in(key, t), 3)
    if cc.decisions_per_update == 1:  # no loop: convolutions in a loop are slower
        carry, online = decide(carry, k_act)
    else:
        keys = jax.random.split(k_act, cc.decisions_per_update)
        carry, online = jax.lax.scan(decide, carry, keys)
        online = jnp.mean(online)
    lstate, memory, states, speeds = carry
    sampled = replay.sample(k_sample, memory, bs)
    if demos is not None and cc.imitation_weight > 0:
        lstate, info = learner.train_step(
            lstate,
            sampled,
            k_train,
            replay.sample(jax.random.fold_in(k_sample, 1), demos, bs),
            demo_weight=cc.imitation_weight,
            demo_margin=cc.imitation_margin,
        )
    else:
        lstate, info = learner.train_step(lstate, sampled, k_train)
    entered = jnp.sum(states.pipeline_state.rooms_entered, axis=-1)
    reset = (t + 1) % cc.reset_every == 0
    states = jax.tree.map(lambda f, s: jnp.where(reset, f, s), fresh, states)
    speeds = jnp.where(reset, 0.0, speeds)
    rs = lstate.reward_std
    lstate = lstate._replace(reward_std=rs._replace(ret=jnp.where(reset, 0.0, rs.ret)))
    lstate = learner.forget(lstate, reset)
    return (lstate, memory, states, speeds), (info, online, entered)


def curious_chunk(
    key: jax.Array, carry, start: int, fresh, length: int, demos=None, *, setup, learner
):
    """Updates `start` … `start + length − 1` (`curious_update`), a jitted call each.

    Returns:
      (carry, series), the series of every update's outputs stacked [length, ...].
    """
    outs = []
    for t in range(start, start + length):
        carry, out = curious_update(
            key, carry, jnp.int32(t), fresh, demos, setup=setup, learner=learner
        )
        outs.append(out)
    return carry, jax.tree.map(lambda *xs: jnp.stack(xs), *outs)


def runs_rooms(per_world: np.ndarray, reset_every: int) -> np.ndarray:
    """Rooms entered in each complete run of the curious phase: the counts at the update before
    each reset, from per-update counts [U, W], as int [runs · W] (run-major)."""
    return np.asarray(per_world)[reset_every - 1 :: reset_every].reshape(-1).astype(int)


def concat(parts):
    """Chunks' series as one, along the first axis, as NumPy arrays."""
    return jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *parts)


def curious(
    key_init: jax.Array,
    key_run: jax.Array,
    setup: Setup,
    learner: Learner,
    start: LearnerState,
    fresh_worlds,
    *,
    demos=None,
    name: str = "",
    progress: bool = False,
):
    """The curious phase of one learner from `start`: (final state, curves, rooms per run).

    The running std (drawn afresh from `key_init`), the update count, the lagging models and
    the episodic memory start afresh; the parameters and optimiser states are `start`'s. The
    updates run in chunks of `curiosity.chunk`, a progress line after each. `demos`, the
    demonstrations' replay, feeds the large-margin loss when `curiosity.imitation_weight` > 0
    (`curious_update`); the curves then hold its `margin_loss` too.
    """
    cc = setup.config.curiosity
    t0 = time.perf_counter()
    carry = (
        start._replace(
            reward_std=learner.init(key_init).reward_std,
            step=jnp.int32(0),
            model_lag=start.model,
            episodic_size=jnp.int32(0),
        ),
        replay.init(cc.memories),
        fresh_worlds,
        jnp.zeros((cc.worlds, 2), jnp.float32),
    )
    parts, t = [], 0
    while t < cc.updates:
        length = min(cc.chunk, cc.updates - t)
        carry, series = curious_chunk(
            key_run, carry, t, fresh_worlds, length, demos, setup=setup, learner=learner
        )
        parts.append(jax.device_get(series))
        t += length
        so_far = runs_rooms(np.concatenate([p[2] for p in parts]), cc.reset_every)
        log(
            progress,
            f"{name}: {t}/{cc.updates} updates ({t * cc.decisions_per_update} decisions), "
            f"{len(so_far)} runs done, {np.mean(so_far) if len(so_far) else 0:.2f} rooms "
            f"entered a run; {time.perf_counter() - t0:.0f} s",
        )
    (info, online, per_world) = concat(parts)
    curves = {
        "ae_loss": info.ae_loss,
        "fm_loss": info.fm_loss,
        "q_loss": info.q_loss,
        "reward": online,
        "dream_reward": info.dream_reward,
        "rooms_entered": per_world.mean(axis=-1),  # mean over the worlds
    }
    if demos is not None and cc.imitation_weight > 0:
        curves["margin_loss"] = info.margin_loss
    return carry[0], curves, runs_rooms(per_world, cc.reset_every)
