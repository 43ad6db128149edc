"""Seed A's agent: two GVFs, their surprise, and the behaviour it steers, as one pure step.

`agent.act(agent_state, obs, key) -> (agent_state, command, info)` (the protocol of
`curio.agents.base.Agent`) builds the features from a Create observation (the simulated worlds'
or the robot shell's), updates the horde on the transition that ends with this observation, and
picks the next action with the non-reactive or the curious behaviour; the command is a Drive
Direct [left, right] in m/s.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import NamedTuple

import jax
import jax.numpy as jnp

from curio.core import behavior, horde, tiles

__all__ = ["RANGES", "AgentConfig", "AgentInfo", "AgentState", "SurpriseAgent", "agent_config"]

ROTATION, FORWARD = 0, 1  # the two GVFs, and their target policies, in this order
SIGNALS = ("current", "one", "bump")


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """Every number of seed A's agent (White, Modayil & Sutton 2014, "Experiment").

    Attributes:
      alpha, beta, lam: GTD(λ) step sizes per unit of active-feature norm, and λ.
      rotation_gamma: γ of the rotation GVF (0.8).
      forward_gamma: γ of the forward GVF while not bumped (0.95; 0 on a bump).
      surprise_decay: κ of the surprise averages (0.01).
      surprise_eps: ε of Z = δ̄/√(var + ε).
      progress_decay: β₀ of the RUPEE average (curio's choice).
      on_policy_surprise: count only steps with ρ > 0 in a GVF's surprise (curio's choice; the
        paper does not say how ρ = 0 steps enter Eq. 1).
      unsigned_surprise: use |Z| (the OI reports the current negative, so a heavier draw is a
        negative error; the paper's Figure 2 shows surprise as a positive spike).
      draw_cumulant: the rotation GVF's cumulant is the draw, −current (positive mA), rather
        than the OI's signed current; it matters only to signed Z, where a heavier draw is
        then a positive error (the paper names the cumulant "battery_current", sign unsaid).
      pick_others: Equation 2's "pick j randomly" over the other policies only (j ≠ i), rather
        than over all of them (the paper does not say which).
      tau, k: the switching threshold and decision interval of the curious behaviour.
      current_scale: battery current, mA, that maps to 1 when normalised (curio's choice).
      current_trace_decay: decay of the trace of the normalised current (curio's choice).
      trace_tiles: tiles of the trace's single tiling (16: width 1/16).
      pixels, pixel_tiles, pixel_tile_width: the forward GVF's pixel tiler (100, 16, 16).
      drive_speed: wheel speed of forward and reverse, m/s (curio's choice).
      turn_speed: wheel speed of the rotations, m/s, opposite on the two wheels (curio's choice).
      timed_nonreactive: draw each forward run's and rotation's length when it starts
        (`behavior.timed_nonreactive_step`, mean forward run 1/p_rotate steps), so every ρ is 0
        or 1; otherwise `behavior.nonreactive_step`, whose rotation starts have ρ = 1/p_rotate.
      p_rotate, mean_rotate_steps, turn_steps: the non-reactive behaviour's choices.
      epsilon: ε of the curious behaviour's ε-soft option, and of the non-reactive one's when
        it is not timed (the timed one has none); 0 is the paper's.
      curious_turns_away: while the curious behaviour follows the forward policy, a bump hands
        the wheels to the non-reactive behaviour's turn-away (away from the wall, turn_steps + 1
        steps, μ as that behaviour gives it, so ρ of the forward GVF is 0 there) before forward
        driving resumes in the same k-block. The paper does not say what its curious robot did
        at a wall; it says it "will drive forward, only occasionally executing rotations in free
        space". False (the paper-literal reading) pushes at the wall for the rest of the block.
    """

    alpha: float = 0.05
    beta: float = 0.0005
    lam: float = 0.9
    rotation_gamma: float = 0.8
    forward_gamma: float = 0.95
    surprise_decay: float = 0.01
    surprise_eps: float = 1e-8
    progress_decay: float = 0.001
    on_policy_surprise: bool = True
    unsigned_surprise: bool = True
    draw_cumulant: bool = False
    pick_others: bool = False
    tau: float = 0.2
    k: int = 120
    current_scale: float = 1500.0
    current_trace_decay: float = 0.9
    trace_tiles: int = 16
    pixels: int = 100
    pixel_tiles: int = 16
    pixel_tile_width: int = 16
    drive_speed: float = 0.2
    turn_speed: float = 0.2
    timed_nonreactive: bool = True
    p_rotate: float = 0.01
    mean_rotate_steps: float = 60.0
    turn_steps: int = 40
    epsilon: float = 0.0
    curious_turns_away: bool = False


# allowed ranges of every number of `AgentConfig`: (low, high, closed high); None for no bound.
# Every file that carries an [agent] table (configs/surprise_pen.toml, configs/robot_create.toml)
# is checked against these.
RANGES: dict[str, tuple] = {
    "alpha": (0.0, None),
    "beta": (0.0, None),
    "lam": (0.0, 1.0),
    "rotation_gamma": (0.0, 1.0),
    "forward_gamma": (0.0, 1.0),
    "surprise_decay": (1e-6, 1.0),
    "surprise_eps": (0.0, None),
    "progress_decay": (1e-6, 1.0),
    "tau": (None, None),
    "k": (1, None),
    "current_scale": (1.0, None),
    "current_trace_decay": (0.0, 1.0),
    "trace_tiles": (1, None),
    "pixels": (1, 120 * 160),
    "pixel_tiles": (1, 256),
    "pixel_tile_width": (1, 256),
    "drive_speed": (0.0, 0.5),
    "turn_speed": (0.0, 0.5),
    "p_rotate": (1e-6, 1.0),
    "mean_rotate_steps": (1.0, None),
    "turn_steps": (1, None),
    "epsilon": (0.0, 1.0),
}


def agent_config(text: str, path: str | pathlib.Path = "<config>") -> AgentConfig:
    """The `[agent]` table of a TOML text (a config file's, or a robot log's `config_text`),
    checked against `RANGES`; the file's other tables are not read.

    Raises:
      ValueError: naming `path`, the key and what is allowed.
    """
    from curio.config import check_table, parse_toml

    data = parse_toml(text, path)
    return AgentConfig(**check_table(path, "agent", AgentConfig, data.get("agent", {}), RANGES))


class AgentState(NamedTuple):
    """The agent between two steps: its learners, the last step's features and action.

    Attributes:
      horde: HordeState of the two GVFs.
      pixels: the forward GVF's PixelTiler (its pixels and channels, drawn once by `init`).
      x: the last observation's active feature indices, by feature group.
      signals: the last observation's signals (current mA, 1, bump), [3].
      trace: the decaying trace of the normalised current, [].
      action: the last action, int32 []; mu: its μ(a|x), [].
      curious: CuriousState; nonreactive: NonReactiveState.
      curious_mode: whether the curious behaviour acts (else the non-reactive one), bool [].
    """

    horde: horde.HordeState
    pixels: tiles.PixelTiler
    x: dict
    signals: jax.Array
    trace: jax.Array
    action: jax.Array
    mu: jax.Array
    curious: behavior.CuriousState
    nonreactive: behavior.NonReactiveState
    curious_mode: jax.Array


class AgentInfo(NamedTuple):
    """What one step reports (GVF axis: rotation, forward).

    Attributes:
      delta, z, rupee: per GVF, [2].
      prediction: each GVF's prediction of this observation after the update, [2] (the
        rotation GVF's in the cumulant's sign: mA of draw with `draw_cumulant`).
      policy: the target policy the curious behaviour follows (0 rotate, 1 forward), −1 under
        the non-reactive behaviour, int32 [].
      action: the action taken, int32 []; mu: its μ, [].
      x: this observation's active feature indices, by feature group (`trace` [1],
        `pixels` [100]); signals: its signals (current mA, 1, bump), [3].
      learned_action, learned_mu: the action Aₜ₋₁ and the μ of the transition this step
        learned from (the previous cycle's `action` and `mu`, or what `not_taken` made of them
        when the wheels did something else: the executed action), int32 [] and [] (NaN: that
        transition was skipped). With `x` and `signals` they are all a log needs to rerun the
        learners exactly as they learned (`curio replay`).
    """

    delta: jax.Array
    z: jax.Array
    rupee: jax.Array
    prediction: jax.Array
    policy: jax.Array
    action: jax.Array
    mu: jax.Array
    x: dict
    signals: jax.Array
    learned_action: jax.Array
    learned_mu: jax.Array


class SurpriseAgent:
    """Seed A's two GVFs learned with GTD(λ), surprise, and the curious or non-reactive behaviour.

    The pixel tiler's 100 pixels and channels are drawn once per run, by `init`, and kept in
    the agent state, so runs vmapped over keys each draw their own.

    Example:
      >>> import jax
      >>> from curio import envs
      >>> env, agent = envs.Pen(), SurpriseAgent(AgentConfig())
      >>> s = env.reset(jax.random.key(0))
      >>> a = agent.init(jax.random.key(1), s.obs)
      >>> a, command, info = jax.jit(agent.act)(a, s.obs, jax.random.key(2))
      >>> command.shape, info.z.shape
      ((2,), (2,))

    Args:
      config: AgentConfig.
    """

    def __init__(self, config: AgentConfig):
        self.config = c = config
        self.trace_tiler = tiles.UniformTiler(0.0, 1.0, c.trace_tiles)
        # the sizes of the pixel tiler; its pixels are drawn by `init`
        self._pixel_shape = (c.pixels * c.pixel_tiles, c.pixels)
        common = dict(alpha=c.alpha, beta=c.beta, lam=c.lam)
        spec = horde.HordeSpec(
            signals=SIGNALS,
            policies=("rotate", "forward"),
            features={
                "trace": (self.trace_tiler.num_features, self.trace_tiler.num_active),
                "pixels": self._pixel_shape,
            },
            questions=(
                horde.Question(
                    "rotation",
                    cumulant="current",
                    policy="rotate",
                    features="trace",
                    gamma=c.rotation_gamma,
                    **common,
                ),
                horde.Question(
                    "forward",
                    cumulant="one",
                    policy="forward",
                    features="pixels",
                    gamma=c.forward_gamma,
                    terminal="bump",
                    **common,
                ),
            ),
            surprise_decay=c.surprise_decay,
            surprise_eps=c.surprise_eps,
            progress_decay=c.progress_decay,
            surprise_on_policy=c.on_policy_surprise,
            unsigned_surprise=c.unsigned_surprise,
        )
        self.horde = horde.Horde(spec)
        # π(·|x) of the two target policies: always rotate counter-clockwise, always forward
        self.pi = jnp.stack(
            [behavior.one_hot(behavior.ROTATE_CCW), behavior.one_hot(behavior.FORWARD)]
        )
        # the draw cumulant, exactly: GTD(λ) is linear in the cumulant and starts from w = h = 0,
        # so learning on −current gives −w, −h and −δ at every step, and Z changes sign with δ
        # (its variance does not). The horde learns on the OI's current; the agent flips the
        # rotation GVF's δ, prediction and Z.
        self.sign = jnp.array([-1.0 if c.draw_cumulant else 1.0, 1.0], jnp.float32)
        d, t = c.drive_speed, c.turn_speed
        # Drive Direct [left, right] of forward, reverse, stop, rotate cw, rotate ccw
        self.wheels = jnp.array([[d, d], [-d, -d], [0.0, 0.0], [t, -t], [-t, t]], jnp.float32)

    def _features(self, pixel_tiler, trace, obs):
        c = self.config
        current = jnp.asarray(obs["current"], jnp.float32)
        level = tiles.normalize(-current, low=0.0, high=c.current_scale)
        trace = tiles.decaying_trace(trace, level, decay=c.current_trace_decay)
        x = {"trace": self.trace_tiler(trace), "pixels": pixel_tiler(obs["image"])}
        bump = jnp.any(jnp.asarray(obs["bump"])).astype(jnp.float32)
        return trace, x, jnp.stack([current, jnp.float32(1.0), bump])

    def init(self, key, obs, *, curious: bool = False) -> AgentState:
        """The agent before its first action, having seen `obs`; `key` draws its pixels."""
        c = self.config
        image_shape = jnp.shape(obs["image"])
        pixel_tiler = tiles.PixelTiler.create(
            key,
            height=image_shape[0],
            width=image_shape[1],
            num_channels=image_shape[2] if len(image_shape) == 3 else 1,
            num_pixels=c.pixels,
            num_tiles=c.pixel_tiles,
            tile_width=c.pixel_tile_width,
        )
        trace, x, signals = self._features(
            pixel_tiler,
            tiles.normalize(
                -jnp.asarray(obs["current"], jnp.float32), low=0.0, high=self.config.current_scale
            ),
            obs,
        )
        return AgentState(
            horde=self.horde.init(),
            pixels=pixel_tiler,
            x=x,
            signals=signals,
            trace=trace,
            action=jnp.int32(behavior.STOP),
            mu=jnp.float32(1.0),
            curious=behavior.curious_init(FORWARD),
            nonreactive=behavior.nonreactive_init(),
            curious_mode=jnp.asarray(curious),
        )

    def not_taken(self, state: AgentState, command) -> AgentState:
        """The state after a step whose chosen action the wheels did not carry out: they did
        `command` instead (a robot's watchdog or driver held them, and every hold sends Drive
        Direct (0, 0)), so the next step learns from the executed action, not the chosen one.

            Aₜ = the action whose wheel speeds are `command` (to Drive Direct's 1 mm/s),
                 stop where it is one of several
            μₜ = 1

        Args:
          state: AgentState after the step that chose the action.
          command: [left, right] m/s the wheels were given instead, [2]; NaN where the shell
            does not know what they did (a serial port that is down: the Create goes on with
            whatever reached it last).

        Returns:
          The state with `action` the executed action and `mu` 1, or `mu` NaN where the
          executed action is not one of the agent's five. Shapes and dtypes stay, so a jitted
          call compiles once.

        Note:
          Why μ = 1. The importance ratio ρ = π(Aₜ|xₜ)/μ(Aₜ|xₜ) must use the probability
          with which the action that produced xₜ₊₁ was drawn. A hold is not a draw of the
          behaviour: the shell decides it from the sensor frames, the camera, the clock and
          signals (never from the action drawn this cycle), and given the hold the wheels stop
          with certainty. So on a held cycle the behaviour that acted is the shell's
          deterministic stop, μ(stop|xₜ, held) = 1, and ρ = π(stop|xₜ); conditioned on the
          hold (which the log records), E[ρ·g(Aₜ)] is Σₐ π(a|xₜ) g(a) over the actions
          that hold could take, as on every other cycle. The behaviour's own μ(stop|xₜ) would
          be wrong twice: it is not the probability of what happened (0 under the timed
          non-reactive behaviour, whose ρ would then be 0/0), and the chosen action's μ pairs
          a probability with an action that never ran. Seed A's target policies never stop
          (π(stop) = 0 for rotate and forward), so a held cycle is learned with ρ = 0: w does
          not move, every trace is cut, and h takes its −β(xₜᵀh)xₜ step, as GTD(λ) does on any
          off-policy action; with `on_policy_surprise` the surprise statistics do not count it.
          A GVF whose policy stops (`curio replay`'s wide hordes) learns that cycle with ρ = 1.

          An executed action outside the five (no row of the wheel table within 1 mm/s, or
          NaN) has π = 0 under every target policy, so its ρ is 0 too; but the horde takes an
          action as an index into π, which has no column for it, so the agent marks the step
          skipped (μ NaN) instead: w and the cut traces are exactly ρ = 0's, and h misses that
          one step's −β(xₜᵀh)xₜ. A hold always sends (0, 0), the stop, so seed A's holds are
          never outside; only an unknown command (a port that is down) is.

          A hold that begins after a cycle's command went out leaves that cycle as chosen: the
          wheels did run its command, until the stop.
        """
        command = jnp.asarray(command, jnp.float32).reshape(2)
        # Drive Direct sends whole mm/s: 0.5 mm/s is the furthest a sent speed is from its own
        match = jnp.all(jnp.abs(self.wheels - command[None, :]) <= 0.0005 + 1e-6, axis=1)
        known = jnp.any(match)
        action = jnp.where(match[behavior.STOP], behavior.STOP, jnp.argmax(match))
        return state._replace(
            action=jnp.where(known, action, state.action).astype(state.action.dtype),
            mu=jnp.where(known, jnp.ones_like(state.mu), jnp.full_like(state.mu, jnp.nan)),
        )

    def act(self, state: AgentState, obs, key) -> tuple[AgentState, jax.Array, AgentInfo]:
        """Learn from the transition ending in `obs`, then choose the next command.

        Args:
          state: AgentState.
          obs: the Create observation dict (`image`, `bump`, `current`, ...).
          key: PRNG key for the behaviour.

        Returns:
          (new state, Drive Direct command [left, right] m/s, AgentInfo).
        """
        c = self.config
        trace, x, signals = self._features(state.pixels, state.trace, obs)
        hs, hinfo = self.horde.update(
            state.horde,
            x=state.x,
            x_next=x,
            signals=state.signals,
            signals_next=signals,
            pi=self.pi,
            action=state.action,
            mu=state.mu,
        )
        k_curious, k_plain = jax.random.split(key)
        z = hinfo.z * self.sign
        # one GVF a target policy, in the same order: its Z is the policy's, -inf if diverged
        policy_z = jnp.where(jnp.isneginf(hinfo.policy_z), -jnp.inf, z)
        cs, cout = behavior.curious_step(
            k_curious,
            state.curious,
            policy_z,
            self.pi,
            tau=c.tau,
            k=c.k,
            epsilon=c.epsilon,
            others=c.pick_others,
        )
        bump = jnp.asarray(obs["bump"]).astype(bool)
        if c.timed_nonreactive:
            ns, nout = behavior.timed_nonreactive_step(
                k_plain,
                state.nonreactive,
                bump,
                mean_forward_steps=1.0 / c.p_rotate,
                mean_rotate_steps=c.mean_rotate_steps,
                turn_steps=c.turn_steps,
            )
        else:
            ns, nout = behavior.nonreactive_step(
                k_plain,
                state.nonreactive,
                bump,
                p_rotate=c.p_rotate,
                mean_rotate_steps=c.mean_rotate_steps,
                turn_steps=c.turn_steps,
                epsilon=c.epsilon,
            )
        mode = state.curious_mode
        if c.curious_turns_away:
            # the forward policy's bump reflex: the non-reactive behaviour's turn-away takes
            # the wheels on a bump and while it lasts; outside it that behaviour is reset, so
            # a turn cut short by a switch to the rotation policy is not resumed later
            turning = (state.nonreactive.mode == behavior.MODE_TURN_AWAY) & (
                state.nonreactive.steps_left > 0
            )
            reflex = mode & (cout.policy == FORWARD) & (jnp.any(bump) | turning)
            cout = jax.tree.map(lambda a, b: jnp.where(reflex, a, b), nout, cout)
            cout = cout._replace(policy=jnp.where(reflex, FORWARD, cout.policy))
            rest = behavior.nonreactive_init()
            curious_ns = jax.tree.map(lambda a, b: jnp.where(reflex, a, b), ns, rest)
        else:
            curious_ns = state.nonreactive
        out = jax.tree.map(lambda a, b: jnp.where(mode, a, b), cout, nout)
        new = AgentState(
            horde=hs,
            pixels=state.pixels,
            x=x,
            signals=signals,
            trace=trace,
            action=out.action,
            mu=out.mu,
            curious=jax.tree.map(lambda new, old: jnp.where(mode, new, old), cs, state.curious),
            nonreactive=jax.tree.map(lambda new, held: jnp.where(mode, held, new), ns, curious_ns),
            curious_mode=mode,
        )
        info = AgentInfo(
            delta=hinfo.delta * self.sign,
            z=z,
            rupee=hinfo.rupee,
            prediction=hinfo.prediction * self.sign,
            policy=jnp.where(mode, cout.policy, -1).astype(jnp.int32),
            action=out.action,
            mu=out.mu,
            x=x,
            signals=signals,
            learned_action=jnp.asarray(state.action, jnp.int32),
            learned_mu=jnp.asarray(state.mu, jnp.float32),
        )
        return new, self.wheels[out.action], info
