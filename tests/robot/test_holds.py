"""What the watchdog's holds mean beyond stopping the wheels: a dead camera is one, and a held
cycle's action was not carried out, so the agent learns from what the wheels did (the hold's
stop) and not from what it chose."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from curio import log
from curio.agents.surprise import SurpriseAgent
from curio.core import behavior
from curio.robot import oi, session
from curio.robot.loop import RobotConfig, Watchdog
from curio.robot.types import Frame, LinkStats, SensorFrame
from tests.helpers import ROOT
from tests.robot.test_loop import ClockLink, make_loop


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
    marked, executed = [], []

    def not_taken(state, command):
        marked.append(int(state))
        executed.append(np.asarray(command).tolist())
        return state + 1000  # visible in the next cycle's z

    loop, _link, _rec, _calls = make_loop(tmp_path)
    loop.warm()  # (the warm-up's own call of not_taken is not a held cycle)
    loop.not_taken = not_taken
    loop.watchdog.hold("overrun")  # held from the first cycle until a cycle ends on time
    summary = loop.run(duration=0.3, install_signals=False)
    got = log.read(tmp_path / "log")
    stopped = got.records["stopped"]
    assert stopped[0] and summary.cycles == len(stopped)
    assert len(marked) == int(stopped.sum())
    # the wheels did the hold's stop, and the log says so
    assert executed == [[0.0, 0.0]] * len(marked)
    np.testing.assert_array_equal(got.records["command"][stopped], 0.0)
    # the state after a held cycle was marked before the next step ran on it
    z = got.records["z"][:, 0]
    jumps = np.flatnonzero(np.diff(z) > 1) + 1  # cycles that stepped from a marked state
    np.testing.assert_array_equal(jumps, np.flatnonzero(stopped[:-1]) + 1)


def test_a_hold_while_the_port_is_down_has_no_known_executed_action(tmp_path):
    loop, link, _rec, _calls = make_loop(tmp_path)
    np.testing.assert_array_equal(loop.executed_when_held(), [0.0, 0.0])  # the hold's stop
    link.stats = lambda: LinkStats(0, 0, 0, 0, 0, False)  # a serial port that is down
    assert np.isnan(loop.executed_when_held()).all()
    link.stats = lambda: LinkStats(0, 0, 0, 0, 0, True)
    link.holding = ["port"]  # the driver's word for the same
    assert np.isnan(loop.executed_when_held()).all()
    link.close()


def _agent_and_obs():
    config = session.load_config(ROOT / "configs" / "robot_create.toml")
    agent = SurpriseAgent(config.agent)
    model = oi.MODELS["create2"]

    def obs(current):
        values = {i: 0 for i in model.stream_ids} | {35: 2, 23: current, 22: 15000}
        return oi.observation(values, model) | {"image": np.zeros((120, 160, 3), np.uint8)}

    return agent, obs


def _dense(idx, n):
    x = np.zeros(n, np.float64)
    np.add.at(x, np.asarray(idx), 1.0)
    return x


def test_a_held_cycle_is_learned_as_the_executed_stop_by_hand():
    agent, obs = _agent_and_obs()
    state = agent.init(jax.random.PRNGKey(1), obs(-250))
    step = jax.jit(agent.act)
    for k, current in enumerate((-300, -900, -400, -1200, -700)):
        # rotations (ρ = 1 for the rotation GVF), so its w, h and trace are not zero
        state = state._replace(action=jnp.int32(behavior.ROTATE_CCW), mu=jnp.float32(1.0))
        state, _, _ = step(state, obs(current), jax.random.PRNGKey(k))
    chosen = state._replace(action=jnp.int32(behavior.ROTATE_CCW), mu=jnp.float32(1.0))
    held = jax.jit(agent.not_taken)(chosen, np.zeros(2, np.float32))  # the wheels stopped
    assert jax.tree.structure(held) == jax.tree.structure(chosen)
    for a, b in zip(jax.tree.leaves(held), jax.tree.leaves(chosen), strict=True):
        assert (a.shape, a.dtype) == (b.shape, b.dtype)
    assert int(held.action) == behavior.STOP and float(held.mu) == 1.0  # μ(stop | held) = 1
    after, _, info = step(held, obs(-1500), jax.random.PRNGKey(99))
    assert int(info.learned_action) == behavior.STOP and float(info.learned_mu) == 1.0

    # GTD(λ) by hand on the stop: ρ = π(stop)/1 = 0 for both GVFs (they rotate and go forward)
    c = agent.config
    for g, (g_before, g_after) in enumerate(
        zip(held.horde.groups, after.horde.groups, strict=True)
    ):
        name = agent.horde.groups[g].name
        n, m = agent.horde.spec.features[name]
        x = _dense(held.x[name], n)
        x_next = _dense(info.x[name], n)
        w = np.asarray(g_before.learner.w[0], np.float64)
        h = np.asarray(g_before.learner.h[0], np.float64)
        beta = c.beta / m
        # e ← ρ(x + γλe) = 0;  w ← w + α(δe − γ'(1 − λ)(eᵀh)x') = w;  h ← h + β(δe − (xᵀh)x)
        np.testing.assert_array_equal(g_after.learner.e, 0.0)
        np.testing.assert_array_equal(g_after.learner.w, g_before.learner.w)
        np.testing.assert_allclose(g_after.learner.h[0], h - beta * (x @ h) * x, atol=1e-9)
        if name == "trace":  # the rotation GVF: δ = c' + γ' wᵀx' − wᵀx, c' the next current
            assert x @ h != 0  # its h step is not 0 (a skipped step would leave h as it was)
            delta = float(info.signals[0]) + c.rotation_gamma * (w @ x_next) - w @ x
            got = float(info.delta[0] * agent.sign[0])
            np.testing.assert_allclose(got, delta, rtol=1e-5, atol=1e-3)

    # had the rotation been carried out (ρ = 1), the rotation GVF would have learned from it
    learned, _, _ = step(chosen, obs(-1500), jax.random.PRNGKey(99))
    assert not np.array_equal(learned.horde.groups[0].learner.w, held.horde.groups[0].learner.w)
    assert np.any(learned.horde.groups[0].learner.e)


def test_an_unknown_or_foreign_executed_command_is_skipped_not_guessed():
    agent, obs = _agent_and_obs()
    state = agent.init(jax.random.PRNGKey(1), obs(-250))
    step = jax.jit(agent.act)
    for k in range(5):
        state = state._replace(action=jnp.int32(behavior.ROTATE_CCW), mu=jnp.float32(1.0))
        state, _, _ = step(state, obs(-300 - 100 * k), jax.random.PRNGKey(k))
    # the port down (NaN), and a command no action of the five gives (π = 0 for every GVF)
    for command in ([np.nan, np.nan], [0.1, 0.3]):
        held = agent.not_taken(state, np.asarray(command, np.float32))
        assert np.isnan(held.mu)
        after, _, info = step(held, obs(-800), jax.random.PRNGKey(99))
        assert np.isnan(info.learned_mu)
        for g_after, g_before in zip(after.horde.groups, state.horde.groups, strict=True):
            np.testing.assert_array_equal(g_after.learner.w, g_before.learner.w)
            np.testing.assert_array_equal(g_after.learner.h, g_before.learner.h)
            assert not np.any(g_after.learner.e)  # the traces are cut
    # each of the five is found from its wheel speeds as Drive Direct rounds them (1 mm/s)
    for a in range(5):
        sent = np.round(np.asarray(agent.wheels[a]) * 1000) / 1000 + 0.0004
        assert int(agent.not_taken(state, sent).action) == a


def test_robot_configs_take_the_camera_limit_and_refuse_a_bad_one(tmp_path):
    text = (ROOT / "configs" / "robot_create.toml").read_text()
    # two frame periods of a 30 fps webcam
    assert session.parse_config(text).robot.camera_stale_s == 0.067 == RobotConfig().camera_stale_s
    bad = text.replace("camera_stale_s = 0.067", "camera_stale_s = 0.0")
    try:
        session.parse_config(bad, "bad.toml")
    except ValueError as err:
        assert "camera_stale_s" in str(err)
    else:
        raise AssertionError("camera_stale_s = 0 was accepted")
