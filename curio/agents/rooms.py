"""Seed B's agent: the curious DQN (autoencoder, forward model, Q-network) as one pure step.

`agent.act(state, obs, key) -> (state, command, info)` (the protocol of
`curio.agents.base.Agent`) runs every cycle of 30 ms; every `decision_cycles` cycles (4: the
rooms world's decision of 0.12 s) it is a decision:

    sₜ₊₁ = the 64×64 grey frame, vₜ₊₁ = the wheel speeds the wheels did since the last one
    aₜ   = the executed action: the chosen one when apply(vₜ, aₜ) = vₜ₊₁, else the action
           that gives vₜ₊₁ from vₜ (a hold's stop), else none (the transition is skipped)
    rₜ   = η/2 ‖φ(sₜ₊₁) − θ(φ(sₜ), aₜ)‖²        (`Learner.online_reward`, logged)
    replay ← (sₜ, vₜ, aₜ, sₜ₊₁, vₜ₊₁);  running std of the return ← rₜ
    aₜ₊₁ = ε-greedy over Q(sₜ₊₁, vₜ₊₁, ·);  vₜ₊₂ = apply(vₜ₊₁, aₜ₊₁)   (`models.actions`)

and the command is the Drive Direct [left, right] = the speeds, m/s, held until the next
decision. `agent.learn(state, batch, key)` is the curious phase's update, `Learner.train_step`
on a minibatch `agent.sample(state, key)` of the on-line replay (128 memories), which a robot
runs off the cycle (`curio.robot.trainer`), swapping the networks back with `agent.swap`.

The pre-trained networks come from a `curio rooms` run (`load_pretrained`: its
`checkpoints/` step 0, the curiosity module and the imitation's Q-network, and its
`config.toml`'s `[learner]`).

References:
  Seed B, "Intrinsic Motivation for Reinforcement Learning through Curiosity", section II (the
  model, the reward rₜ) and section III ("It trained on-line using an experience replay memory
  size of 128").
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from curio.models import actions, dqn, replay
from curio.models.learner import Learner, LearnerConfig, LearnerState, TrainInfo, learner_config

__all__ = [
    "ACTION_NAMES",
    "CYCLE_LEARNER_FIELDS",
    "IMAGE_SHAPE",
    "LEARNED_FIELDS",
    "RANGES",
    "Pretrained",
    "RoomsAgent",
    "RoomsAgentConfig",
    "RoomsChange",
    "RoomsInfo",
    "RoomsState",
    "load_pretrained",
    "rooms_config",
    "run_fov",
]

IMAGE_SHAPE = (64, 64, 1)  # seed B's input: 64×64 grey
ACTION_NAMES = actions.ACTION_NAMES  # the four actions, for a shell that logs them


@dataclasses.dataclass(frozen=True)
class RoomsAgentConfig:
    """Seed B's curious agent on a body; the names of `[curiosity]` in `curious_rooms.toml`
    where the number is the same one.

    Attributes:
      epsilon: ε of the behaviour while learning ([curiosity] epsilon, 0.1).
      memories: the on-line replay's size (paper: 128; [curiosity] memories).
      batch: transitions in each update's minibatch ([pretrain] batch, 32; the paper's
        minibatches are of 32).
      decisions_per_update: decisions between two updates of the networks ([curiosity], 20:
        the experiment's epoch); the robot's learner thread runs an update when this many
        new decisions have been made since the last, or later if it is still busy.
      q_learning_rate: Adam's Q step while curious ([curiosity], 3e-4; it replaces
        `learner.q_learning_rate`, as in the experiment).
      decision_cycles: cycles of the body's clock per decision (4 × 30 ms = 0.12 s, the rooms
        world's `action_repeat`: a pre-trained network's transitions are that long); the
        wheels keep their speeds in between.
      min_memories: the replay holds at least this many transitions before the first update
        (curio's: a minibatch from one or two transitions repeats them 32 times).
    """

    epsilon: float = 0.1
    memories: int = 128
    batch: int = 32
    decisions_per_update: int = 20
    q_learning_rate: float = 3e-4
    decision_cycles: int = 4
    min_memories: int = 32


# allowed ranges of every number of `RoomsAgentConfig`: (low, high); None for no bound
RANGES: dict[str, tuple] = {
    "epsilon": (0.0, 1.0),
    "memories": (1, 10**6),
    "batch": (1, 4096),
    "decisions_per_update": (1, 10_000),
    "q_learning_rate": (0.0, 1.0),
    "decision_cycles": (1, 1000),
    "min_memories": (1, 10**6),
}


def rooms_config(
    text: str | dict[str, Any], path: str | pathlib.Path = "<config>"
) -> tuple[RoomsAgentConfig, LearnerConfig]:
    """The `[agent]` and `[learner]` tables of a TOML text (`configs/robot_rooms.toml`, or a
    robot log's `config_text`), or of its tables already read, checked against `RANGES` and
    `curio.models.learner.RANGES`; the file's other tables are not read.

    Raises:
      ValueError: naming `path`, the key and what is allowed.
    """
    from curio.config import check_table, parse_toml

    data = parse_toml(text, path) if isinstance(text, str) else text
    agent = RoomsAgentConfig(
        **check_table(path, "agent", RoomsAgentConfig, data.get("agent", {}), RANGES)
    )
    if agent.min_memories > agent.memories:
        raise ValueError(
            f"{path}: agent.min_memories = {agent.min_memories} must be at most agent.memories "
            f"= {agent.memories}"
        )
    return agent, learner_config(data.get("learner", {}), path)


class Pretrained(NamedTuple):
    """What `load_pretrained` finds in a `curio rooms` run directory.

    Attributes:
      learner: the LearnerConfig the networks fit (the run's `[learner]`, with its world's
        speed step and limit).
      nets: {"model": nnx.State, "q": nnx.State}: the curiosity module after pre-training and
        the Q-network after imitation, for `RoomsAgent(..., pretrained=nets)`.
      fov: the camera's horizontal field of view (rad) the networks were trained with (`[world]
        fov`), or None where the run left it at the world's default. The fake Create's rooms
        camera takes it, so the networks see the view they learned from; on a real Create it is
        the webcam's own, and should match.
    """

    learner: LearnerConfig
    nets: dict[str, Any]
    fov: float | None


def load_pretrained(run: str | pathlib.Path) -> Pretrained:
    """The pre-trained networks of a `curio rooms` run directory, the learner they fit and the
    field of view they saw, from one read of `RUN/config.toml` and `RUN/checkpoints` step 0.

    Raises:
      ValueError: no such run, no step 0, a config that cannot be read or whose `[world] fov`
        is not a number in (0, π), or networks that do not fit its `[learner]`.
    """
    from curio.agents.checkpoint import Checkpointer
    from curio.config import read_toml

    run = pathlib.Path(run)
    config_file, ckpt_dir = run / "config.toml", run / "checkpoints"
    if not config_file.is_file() or not (ckpt_dir / "0").is_dir():
        raise ValueError(
            f"--run {run}: not a `curio rooms` run directory (it needs config.toml and "
            "checkpoints/0, the pre-trained networks)"
        )
    data = read_toml(config_file)
    world = data.get("world", {})
    fov = _fov(world, config_file)
    speeds = {k: float(world[k]) for k in ("speed_step", "max_speed") if k in world}
    config = learner_config(data.get("learner", {}), config_file, **speeds)
    # only the shapes: drawing the networks would compile every initialiser
    like = jax.eval_shape(Learner(config).init, jax.random.key(0))
    with Checkpointer(ckpt_dir, max_to_keep=None) as ckpt:
        nets = ckpt.restore(0, like={"model": like.model, "q": like.q})
    return Pretrained(config, nets, fov)


def run_fov(run: str | pathlib.Path) -> float | None:
    """`load_pretrained(run).fov` without the networks: the field of view (rad) of a `curio
    rooms` run's `[world]`, or None where it is the world's default.

    Raises:
      ValueError: the run's config cannot be read, or its fov is not a number in (0, π).
    """
    from curio.config import read_toml

    config_file = pathlib.Path(run) / "config.toml"
    return _fov(read_toml(config_file).get("world", {}), config_file)


def _fov(world: dict[str, Any], config_file: pathlib.Path) -> float | None:
    """`[world] fov` of a run's config, checked."""
    import math

    fov = world.get("fov")
    if fov is None:
        return None
    if isinstance(fov, bool) or not isinstance(fov, (int, float)) or not 0 < fov < math.pi:
        raise ValueError(f"{config_file}: [world] fov must be a number in (0, π) rad, got {fov!r}")
    return float(fov)


class RoomsState(NamedTuple):
    """The agent between two cycles.

    Attributes:
      learner: LearnerState (networks, optimiser states, the return's running std).
      replay: ReplayState, the on-line replay of `memories` transitions.
      speeds: the wheel speeds sent now, the last decision's result, m/s, float32 [2].
      before: the speeds before the last decision's action, vₜ, float32 [2].
      image: the frame at the last decision, sₜ, uint8 [64, 64, 1].
      action: the last decision's chosen action aₜ, int32 [] (−1: none yet).
      since: cycles since the last decision, int32 [].
      decisions: decisions so far, int32 [].
      lost: the shell did not know what the wheels did since the last decision (a serial port
        that was down), bool []: that transition is skipped.
    """

    learner: LearnerState
    replay: replay.ReplayState
    speeds: jax.Array
    before: jax.Array
    image: jax.Array
    action: jax.Array
    since: jax.Array
    decisions: jax.Array
    lost: jax.Array


# Who writes which of the learner's fields, derived so that a field added to LearnerState lands
# in exactly one place: a cycle writes these (its RoomsChange carries them and `advance` puts
# them in); the learner thread's update owns the rest, which `swap` copies from it, and which
# `acting` may leave out where a cycle does not read them
CYCLE_LEARNER_FIELDS = ("reward_std", "episodic", "episodic_size")
LEARNED_FIELDS = tuple(f for f in LearnerState._fields if f not in CYCLE_LEARNER_FIELDS)
_NOT_READ = ("target_q", "model_opt", "q_opt")  # of LEARNED_FIELDS: what `acting` leaves out


# What one cycle changes of a RoomsState (`RoomsAgent.cycle`): each of its fields but `learner`,
# and the learner's CYCLE_LEARNER_FIELDS; derived, so that a field added to RoomsState or to
# CYCLE_LEARNER_FIELDS is one a cycle returns without a second list to keep in step
RoomsChange = NamedTuple(
    "RoomsChange",
    [(f, RoomsState.__annotations__[f]) for f in RoomsState._fields if f != "learner"]
    + [(f, Any) for f in CYCLE_LEARNER_FIELDS],
)
RoomsChange.__doc__ = """What one cycle changes of a RoomsState (`RoomsAgent.cycle`): its fields
of the same names (every one but `learner`), and the learner's CYCLE_LEARNER_FIELDS
(`reward_std`, `episodic`, `episodic_size`)."""


class RoomsInfo(NamedTuple):
    """What one cycle reports (the robot logs each field).

    Attributes:
      decision: this cycle was a decision, bool [].
      action: the action chosen at it, int32 [] (−1 on other cycles).
      speeds: the speeds before it, vₜ₊₁, float32 [2].
      held: the transition that ended at it was not carried out as chosen (a hold, or a port
        that was down), bool [].
      learned_action: the executed action of that transition, int32 [] (−1: skipped, or not a
        decision).
      reward: its intrinsic reward rₜ, raw (before the running std), [] (NaN where none).
      q: Q(sₜ₊₁, vₜ₊₁, ·) at the decision, [4] (NaN on other cycles).
      decisions: decisions so far, int32 [].
      memories: transitions in the replay, int32 [].
    """

    decision: jax.Array
    action: jax.Array
    speeds: jax.Array
    held: jax.Array
    learned_action: jax.Array
    reward: jax.Array
    q: jax.Array
    decisions: jax.Array
    memories: jax.Array


def _frame(image) -> jax.Array:
    image = jnp.asarray(image)
    if image.ndim == 2:
        image = image[..., None]
    if tuple(image.shape) != IMAGE_SHAPE:
        raise ValueError(
            f"the rooms agent reads 64×64 grey frames, [64, 64, 1] (or [64, 64]), got "
            f"{list(image.shape)}: give the camera size 64×64 and one channel"
        )
    return image.astype(jnp.uint8)


class RoomsAgent:
    """Seed B's curious agent: ε-greedy on the Q-network, learning from its on-line replay.

    Example:
      >>> import jax, jax.numpy as jnp
      >>> agent = RoomsAgent(RoomsAgentConfig(), LearnerConfig(code_size=8))
      >>> obs = {"image": jnp.zeros((64, 64, 1), jnp.uint8)}
      >>> s = agent.init(jax.random.key(0), obs)
      >>> s, command, info = jax.jit(agent.act)(s, obs, jax.random.key(1))
      >>> command.shape, info.q.shape
      ((2,), (4,))

    Args:
      config: RoomsAgentConfig.
      learner: the networks' LearnerConfig (a `curio rooms` run's, with `pretrained`; None:
        the defaults);
        its `q_learning_rate` is replaced by `config.q_learning_rate`.
      pretrained: {"model", "q"} networks to start from (`load_pretrained`), or None for
        fresh ones drawn by `init`.
    """

    def __init__(
        self,
        config: RoomsAgentConfig = RoomsAgentConfig(),
        learner: LearnerConfig | None = None,
        *,
        pretrained: dict[str, Any] | None = None,
    ):
        self.config = config
        learner = LearnerConfig() if learner is None else learner
        self.learner_config = dataclasses.replace(learner, q_learning_rate=config.q_learning_rate)
        self.learner = Learner(self.learner_config, streams=1)
        self.pretrained = pretrained

    # --- state ------------------------------------------------------------------------------

    def init(self, key, obs) -> RoomsState:
        """The agent at rest before its first decision, having seen `obs`; `key` draws the
        networks (unless pre-trained ones were given) and nothing else."""
        frame = _frame(obs["image"])
        if jnp.issubdtype(jnp.asarray(key).dtype, jax.dtypes.prng_key):
            # Note: the networks are drawn from the raw key data: with a typed key the
            # initialisers compile about ten times slower (measured: 62 s against 5 s)
            key = jax.random.key_data(key)
        lstate = self.learner.init(key)
        if self.pretrained is not None:
            model, q = self.pretrained["model"], self.pretrained["q"]
            # Adam's moments start afresh: a `curio rooms` checkpoint holds only the networks
            lstate = lstate._replace(
                model=model,
                q=q,
                target_q=q,
                model_lag=model,
                model_opt=self.learner.model_tx.init(model),
                q_opt=self.learner.q_tx.init(q),
            )
        zero = jnp.zeros(2, jnp.float32)
        return RoomsState(
            learner=lstate,
            replay=replay.init(self.config.memories, IMAGE_SHAPE),
            speeds=zero,
            before=zero,
            image=frame,
            action=jnp.int32(-1),
            # the first cycle is a decision
            since=jnp.int32(self.config.decision_cycles - 1),
            decisions=jnp.int32(0),
            lost=jnp.bool_(False),
        )

    def executed_action(self, before, action, after) -> jax.Array:
        """The action the wheels carried out from speeds `before` to `after`, int32 [].

        The chosen `action` where apply(before, action) = after (to 1 mm/s), else the first
        of the four that gives `after`, else −1 (none does; or `action` is −1). Two actions
        can give the same speeds at a wheel's limit; the chosen one is then the one learned.
        """
        lc = self.learner_config
        cands = actions.apply_action(
            jnp.broadcast_to(before, (4, 2)),
            jnp.arange(4, dtype=jnp.int32),
            step=lc.speed_step,
            max_speed=lc.max_speed,
        )
        match = jnp.all(jnp.abs(cands - after[None]) <= 0.0005 + 1e-6, axis=1)
        chosen = match[jnp.maximum(action, 0)]
        out = jnp.where(chosen, action, jnp.where(jnp.any(match), jnp.argmax(match), -1))
        return jnp.where(action >= 0, out, -1).astype(jnp.int32)

    def not_taken(self, state: RoomsState, command) -> RoomsState:
        """The state after a cycle whose command the wheels did not carry out: they did
        `command` instead (a hold's Drive Direct (0, 0)), or NaN where the shell does not know.

            vₜ₊₁ = `command` on the action grid, the wheels' speeds from now on
            (unknown: the speeds stay, and the transition is skipped)

        The next decision learns from the action that gave vₜ₊₁ (`executed_action`), or skips
        the transition where none of the four does, as seed A's agent skips an action
        outside its five (`curio.agents.surprise.SurpriseAgent.not_taken`).
        """
        lc = self.learner_config
        command = jnp.asarray(command, jnp.float32).reshape(2)
        known = jnp.all(jnp.isfinite(command))
        limit = jnp.floor(lc.max_speed / lc.speed_step + 1e-6)
        snapped = jnp.clip(jnp.round(command / lc.speed_step), -limit, limit) * lc.speed_step
        return state._replace(
            speeds=jnp.where(known, snapped, state.speeds).astype(jnp.float32),
            lost=state.lost | ~known,
        )

    # --- the cycle --------------------------------------------------------------------------

    def act(self, state: RoomsState, obs, key) -> tuple[RoomsState, jax.Array, RoomsInfo]:
        """One cycle: at a decision, learn the transition into the replay and choose.

        `advance(state, cycle(state, obs, key)[0])`: a shell that runs it every 30 ms jits
        `cycle` alone and calls `advance` outside (`curio.robot.loop.make_step(advance=...)`).

        Args:
          state: RoomsState.
          obs: the observation dict; `image` the 64×64 grey frame, uint8 [64, 64, 1].
          key: PRNG key for ε-greedy.

        Returns:
          (new state, Drive Direct [left, right] m/s, RoomsInfo).
        """
        change, command, info = self.cycle(state, obs, key)
        return self.advance(state, change), command, info

    def advance(self, state: RoomsState, change: RoomsChange) -> RoomsState:
        """`state` after a cycle that changed `change` (`cycle`'s first result); pure Python,
        no computation."""
        c = change._asdict()
        learner = state.learner._replace(**{f: c.pop(f) for f in CYCLE_LEARNER_FIELDS})
        return state._replace(learner=learner, **c)

    def acting(self, state: RoomsState) -> RoomsState:
        """The part of `state` a cycle reads: the learner's target network and optimiser
        states (86 of the shipped config's 167 arrays, 2.1 of its 4.6 MB) set to None.

        A jitted call pays for every array it is handed, read or not: a shell hands
        `cycle` this (`curio.robot.loop.make_step(view=agent.acting)`) and keeps the whole
        state for `advance`. `cycle(acting(s), obs, key)` equals `cycle(s, obs, key)`.
        """
        return state._replace(learner=state.learner._replace(**dict.fromkeys(_NOT_READ)))

    def cycle(self, state: RoomsState, obs, key) -> tuple[RoomsChange, jax.Array, RoomsInfo]:
        """`act` returning only what a cycle changes (RoomsChange), not the whole state.

        Note: the networks and the optimiser states (some 150 arrays, 3.5 MB with the shipped
        config) are only read by a cycle; a jitted `act` copies them into its result all the
        same (a jitted call's output never shares an input's buffer unless it was donated, and
        the learner thread reads the acting state, so nothing is donated). Measured on the
        2-core machine under load: 12 ms a call for that copy alone, against 1.6 ms to read
        the whole state. A jitted `cycle` returns the small arrays and `advance` puts them in.
        """
        c, lc = self.config, self.learner_config
        frame = _frame(obs["image"])
        decide = state.since + 1 >= c.decision_cycles
        executed = self.executed_action(state.before, state.action, state.speeds)
        valid = decide & (executed >= 0) & ~state.lost
        step = replay.Batch(
            image=state.image[None],
            speeds=state.before[None],
            action=jnp.maximum(executed, 0)[None],
            next_image=frame[None],
            next_speeds=state.speeds[None],
        )
        ls = state.learner

        # the networks run at decisions only
        def networks(_):
            reward = self.learner.online_reward(ls, step)
            seen = self.learner.remember(self.learner.observe(ls, reward), step)
            q = self.learner.q_values(ls.q, frame[None], state.speeds[None])[0]
            return reward[0], q, seen.reward_std, seen.episodic, seen.episodic_size

        def idle(_):
            nan = jnp.float32(jnp.nan)
            return nan, jnp.full((4,), nan), ls.reward_std, ls.episodic, ls.episodic_size

        reward, q, reward_std, episodic, episodic_size = jax.lax.cond(decide, networks, idle, None)
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(valid, a, b), new, old)  # noqa: E731
        # `replay.add` of this one transition where it is valid (else the ring is unchanged)
        memory = jax.lax.cond(valid, lambda m: replay.add(m, step), lambda m: m, state.replay)
        chosen = dqn.epsilon_greedy(key, q[None], c.epsilon)[0]
        a = jnp.where(decide, chosen, -1).astype(jnp.int32)
        speeds = jnp.where(
            decide,
            actions.apply_action(
                state.speeds, jnp.maximum(a, 0), step=lc.speed_step, max_speed=lc.max_speed
            ),
            state.speeds,
        ).astype(jnp.float32)
        change = RoomsChange(
            replay=memory,
            speeds=speeds,
            before=jnp.where(decide, state.speeds, state.before),
            image=jnp.where(decide, frame, state.image),
            action=jnp.where(decide, a, state.action),
            since=jnp.where(decide, 0, state.since + 1).astype(jnp.int32),
            decisions=(state.decisions + decide).astype(jnp.int32),
            lost=state.lost & ~decide,
            reward_std=keep(reward_std, ls.reward_std),
            episodic=keep(episodic, ls.episodic),
            episodic_size=keep(episodic_size, ls.episodic_size),
        )
        info = RoomsInfo(
            decision=decide,
            action=a,
            speeds=state.speeds,
            held=decide & (state.action >= 0) & ((executed != state.action) | state.lost),
            learned_action=jnp.where(valid, executed, -1).astype(jnp.int32),
            reward=jnp.where(valid, reward, jnp.nan).astype(jnp.float32),
            q=q,
            decisions=change.decisions,
            memories=memory.size,
        )
        return change, speeds, info

    # --- learning, off the cycle ------------------------------------------------------------

    def ready(self, state: RoomsState, updates: int) -> bool:
        """Whether update number `updates` + 1 is due: `decisions_per_update` more decisions
        than the updates so far account for, and `min_memories` in the replay (host-side)."""
        c = self.config
        return int(state.replay.size) >= c.min_memories and int(state.decisions) >= (
            (updates + 1) * c.decisions_per_update
        )

    def sample(self, state: RoomsState, key) -> replay.Batch:
        """A minibatch of `batch` transitions drawn uniformly from the on-line replay."""
        return replay.sample(key, state.replay, self.config.batch)

    def learn(self, state: RoomsState, batch: replay.Batch, key) -> tuple[RoomsState, TrainInfo]:
        """The curious phase's update on `batch` (`Learner.train_step`: autoencoder, forward
        model and Q-network one Adam step each; rewards recomputed with the current models
        and divided by the return's running std; the target network refreshed every
        `target_period` updates)."""
        lstate, info = self.learner.train_step(state.learner, batch, key)
        return state._replace(learner=lstate), info

    def for_learner(self, state: RoomsState) -> RoomsState:
        """What a learner that keeps its own networks needs of the acting `state`: `state`
        with the learner's LEARNED_FIELDS None (its replay, speeds, decisions and the
        return's running std stay); `swap(for_learner(s), learned)` is the state to learn on."""
        return state._replace(learner=state.learner._replace(**dict.fromkeys(LEARNED_FIELDS)))

    def learned(self, state: RoomsState) -> RoomsState:
        """Of `state`, only what an update changes and `swap` reads (the learner's
        LEARNED_FIELDS), the rest None: what a learner process sends back."""
        keep = {f: getattr(state.learner, f) for f in LEARNED_FIELDS}
        nothing = dict.fromkeys(LearnerState._fields)
        return RoomsState(*[None] * len(RoomsState._fields))._replace(
            learner=LearnerState(**{**nothing, **keep})
        )

    def swap(self, state: RoomsState, learned: RoomsState) -> RoomsState:
        """`state` (the acting one) with `learned`'s networks and optimiser states; its own
        replay, speeds and the return's running std (which acting keeps) stay."""
        new = learned.learner
        return state._replace(
            learner=state.learner._replace(**{f: getattr(new, f) for f in LEARNED_FIELDS})
        )
