"""Seed A's agent: the draw cumulant is exactly the sign-flipped current, and its readings wire
through to the behaviour."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from curio import envs
from curio.agents.surprise import FORWARD, ROTATION, AgentConfig, SurpriseAgent
from curio.core import behavior
from curio.envs import camera as cam

ENV = envs.Pen(camera=cam.Camera(height=12, width=16, channels=3))
STEPS = 150  # past one k = 120 decision, so the switching rule runs once


def _run(config: AgentConfig):
    agent = SurpriseAgent(config)

    def run(key):
        state = ENV.reset(jax.random.fold_in(key, 0))
        a = agent.init(jax.random.fold_in(key, 1), state.obs, curious=True)
        a = a._replace(curious=behavior.curious_init(ROTATION))  # rotate first: ρ = 1, learning

        def body(carry, t):
            state, a = carry
            a, command, info = agent.act(a, state.obs, jax.random.fold_in(key, t + 2))
            return (ENV.step(state, command), a), info

        return jax.lax.scan(body, (state, a), jnp.arange(STEPS))[1]

    return jax.jit(run)(jax.random.key(4))


# pixels = 10: a small tiler for the small frames; k = 60 so two decisions fall inside STEPS
BASE = AgentConfig(pixels=10, k=60, unsigned_surprise=False, pick_others=True)


@functools.cache
def _runs():
    """The current's run and the draw's (run on first use: pytest-xdist's every worker imports
    this module to collect it, and only one runs its tests)."""
    return _run(BASE), _run(dataclasses.replace(BASE, draw_cumulant=True))


def test_the_draw_cumulant_flips_the_rotation_gvfs_delta_prediction_and_z_exactly():
    PLAIN, DRAW = _runs()
    # up to the first decision both runs take the same actions (they part at step 60)
    same = slice(0, 61)
    np.testing.assert_array_equal(DRAW.delta[same, ROTATION], -PLAIN.delta[same, ROTATION])
    np.testing.assert_array_equal(
        DRAW.prediction[same, ROTATION], -PLAIN.prediction[same, ROTATION]
    )
    # Z is the signed one: its sign flips, and it is not all zero (the test could not fail)
    np.testing.assert_array_equal(DRAW.z[same, ROTATION], -PLAIN.z[same, ROTATION])
    assert np.abs(PLAIN.z[same, ROTATION]).max() > 0.05
    np.testing.assert_array_equal(DRAW.z[same, 1 - ROTATION], PLAIN.z[same, 1 - ROTATION])
    # the OI's current stays the logged signal, negative while discharging
    assert np.all(DRAW.signals[:, 0] < 0)


def test_the_behaviour_follows_the_flipped_z():
    PLAIN, DRAW = _runs()
    # 60 steps of rotation learned from w = 0: the draw's error is a large positive Z, the
    # current's a negative one
    tau = BASE.tau
    assert DRAW.z[59, ROTATION] >= tau and PLAIN.z[59, ROTATION] < 0
    assert np.all(PLAIN.policy[:60] == 0) and np.all(DRAW.policy[:60] == 0)
    # at the first decision the surprised rotation GVF holds the draw's run on its policy,
    # and the current's run, unsurprised, leaves it for the other policy (j ≠ i)
    assert int(DRAW.policy[60]) == 0 and int(PLAIN.policy[60]) == 1


def test_the_prediction_is_the_horde_prediction_of_this_observation():
    PLAIN, DRAW = _runs()
    # the rotation GVF predicts the discounted current (negative mA): from 0 towards
    # current / (1 − γ) ≈ −1,650 mA while it rotates; the draw's prediction is its mirror
    p = np.asarray(PLAIN.prediction[:60, ROTATION])
    assert p[0] == 0 and p[1] < 0 and p[59] < -500  # step 0 follows no rotation
    assert DRAW.prediction[59, ROTATION] > 500  # its mirror (step by step: the first test)


def test_both_agents_follow_the_agents_protocol():
    from curio.agents import base, keyboard

    assert isinstance(SurpriseAgent(AgentConfig()), base.Agent)
    assert isinstance(keyboard.Keyboard(), base.Agent)
    assert not isinstance(SurpriseAgent(AgentConfig()), base.LearningAgent)  # it learns in act


WALL_CONFIG = dataclasses.replace(BASE, k=1000, turn_steps=3, curious_turns_away=True)
NO, LEFT, RIGHT = [False, False], [True, False], [False, True]


@functools.cache
def _walled_run(turns_away: bool):
    agent = SurpriseAgent(dataclasses.replace(WALL_CONFIG, curious_turns_away=turns_away))

    def run(policy, bumps):
        obs = ENV.reset(jax.random.key(0)).obs
        a = agent.init(jax.random.key(1), obs, curious=True)
        a = a._replace(curious=behavior.curious_init(0)._replace(policy=policy))

        def body(a, step):
            t, bump = step
            a, _, info = agent.act(a, {**obs, "bump": bump}, jax.random.key(t))
            return a, (info.action, info.mu, info.policy)

        return jax.lax.scan(body, a, (jnp.arange(len(bumps)), bumps))[1]

    return jax.jit(run)


def _walled(turns_away: bool, policy: int, bumps):
    """The curious agent's actions, μ and followed policy over 8 steps of bumps ([left, right]
    a step, padded with no bump), k longer than that so no decision falls inside."""
    bumps = jnp.asarray(bumps + [NO] * (8 - len(bumps)))
    action, mu, followed = _walled_run(turns_away)(jnp.int32(policy), bumps)
    return np.asarray(action), np.asarray(mu), np.asarray(followed)


def test_the_curious_forward_policy_turns_away_from_a_wall_it_bumps():
    cw, ccw, fwd = behavior.ROTATE_CW, behavior.ROTATE_CCW, behavior.FORWARD
    action, mu, followed = _walled(True, FORWARD, [NO, LEFT, NO, NO, NO, NO, RIGHT, NO])
    # a left bump: away (clockwise) for turn_steps + 1 steps with μ = 1, then forward again
    assert action.tolist() == [fwd, cw, cw, cw, cw, fwd, ccw, ccw]
    assert np.all(mu == 1.0) and np.all(followed == FORWARD)
    # the rotation policy is not interrupted by a bump (the paper-literal reading, pushing on,
    # is the default every other test of the curious behaviour runs)
    action, _, followed = _walled(True, ROTATION, [LEFT, NO])
    assert np.all(action == ccw) and np.all(followed == ROTATION)
