"""What the watchdog's holds mean beyond stopping the wheels: a dead camera is one, and a held
cycle's action was not carried out, so the agent must not learn from it as if it had been."""

from __future__ import annotations

import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from curio import log
from curio.agents.surprise import SurpriseAgent
from curio.robot import cli, oi
from curio.robot.loop import RobotConfig, Watchdog
from curio.robot.types import Frame, SensorFrame
from tests.robot.test_loop import ClockLink, make_loop

ROOT = pathlib.Path(__file__).resolve().parents[2]


class ClockCamera:
    def __init__(self):
        self.frame: Frame | None = None

    def latest(self):
        return self.frame


def test_a_camera_that_stops_giving_frames_holds_the_wheels_until_frames_return():
    link, camera = ClockLink(), ClockCamera()
    wd = Watchdog(link, period=0.03, camera=camera, camera_stale_s=1.0)
    wd.check(0.0)  # no camera frame yet
    assert wd.reasons == {"camera"} and link.stops == ["stop"]
    camera.frame = Frame(np.zeros((2, 2, 3), np.uint8), 0.05, 0)
    link.frame = SensorFrame({}, 0.06, 1)
    wd.check(0.07)
    assert not wd.holding and wd.drive(0.1, 0.1)
    link.frame = SensorFrame({}, 1.0, 2)  # the sensors stream on; the camera has died
    wd.check(1.0)  # 0.95 s old: fine
    assert not wd.holding
    wd.check(1.06)  # 1.01 s old: stop
    assert wd.reasons == {"camera"} and not wd.drive(0.1, 0.1)
    camera.frame = Frame(np.zeros((2, 2, 3), np.uint8), 1.1, 1)  # plugged back in
    link.frame = SensorFrame({}, 1.1, 3)
    wd.check(1.12)
    assert not wd.holding
    assert [r for _, r in wd.stops] == ["camera", "camera"]


def test_the_loop_tells_the_agent_which_cycles_were_not_carried_out(tmp_path):
    marked = []

    def not_taken(state):
        marked.append(int(state))
        return state + 1000  # visible in the next cycle's z

    loop, _link, _rec, _calls = make_loop(tmp_path)
    loop.not_taken = not_taken
    loop.watchdog.hold("overrun")  # held from the first cycle until a cycle ends on time
    summary = loop.run(duration=0.3, install_signals=False)
    got = log.read(tmp_path / "log")
    stopped = got.records["stopped"]
    assert stopped[0] and summary.cycles == len(stopped)
    assert len(marked) == int(stopped.sum())
    # the state after a held cycle was marked before the next step ran on it
    z = got.records["z"][:, 0]
    jumps = np.flatnonzero(np.diff(z) > 1) + 1  # cycles that stepped from a marked state
    np.testing.assert_array_equal(jumps, np.flatnonzero(stopped[:-1]) + 1)


def test_the_surprise_agent_learns_nothing_from_a_cycle_that_was_not_carried_out():
    config = cli.load_config(ROOT / "configs" / "robot_create.toml")
    agent = SurpriseAgent(config.agent)
    model = oi.MODELS["create2"]
    values = {i: 0 for i in model.stream_ids} | {35: 2, 23: -250, 22: 15000}
    obs = oi.observation(values, model) | {"image": np.zeros((120, 160, 3), np.uint8)}
    state = agent.init(jax.random.PRNGKey(1), obs)
    step = jax.jit(agent.act)
    for k in range(5):  # some learning, so the traces are not zero
        state, _, _ = step(state, obs, jax.random.PRNGKey(k))
    held = agent.not_taken(state)
    assert jax.tree.structure(held) == jax.tree.structure(state)
    for a, b in zip(jax.tree.leaves(held), jax.tree.leaves(state), strict=True):
        assert (a.shape, a.dtype) == (b.shape, b.dtype)
    assert np.isnan(held.mu) and held.action == state.action
    after, _, _ = step(held, obs, jax.random.PRNGKey(99))
    learned, _, learned_info = step(state, obs, jax.random.PRNGKey(99))
    assert not bool(jnp.any(learned_info.delta != learned_info.delta))  # a normal step
    for g_after, g_before in zip(after.horde.groups, state.horde.groups, strict=True):
        np.testing.assert_array_equal(g_after.learner.w, g_before.learner.w)  # nothing learned
        np.testing.assert_array_equal(g_after.learner.h, g_before.learner.h)
        assert not np.any(g_after.learner.e)  # the traces are cut
    # unlike a step from a transition that was carried out
    assert any(np.any(g.learner.e) for g in state.horde.groups)
    assert any(
        not np.array_equal(a.learner.w, b.learner.w)
        for a, b in zip(learned.horde.groups, state.horde.groups, strict=True)
    )


def test_robot_configs_take_the_camera_limit_and_refuse_a_bad_one(tmp_path):
    text = (ROOT / "configs" / "robot_create.toml").read_text()
    # two frame periods of a 30 fps webcam
    assert cli.parse_config(text).robot.camera_stale_s == 0.067 == RobotConfig().camera_stale_s
    bad = text.replace("camera_stale_s = 0.067", "camera_stale_s = 0.0")
    try:
        cli.parse_config(bad, "bad.toml")
    except ValueError as err:
        assert "camera_stale_s" in str(err)
    else:
        raise AssertionError("camera_stale_s = 0 was accepted")
