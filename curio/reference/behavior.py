"""Reference behaviours of seed A, in plain Python and NumPy: the switching rule (Equation 2),
the curious behaviour's action distribution, and the hand-coded non-reactive behaviour.

The random choices are inputs here, so a test can feed the reference exactly what the JAX code
drew: `switch` takes the uniform draw, and the behaviours are split into "which distribution"
(`*_probs`) and "which next state, given the action taken" (`*_next`).

References:
  White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, Equation 2 and
  "Experiment".
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

FORWARD, REVERSE, STOP, ROTATE_CW, ROTATE_CCW = range(5)
NUM_ACTIONS = 5
MODE_FORWARD, MODE_FREE_ROTATE, MODE_TURN_AWAY = range(3)


class CuriousState(NamedTuple):
    policy: int  # target policy followed
    steps: int  # steps followed since the last decision


class NonReactiveState(NamedTuple):
    mode: int  # MODE_FORWARD, MODE_FREE_ROTATE or MODE_TURN_AWAY
    turn: int  # ROTATE_CW or ROTATE_CCW while turning away
    steps_left: int  # turning steps left


def switch(current, z, tau, draw):
    """Equation 2, with `draw` the uniform pick in [0, P) used when nobody is surprised."""
    z = [-math.inf if math.isnan(v) else float(v) for v in z]  # NaN never holds nor attracts
    if z[current] >= tau:
        return current
    best = None
    for j in range(len(z)):
        if j != current and (best is None or z[j] > z[best]):  # ties: lowest index
            best = j
    if best is None or z[best] < tau:
        return draw
    return best


def one_hot(action, num_actions=NUM_ACTIONS):
    probs = np.zeros(num_actions)
    probs[action] = 1.0
    return probs


def epsilon_soft(probs, epsilon):
    probs = np.asarray(probs, dtype=np.float64)
    return (1 - epsilon) * probs + epsilon / len(probs)


def curious_step(state, z, pi, tau, k, epsilon, draw):
    """One step of the curious behaviour: (new state, μ(·|x) the action is drawn from)."""
    policy, steps = state
    if steps >= k:
        policy = switch(policy, z, tau, draw)
        steps = 0
    probs = epsilon_soft(pi[policy], epsilon)
    return CuriousState(policy, steps + 1), probs


def _nonreactive_rule(state, bump):
    left, right = bool(bump[0]), bool(bump[1])
    if left or right:
        return "bump"
    if state.mode == MODE_TURN_AWAY and state.steps_left > 0:
        return "turn"
    if state.mode == MODE_FREE_ROTATE:
        return "rotate"
    return "forward"


def nonreactive_probs(state, bump, p_rotate, mean_rotate_steps):
    """μ(·|x) of the non-reactive behaviour in `state` with bump sensors `bump` = [left, right]."""
    left, right = bool(bump[0]), bool(bump[1])
    probs = np.zeros(NUM_ACTIONS)
    rule = _nonreactive_rule(state, bump)
    turning = state.mode == MODE_TURN_AWAY and state.steps_left > 0
    if rule == "bump":
        if turning:
            probs[state.turn] = 1.0
        elif left and right:
            probs[ROTATE_CW] = 0.5
            probs[ROTATE_CCW] = 0.5
        elif left:
            probs[ROTATE_CW] = 1.0  # bumped on the left: turn right, away from the wall
        else:
            probs[ROTATE_CCW] = 1.0
    elif rule == "turn":
        probs[state.turn] = 1.0
    elif rule == "rotate":
        probs[FORWARD] = 1 / mean_rotate_steps  # stop rotating
        probs[ROTATE_CCW] = 1 - 1 / mean_rotate_steps
    else:
        probs[FORWARD] = 1 - p_rotate
        probs[ROTATE_CCW] = p_rotate  # start a free-space rotation
    return probs


def nonreactive_next(state, bump, action, turn_steps):
    """The non-reactive behaviour's next state after taking `action` in `state`."""
    rule = _nonreactive_rule(state, bump)
    if rule == "bump":
        return NonReactiveState(MODE_TURN_AWAY, action, turn_steps)
    if rule == "turn":
        steps_left = state.steps_left - 1
        mode = MODE_TURN_AWAY if steps_left > 0 else MODE_FORWARD
        return NonReactiveState(mode, state.turn, steps_left)
    if rule == "rotate":
        mode = MODE_FORWARD if action == FORWARD else MODE_FREE_ROTATE
        return NonReactiveState(mode, state.turn, state.steps_left)
    mode = MODE_FREE_ROTATE if action == ROTATE_CCW else MODE_FORWARD
    return NonReactiveState(mode, state.turn, state.steps_left)
