"""Behaviour policies of seed A: the surprise-driven switching rule and the two behaviours.

A target policy's action distribution at xₜ is a row π(·|xₜ) of shape [A]; a set of P target
policies is `pi: [P, A]`. The curious behaviour (Equation 2) follows one target policy for k steps
at a time and uses `switch` to choose the next; the non-reactive behaviour is the paper's
hand-coded phase-one controller. Both return the action taken together with the whole distribution
μ(·|xₜ) it was drawn from, so a learner's importance-sampling ratio ρ = π(a|x)/μ(a|x) is exact.

The actions are the paper's five discrete commands; mapping them to wheel speeds is not done here.

Example:
    >>> import jax
    >>> import jax.numpy as jnp
    >>> from curio.core import behavior
    >>> pi = jnp.stack([behavior.one_hot(behavior.ROTATE_CCW), behavior.one_hot(behavior.FORWARD)])
    >>> state = behavior.curious_init(policy=1)
    >>> state, out = behavior.curious_step(
    ...     jax.random.key(0), state, jnp.array([0.0, 0.5]), pi, tau=0.2, k=120
    ... )
    >>> int(out.action) == behavior.FORWARD, float(out.mu), int(state.steps)
    (True, 1.0, 1)

References:
  White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, Equation 2 and
  "Experiment".
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from curio.core._checks import check_range, check_scalar, check_shape, concrete, shape_of

__all__ = [
    "ACTION_NAMES",
    "FORWARD",
    "MODE_FORWARD",
    "MODE_FREE_ROTATE",
    "MODE_TURN_AWAY",
    "NUM_ACTIONS",
    "REVERSE",
    "ROTATE_CCW",
    "ROTATE_CW",
    "STOP",
    "BehaviorOutput",
    "CuriousState",
    "NonReactiveState",
    "curious_init",
    "curious_step",
    "epsilon_soft",
    "nonreactive_init",
    "nonreactive_step",
    "one_hot",
    "switch",
    "timed_nonreactive_step",
]

FORWARD, REVERSE, STOP, ROTATE_CW, ROTATE_CCW = range(5)
NUM_ACTIONS = 5
ACTION_NAMES = ("forward", "reverse", "stop", "rotate_cw", "rotate_ccw")

MODE_FORWARD, MODE_FREE_ROTATE, MODE_TURN_AWAY = range(3)

# Which rule of the non-reactive behaviour applies on a step (private: an index into stacks).
_RULE_BUMP, _RULE_TURN, _RULE_ROTATE, _RULE_FORWARD = range(4)


class BehaviorOutput(NamedTuple):
    """What a behaviour did on one step, with the exact probability of doing it.

    Invariant: `mu == probs[action]`, so ρ = π(action|x) / mu is exact for any target π.

    Attributes:
      action: the action taken, int32 [].
      mu: μ(action|x), the probability with which it was drawn, float32 [].
      probs: μ(·|x), the whole distribution the action was drawn from, float32 [A].
      policy: index of the target policy followed, int32 []; -1 for the non-reactive behaviour.
    """

    action: jax.Array
    mu: jax.Array
    probs: jax.Array
    policy: jax.Array


class CuriousState(NamedTuple):
    """State of the curious behaviour (Equation 2).

    Attributes:
      policy: index of the target policy being followed, int32 [].
      steps: steps it has been followed since the last decision, int32 [].
    """

    policy: jax.Array
    steps: jax.Array


class NonReactiveState(NamedTuple):
    """State of the hand-coded non-reactive behaviour.

    Attributes:
      mode: MODE_FORWARD, MODE_FREE_ROTATE or MODE_TURN_AWAY, int32 [].
      turn: the turn-away direction, ROTATE_CW or ROTATE_CCW, int32 []; meaningful in
        MODE_TURN_AWAY only.
      steps_left: turning steps left in MODE_TURN_AWAY, int32 []; 0 in the other modes.
    """

    mode: jax.Array
    turn: jax.Array
    steps_left: jax.Array


def _vector_shape(name: str, value) -> tuple[int]:
    """The shape (n,) of a non-empty 1-D argument, with an error naming it otherwise."""
    shape = shape_of(name, value)
    if len(shape) != 1 or shape[0] < 1:
        raise ValueError(f"{name}: expected a non-empty 1-D array, got shape {shape}")
    return shape


def _check_finite(name: str, value) -> None:
    """Raise ValueError if a concrete `value` has an infinite or NaN element."""
    array = concrete(value)
    if array is None:
        return
    array = np.asarray(array, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array[~np.isfinite(array)].flat[0]}")


def _check_integer(name: str, value) -> None:
    """Raise ValueError if a concrete `value` is not a whole number."""
    array = concrete(value)
    if array is not None and not float(array) == int(array):
        raise ValueError(f"{name} must be a whole number of steps, got {float(array)}")


def _as_float(value) -> jax.Array:
    """`value` as a JAX array of its own floating dtype, or float32 if it is not floating."""
    value = jnp.asarray(value)
    return value if jnp.issubdtype(value.dtype, jnp.floating) else value.astype(jnp.float32)


def _unit(index, num_actions: int = NUM_ACTIONS) -> jax.Array:
    """The one-hot row of `index`, float32 [num_actions], unchecked (for internal use)."""
    return jax.nn.one_hot(index, num_actions, dtype=jnp.float32)


def _sample(key, probs) -> tuple[jax.Array, jax.Array]:
    """Draw an action from `probs` [A]; return it (int32 []) and its probability (float32 [])."""
    # log(0) = -inf: the Gumbel-max draw never picks an action of probability 0.
    action = jax.random.categorical(key, jnp.log(probs)).astype(jnp.int32)
    return action, probs[action]


def switch(key, current, z, *, tau, others: bool = False) -> jax.Array:
    """Choose the target policy to follow next from one surprise score per policy (Equation 2).

        if Z⁽ⁱ⁾ ≥ τ:                      keep i = current
        else j = argmax_{j ≠ i} Z⁽ʲ⁾
             if Z⁽ʲ⁾ < τ: j ~ uniform over all P policies (i included)
                          (others=True: uniform over the P − 1 policies j ≠ i)

    Ties in the argmax go to the lowest index. The uniform draw is exactly
    `jax.random.randint(key, (), 0, P)` (others=True: `randint(key, (), 0, P − 1)`, shifted up
    by one from i on), made whether or not it is used, so a reference fed the same draw gives
    the same answer.

    Args:
      key: a `jax.random` key, used by the uniform branch only.
      current: index i of the target policy followed so far, int [] in [0, P).
      z: surprise Zₜ, one score per target policy, float [P]. P = 1 is allowed (the answer is 0).
      tau: threshold τ, finite float []; the paper uses 0.2.
      others: draw the random pick from the policies other than i (static bool); with P = 1
        there are none and i is kept.

    Returns:
      Index of the target policy to follow for the next k steps, int32 [].

    Note:
      NaN entries of z are read as -inf: a diverged learner never holds the behaviour and never
      attracts it, and if every score is NaN the uniform branch decides. The paper does not say
      how to break ties or whether "pick j randomly" may pick i again; curio picks the lowest
      index, and draws over all P policies by default or over the others with `others=True`.
      `current` and `tau` are range-checked only when concrete; a traced `current` outside
      [0, P) is clamped by the indexing.

    References:
      White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, Equation 2.
    """
    (num_policies,) = _vector_shape("z", z)
    check_scalar("current", current)
    check_range("current", current, 0, num_policies - 1)
    check_scalar("tau", tau)
    _check_finite("tau", tau)
    z = _as_float(z)
    z = jnp.where(jnp.isnan(z), -jnp.inf, z)
    current = jnp.asarray(current, jnp.int32)
    pick_from_others = bool(others)
    others = jnp.where(jnp.arange(num_policies) == current, -jnp.inf, z)
    best = jnp.argmax(others).astype(jnp.int32)
    # Default dtype, as documented, so the draw is the same with or without jax_enable_x64.
    if pick_from_others and num_policies > 1:
        draw = jax.random.randint(key, (), 0, num_policies - 1).astype(jnp.int32)
        uniform = draw + (draw >= current).astype(jnp.int32)
    elif pick_from_others:
        uniform = current
    else:
        uniform = jax.random.randint(key, (), 0, num_policies).astype(jnp.int32)
    # others[best] is -inf when P = 1 or every other score is NaN: the uniform branch decides.
    chosen = jnp.where(others[best] >= tau, best, uniform)
    return jnp.where(z[current] >= tau, current, chosen)


def one_hot(action, num_actions: int = NUM_ACTIONS) -> jax.Array:
    """The deterministic policy row that always takes `action`: π(a|x) = 1 if a = action else 0.

    Args:
      action: int [] in [0, num_actions).
      num_actions: A, a positive Python int (static).

    Returns:
      float32 [num_actions].

    Note:
      A traced `action` outside [0, num_actions) is not checked and gives a row of zeros.
    """
    if isinstance(num_actions, bool) or not isinstance(num_actions, int | np.integer):
        raise ValueError(f"num_actions must be a positive int, got {num_actions!r}")
    if num_actions < 1:
        raise ValueError(f"num_actions must be a positive int, got {num_actions}")
    check_scalar("action", action)
    check_range("action", action, 0, int(num_actions) - 1)
    return _unit(action, int(num_actions))


def epsilon_soft(probs, epsilon) -> jax.Array:
    """Mix a policy row with the uniform distribution:

        μ(a|x) = (1 − ε) π(a|x) + ε / A

    Args:
      probs: π(·|x), float [A].
      epsilon: ε in [0, 1], float [] (checked when concrete).

    Returns:
      μ(·|x), float32 [A]; every entry ≥ ε/A, so μ > 0 wherever π > 0 (and everywhere if ε > 0).
    """
    (num_actions,) = _vector_shape("probs", probs)
    check_scalar("epsilon", epsilon)
    check_range("epsilon", epsilon, 0.0, 1.0)
    probs = jnp.asarray(probs, jnp.float32)
    epsilon = jnp.asarray(epsilon, jnp.float32)
    return (1 - epsilon) * probs + epsilon / num_actions


def curious_init(policy=0) -> CuriousState:
    """The curious behaviour about to follow target `policy` for its first k steps.

    Args:
      policy: index of the first target policy, int [] ≥ 0.

    Returns:
      CuriousState(policy, steps=0).
    """
    check_scalar("policy", policy)
    check_range("policy", policy, 0)
    return CuriousState(policy=jnp.asarray(policy, jnp.int32), steps=jnp.zeros((), jnp.int32))


def curious_step(
    key, state: CuriousState, z, pi, *, tau, k, epsilon=0.0, others: bool = False
) -> tuple[CuriousState, BehaviorOutput]:
    """One step of the curious behaviour: Equation 2 every k steps, the chosen target in between.

        if steps ≥ k:  policy ← switch(policy, Z, τ);  steps ← 0
        μ(·|x) = (1 − ε) π⁽ᵖᵒˡⁱᶜʸ⁾(·|x) + ε / A
        a ~ μ(·|x);  steps ← steps + 1

    so each decision is followed for exactly k steps. `key` is split as
    `key_switch, key_action = jax.random.split(key)`: `key_switch` is the key given to `switch`,
    `key_action` draws the action.

    Args:
      key: a `jax.random` key.
      state: CuriousState, fields int32 [].
      z: surprise Zₜ, one score per target policy, float [P] (NaN reads as -inf, see `switch`).
      pi: the target policies' action distributions at xₜ, float [P, A], each row π⁽ⁱ⁾(·|xₜ).
      tau: threshold τ, finite float []; the paper uses 0.2.
      k: steps between decisions, int [] ≥ 1; the paper uses 120 (about 4 s at 30 ms).
      epsilon: ε in [0, 1] of the ε-soft mixture, float []; 0 follows the target exactly.
      others: `switch`'s random pick over the other policies only (static bool).

    Returns:
      (new state, BehaviorOutput(action, mu, probs, policy)) with `policy` the target followed.

    Note:
      μ is conditioned on the behaviour's internal state, the target it follows. This gives a
      valid importance-sampling ratio ρ = π(a|x)/μ(a|x): the target is chosen before, and
      independently of, the action's own randomness, so given that choice the action is drawn
      from exactly `probs`. With ε = 0 and deterministic targets μ = 1 for the action taken;
      ε-soft keeps μ > 0 wherever a stochastic target has π > 0. The ε-soft mixture is curio's
      addition (the paper follows the target exactly, ε = 0).

    References:
      White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, Equation 2.
    """
    pi_shape = shape_of("pi", pi)
    if len(pi_shape) != 2 or min(pi_shape) < 1:
        raise ValueError(f"pi: expected a non-empty 2-D array [P, A], got shape {pi_shape}")
    num_policies, _ = pi_shape
    check_shape("z", z, (num_policies,), "one surprise score per target policy, pi.shape[0]")
    check_range("pi", pi, 0.0, 1.0)
    check_scalar("k", k)
    check_range("k", k, 1)
    _check_integer("k", k)
    check_scalar("state.policy", state.policy)
    check_range("state.policy", state.policy, 0, num_policies - 1)
    check_scalar("state.steps", state.steps)
    key_switch, key_action = jax.random.split(key)
    decide = state.steps >= k
    policy = jnp.where(
        decide, switch(key_switch, state.policy, z, tau=tau, others=others), state.policy
    )
    policy = policy.astype(jnp.int32)
    steps = (jnp.where(decide, 0, state.steps) + 1).astype(jnp.int32)
    probs = epsilon_soft(jnp.asarray(pi, jnp.float32)[policy], epsilon)
    action, mu = _sample(key_action, probs)
    output = BehaviorOutput(action=action, mu=mu, probs=probs, policy=policy)
    return CuriousState(policy=policy, steps=steps), output


def nonreactive_init() -> NonReactiveState:
    """The non-reactive behaviour driving forward, no turn under way."""
    return NonReactiveState(
        mode=jnp.asarray(MODE_FORWARD, jnp.int32),
        turn=jnp.asarray(ROTATE_CW, jnp.int32),
        steps_left=jnp.zeros((), jnp.int32),
    )


def nonreactive_step(
    key,
    state: NonReactiveState,
    bump,
    *,
    p_rotate=0.01,
    mean_rotate_steps=60.0,
    turn_steps=40,
    epsilon=0.0,
) -> tuple[NonReactiveState, BehaviorOutput]:
    """One step of the paper's hand-coded non-reactive behaviour: forward until a bump,
    counter-clockwise rotations in free space, turning away from the wall after a bump.

    The first rule that applies decides, with the exact μ(·|x) given:

        bump (either side):  turn away; mode ← TURN_AWAY, steps_left ← turn_steps
            already turning:   keep the current direction        μ(turn) = 1
            left only:         ROTATE_CW (right, away)           μ(cw)   = 1
            right only:        ROTATE_CCW                        μ(ccw)  = 1
            both:              either                            μ(cw) = μ(ccw) = ½
        TURN_AWAY, steps_left > 0:  keep turning, steps_left ← steps_left − 1,
                                    mode ← FORWARD once it reaches 0           μ(turn) = 1
        FREE_ROTATE:  stop (FORWARD, mode ← FORWARD)          μ(forward) = 1/mean_rotate_steps
                      or continue ROTATE_CCW                  μ(ccw)     = 1 − 1/mean_rotate_steps
        FORWARD:      start a rotation (ROTATE_CCW,
                      mode ← FREE_ROTATE)                     μ(ccw)     = p_rotate
                      or drive FORWARD                        μ(forward) = 1 − p_rotate

    A free-space rotation therefore lasts a geometric number of steps (the starting step
    included) with mean `mean_rotate_steps`, unless a bump cuts it short, and a bump is followed
    by `turn_steps` further turning steps without a bump (turn_steps + 1 turning steps in all).

    Args:
      key: a `jax.random` key.
      state: NonReactiveState, fields int32 [].
      bump: bump sensors [left, right], bool [2].
      p_rotate: probability in [0, 1] of starting a free-space rotation on a forward step.
      mean_rotate_steps: mean length ≥ 1 of a free-space rotation, in steps.
      turn_steps: turning steps ≥ 1 after a bump, int [].
      epsilon: ε in [0, 1]; the action is drawn from (1 − ε)·μ_rule + ε/A, so every action has
        μ > 0 (ρ stays defined against any stochastic target). 0, the default, is the paper's.

    Returns:
      (new state, BehaviorOutput(action, mu, probs, policy=-1)); `probs` is the ε-soft
      distribution the action was drawn from.

    Note:
      The paper describes this behaviour in one sentence and Figure 1; it gives no durations or
      probabilities. The defaults are curio's choices: at the 30 ms cycle, p_rotate = 0.01 drives
      forward about 3 s between free-space rotations, mean_rotate_steps = 60 rotates about 1.8 s,
      turn_steps = 40 turns away for about 1.2 s. So is the random direction after a bump on both
      sides. "Free space" is read as "no bump and not turning away": the behaviour has only its
      bump sensors. μ is conditioned on the mode, part of the behaviour's internal state, which
      is fixed before the action is drawn, so ρ = π(a|x)/μ(a|x) is a valid importance-sampling
      ratio. A TURN_AWAY state with steps_left ≤ 0 (never produced here) is treated as FORWARD.

    References:
      White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014,
      "Experiment" and Figure 1.
    """
    check_shape("bump", bump, (2,), "[left, right]")
    for name, value in (
        ("p_rotate", p_rotate),
        ("mean_rotate_steps", mean_rotate_steps),
        ("turn_steps", turn_steps),
    ):
        check_scalar(name, value)
    check_range("p_rotate", p_rotate, 0.0, 1.0)
    check_range("mean_rotate_steps", mean_rotate_steps, 1.0)
    check_range("turn_steps", turn_steps, 1)
    for name, value in state._asdict().items():
        check_scalar(f"state.{name}", value)

    bump = jnp.asarray(bump).astype(bool)
    left, right = bump[0], bump[1]
    mode, turn, steps_left = state.mode, state.turn, state.steps_left
    turning = (mode == MODE_TURN_AWAY) & (steps_left > 0)
    rule = jnp.where(
        left | right,
        _RULE_BUMP,
        jnp.where(
            turning, _RULE_TURN, jnp.where(mode == MODE_FREE_ROTATE, _RULE_ROTATE, _RULE_FORWARD)
        ),
    )

    hold = _unit(turn)
    either = 0.5 * _unit(ROTATE_CW) + 0.5 * _unit(ROTATE_CCW)
    away = jnp.where(left & right, either, jnp.where(left, _unit(ROTATE_CW), _unit(ROTATE_CCW)))
    stop = 1.0 / jnp.asarray(mean_rotate_steps, jnp.float32)
    p_rotate = jnp.asarray(p_rotate, jnp.float32)
    probs = jnp.stack(
        [
            jnp.where(turning, hold, away),  # _RULE_BUMP
            hold,  # _RULE_TURN
            stop * _unit(FORWARD) + (1 - stop) * _unit(ROTATE_CCW),  # _RULE_ROTATE
            (1 - p_rotate) * _unit(FORWARD) + p_rotate * _unit(ROTATE_CCW),  # _RULE_FORWARD
        ]
    )[rule]
    probs = epsilon_soft(probs, epsilon)
    action, mu = _sample(key, probs)
    # the turn-away direction: the rotation taken, or the rule's own one after an ε-step
    rotated = (action == ROTATE_CW) | (action == ROTATE_CCW)
    intended = jnp.where(turning, turn, jnp.where(left, ROTATE_CW, ROTATE_CCW))

    def pick(*cases):
        return jnp.stack([jnp.asarray(c, jnp.int32) for c in cases])[rule]

    countdown = steps_left - 1
    new_state = NonReactiveState(
        mode=pick(
            MODE_TURN_AWAY,
            jnp.where(countdown > 0, MODE_TURN_AWAY, MODE_FORWARD),
            jnp.where(action == FORWARD, MODE_FORWARD, MODE_FREE_ROTATE),
            jnp.where(action == ROTATE_CCW, MODE_FREE_ROTATE, MODE_FORWARD),
        ),
        turn=pick(jnp.where(rotated, action, intended), turn, turn, turn),
        steps_left=pick(turn_steps, countdown, steps_left, steps_left),
    )
    output = BehaviorOutput(action=action, mu=mu, probs=probs, policy=jnp.asarray(-1, jnp.int32))
    return new_state, output


def _geometric(key, mean) -> jax.Array:
    """A draw from the geometric distribution on {1, 2, ...} with the given mean (≥ 1)."""
    mean = jnp.asarray(mean, jnp.float32)
    u = jax.random.uniform(key, (), minval=jnp.finfo(jnp.float32).tiny, maxval=1.0)
    q = 1.0 - 1.0 / jnp.maximum(mean, 1.0)
    n = jnp.ceil(jnp.log(u) / jnp.log(jnp.maximum(q, jnp.finfo(jnp.float32).tiny)))
    return jnp.where(mean <= 1.0, 1, jnp.clip(n, 1, 2**30)).astype(jnp.int32)


def timed_nonreactive_step(
    key,
    state: NonReactiveState,
    bump,
    *,
    mean_forward_steps=100.0,
    mean_rotate_steps=60.0,
    turn_steps=40,
) -> tuple[NonReactiveState, BehaviorOutput]:
    """The non-reactive behaviour with its segment lengths drawn when each segment starts.

    The same behaviour as `nonreactive_step` (forward until a bump, counter-clockwise rotations
    in free space, turn away after a bump), but each forward run and each free rotation has a
    length drawn from a geometric distribution when it begins, kept in `steps_left`. Given that
    state every action is certain, μ(a|x) = 1, except the coin after a bump on both sides
    (μ = ½ for each turn):

        bump:                   turn away, then turn_steps more turning steps (direction as in
                                `nonreactive_step`)
        TURN_AWAY, steps_left:  keep turning; when it ends, FORWARD for N ~ Geom(mean_forward)
        FREE_ROTATE, steps_left: ROTATE_CCW; when it ends, FORWARD for N ~ Geom(mean_forward)
        FORWARD, steps_left:    FORWARD; when it ends, FREE_ROTATE for M ~ Geom(mean_rotate)

    (a FORWARD state with steps_left ≤ 0, as `nonreactive_init` gives, draws its length first).

    Args:
      key: a `jax.random` key.
      state: NonReactiveState.
      bump: [left, right] bump sensors, bool [2].
      mean_forward_steps: mean length ≥ 1 of a forward run between free rotations, steps.
      mean_rotate_steps: mean length ≥ 1 of a free-space rotation, steps.
      turn_steps: turning steps ≥ 1 after a bump.

    Returns:
      (new state, BehaviorOutput(action, mu, probs, policy=-1)).

    Note:
      Why a second form: in `nonreactive_step` a free rotation starts with probability
      p_rotate on each forward step, so the first step of each rotation has μ(ccw) = p_rotate
      and an off-policy learner of "always rotate" sees ρ = 1/p_rotate (100 at the defaults):
      exact, but a large, rare ratio that makes GTD(λ) with α = 0.05 on one active feature
      unstable. Drawing the lengths up front moves that randomness into the behaviour's state,
      so ρ is 0 or 1 (2 after a coin) and the importance-sampling ratio is still exact.
    """
    check_shape("bump", bump, (2,), "[left, right]")
    for name, value in (
        ("mean_forward_steps", mean_forward_steps),
        ("mean_rotate_steps", mean_rotate_steps),
        ("turn_steps", turn_steps),
    ):
        check_scalar(name, value)
        check_range(name, value, 1)
    for name, value in state._asdict().items():
        check_scalar(f"state.{name}", value)

    k_coin, k_forward, k_rotate = jax.random.split(key, 3)
    bump = jnp.asarray(bump).astype(bool)
    left, right = bump[0], bump[1]
    mode, turn, steps_left = state.mode, state.turn, state.steps_left
    forward_len = _geometric(k_forward, mean_forward_steps)
    rotate_len = _geometric(k_rotate, mean_rotate_steps)
    # a FORWARD state without a length (as at the start) draws one now
    fresh = (mode == MODE_FORWARD) & (steps_left <= 0)
    steps_left = jnp.where(fresh, forward_len, steps_left)
    turning = (mode == MODE_TURN_AWAY) & (steps_left > 0)
    bumped = left | right

    coin = jax.random.bernoulli(k_coin)
    away = jnp.where(
        left & right, jnp.where(coin, ROTATE_CW, ROTATE_CCW), jnp.where(left, ROTATE_CW, ROTATE_CCW)
    )
    bump_turn = jnp.where(turning, turn, away)
    both = bumped & ~turning & left & right
    rotating = mode == MODE_FREE_ROTATE
    action = jnp.where(
        bumped, bump_turn, jnp.where(turning, turn, jnp.where(rotating, ROTATE_CCW, FORWARD))
    ).astype(jnp.int32)
    probs = jnp.where(both, 0.5 * _unit(ROTATE_CW) + 0.5 * _unit(ROTATE_CCW), _unit(action))
    mu = probs[action]

    # after a bump, turn_steps more turning steps follow, as in `nonreactive_step`
    left_after = jnp.where(bumped, jnp.asarray(turn_steps, jnp.int32) + 1, steps_left) - 1
    ended = left_after <= 0
    new_mode = jnp.where(bumped, MODE_TURN_AWAY, mode)
    # a segment that ends hands over: a turn or a rotation to a forward run, a forward run to
    # a free rotation
    next_mode = jnp.where(new_mode == MODE_FORWARD, MODE_FREE_ROTATE, MODE_FORWARD)
    next_len = jnp.where(new_mode == MODE_FORWARD, rotate_len, forward_len)
    new_state = NonReactiveState(
        mode=jnp.where(ended, next_mode, new_mode).astype(jnp.int32),
        turn=jnp.where(bumped, bump_turn, turn).astype(jnp.int32),
        steps_left=jnp.where(ended, next_len, left_after).astype(jnp.int32),
    )
    output = BehaviorOutput(action=action, mu=mu, probs=probs, policy=jnp.asarray(-1, jnp.int32))
    return new_state, output
