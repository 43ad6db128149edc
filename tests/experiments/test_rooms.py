"""Seed B's rooms experiment: config, demonstrations, the demonstrator, statistics, end to end.

`CURIO_SLOW=1` adds the imitation check at the shipped config's sizes (16 worlds of 120 s, 2
held out, 14,000 memories, the config's updates), ≥ 90 % on each of three seeds.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from curio import cli
from curio.agents.checkpoint import Checkpointer
from curio.experiments import rooms
from curio.models import LearnerConfig, LearnerState, TrainInfo, actions, replay
from curio.models import reward as reward_lib
from tests.helpers import long_form

# The checks that train networks or drive worlds for long (each a compile of tens of seconds
# on CI's 2 cores) run under `make test-slow`; CI runs the rest and the tiny end-to-end run,
# which goes through every phase once.

CONFIG = pathlib.Path(__file__).parents[2] / "configs" / "curious_rooms.toml"

TINY = """
seed = 3
[demo]
worlds = 4
seconds = 6.0
[pretrain]
memories = 400
imitation_updates = 10
model_updates = 10
test_every = 5
test_fraction = 0.25
dagger_rounds = 1
dagger_seconds = 0.6
dagger_updates = 3
[curiosity]
updates = 8
worlds = 2
memories = 16
chunk = 4
reset_every = 4
decisions_per_update = 5
[learner]
code_size = 8
members = 2
[evaluation]
runs = 2
seconds = 2.4
policies = ["random", "demonstrator", "imitation", "imitation_curiosity"]
"""


def _write(tmp_path, text, name="c.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --- config ---------------------------------------------------------------------------------------


def test_the_shipped_config_loads_with_the_papers_numbers():
    config = rooms.load_config(CONFIG)
    assert config.pretrain.memories == 15000 and config.pretrain.batch == 32
    assert config.pretrain.imitation_updates == 8000 and config.curiosity.memories == 128
    assert config.learner.code_size == 32 and config.evaluation.runs == 16
    assert config.dream_learner().dream_horizon > 0 and config.dream_learner().members >= 2
    assert set(config.evaluation.policies) == set(rooms.POLICIES)
    # the paper's 1,600 epochs with a reset every 100: 16 runs from the start, each as long as
    # an evaluation run
    assert config.curiosity.updates == 1600 and config.curiosity.reset_every == 100
    assert config.curiosity.runs == 16
    assert config.curiosity.run_decisions == config.world.decisions(config.evaluation.seconds)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[demo]\nwrold = 3\n", r"demo\.wrold is not a known key"),
        ("[pretrain]\nbatch = 0\n", r"pretrain\.batch = 0 is out of range"),
        ("[learner]\ngamma = 'high'\n", r"learner\.gamma must be a number"),
        ("[evaluation]\npolicies = ['random', 'lazy']\n", r"unknown policy 'lazy'"),
        ("[dream]\nmembers = 1\n", r"dream\.members must be at least 2"),
        ("[extra]\n", r"unknown section or key 'extra'"),
        ("[learner]\nspeed_step = 0.1\n", r"learner\.speed_step and max_speed must equal"),
        ("[evaluation]\npolicies = ['imitation']\n", r"policies must include 'random'"),
        ("[demo]\nreactive = true\n", r"world\.fov must be at least 2\.094"),
    ],
)
def test_bad_configs_name_the_file_and_key(tmp_path, text, match):
    path = _write(tmp_path, text)
    with pytest.raises(ValueError, match=match) as err:
        rooms.load_config(path)
    assert str(path) in str(err.value)


# --- demonstrations -----------------------------------------------------------------------------


def test_demonstrations_round_trip_with_speeds_replayed(tmp_path):
    images = np.random.default_rng(0).integers(0, 255, (5, 64, 64, 1), dtype=np.uint8)
    actions = np.array([0, 0, 2, 1, 3])
    rooms.save_demonstrations(tmp_path / "d.npz", images, actions)
    batch = rooms.load_demonstrations(tmp_path / "d.npz")
    assert batch.action.tolist() == [0, 0, 2, 1]
    np.testing.assert_array_equal(batch.next_image, images[1:])
    np.testing.assert_allclose(batch.speeds, [[0, 0], [0.05, 0], [0.1, 0], [0.1, 0.05]], atol=1e-6)
    np.testing.assert_allclose(batch.next_speeds[-1], [0.05, 0.05], atol=1e-6)


@pytest.mark.parametrize(
    ("arrays", "match"),
    [
        ({"images": np.zeros((3, 64, 64, 1), np.uint8)}, "no 'actions' array"),
        ({"images": np.zeros((3, 32, 32, 1), np.uint8), "actions": np.zeros(3)}, "images must be"),
        ({"images": np.zeros((3, 64, 64, 1), np.uint8), "actions": np.zeros(2, int)}, "actions"),
        ({"images": np.zeros((3, 64, 64, 1), np.uint8), "actions": np.array([0, 4, 1])}, "0..3"),
        ({"images": np.zeros((1, 64, 64, 1), np.uint8), "actions": np.zeros(1, int)}, "2 frames"),
    ],
)
def test_bad_demonstrations_are_refused(tmp_path, arrays, match):
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match=match):
        rooms.load_demonstrations(tmp_path / "bad.npz")


def test_keyboard_teleop_records_what_it_was_told(tmp_path):
    shown = []
    n = rooms.teleop(
        tmp_path / "t.npz", keys="qqe?ad x q", show=lambda f, text: shown.append(f.shape)
    )
    assert n == 5 and shown == [(64, 64, 1)] * 5  # '?' and ' ' are not keys; 'x' stops
    batch = rooms.load_demonstrations(tmp_path / "t.npz")
    assert batch.action.tolist() == [0, 0, 2, 1]
    assert float(batch.next_speeds[-1, 0]) == pytest.approx(0.05)


# --- the demonstrator and the statistics --------------------------------------------------------


@long_form
def test_the_scripted_explorer_enters_most_rooms_and_random_does_not():
    config = rooms.with_world_speeds(
        rooms.RoomsConfig(
            learner=LearnerConfig(code_size=8),
            evaluation=rooms.EvalConfig(runs=4, seconds=240.0, epsilon=0.0),
        )
    )
    phases = rooms.make_setup(config)
    q = phases.learner.init(jax.random.PRNGKey(0)).q
    demo, poses = rooms.evaluate(jax.random.PRNGKey(1), q, setup=phases, kind="demonstrator")
    rand, _ = rooms.evaluate(jax.random.PRNGKey(1), q, setup=phases, kind="random")
    assert poses.shape == (2000, 4, 2)
    assert np.sum(demo, axis=-1).min() >= 6
    assert np.sum(rand, axis=-1).mean() < 3


@functools.cache
def _phases(config: rooms.RoomsConfig) -> rooms.Setup:
    """One `Setup` per config (building its learners takes seconds): tests share TINY's."""
    return rooms.make_setup(config)


def _reactive_config():
    """The shipped demonstrator's settings, 2 worlds with slips half the time, 2 runs."""
    return rooms.with_world_speeds(
        rooms.RoomsConfig(
            world=rooms.WorldConfig(fov=2.094),
            demo=rooms.DemoConfig(reactive=True, turn_speed=0.2, worlds=2, noise=0.5),
            learner=LearnerConfig(code_size=8),
            evaluation=rooms.EvalConfig(runs=2, seconds=240.0, epsilon=0.05),
        )
    )


def test_the_wall_follower_acts_on_the_depths_by_hand():
    camera = rooms.WorldConfig(fov=2.094).camera()
    offsets = rooms.column_offsets(camera)
    deg = np.degrees(offsets)
    assert deg[0] == pytest.approx(-deg[-1]) and deg[0] > 59  # the left edge at about +60°

    def action(lateral_left, front, speeds):
        # a wall parallel to the heading at `lateral_left` on the left, one across the path
        # `front` ahead; depth of each column = the nearer of the two along its ray
        s, c = np.sin(offsets), np.cos(offsets)
        to_left = np.where(s > 1e-3, lateral_left / np.maximum(s, 1e-3), 1e3)
        to_front = np.where(c > 1e-3, front / np.maximum(c, 1e-3), 1e3)
        depth = jnp.asarray(np.minimum(to_left, to_front), jnp.float32)
        return int(rooms.explorer_action(depth, jnp.asarray(speeds, jnp.float32), offsets))

    # goals in speed steps of 0.05 m/s: cruise (6, 6), turn (4, −4), steer (4, 8) or (8, 4),
    # arc (4, 8); the action moves the wheel farther from its goal (the left on a tie)
    cruise = [0.3, 0.3]
    # a wall 0.3 m ahead: turn clockwise on the spot; the right wheel is 10 steps off
    assert action(0.6, 0.3, cruise) == 3
    # the wall at the set distance and nothing ahead: at the goal, the cycle's first step
    assert action(0.6, 20.0, cruise) == 0
    # too far from the wall (0.8 m): steer left, towards (4, 8): the left wheel down first
    assert action(0.8, 20.0, cruise) == 1 and action(0.8, 20.0, [0.2, 0.3]) == 2
    # too close (0.4 m): steer right, towards (8, 4)
    assert action(0.4, 20.0, cruise) == 0 and action(0.4, 20.0, [0.4, 0.3]) == 3
    # an opening on the left (1.5 m): round it, towards (4, 8)
    assert action(1.5, 20.0, [0.2, 0.3]) == 2 and action(1.5, 20.0, [0.2, 0.4]) == 0
    # 0.5 m ahead: clear enough to drive on (the wall ahead, seen 40° left at 0.42 m lateral,
    # reads as the left wall too near: it steers right, the left wheel up), but not clear
    # enough to end a turn on the spot under way
    assert action(0.6, 0.5, [0.2, 0.0]) == 0
    assert action(0.6, 0.5, [0.2, -0.05]) == 3
    assert action(0.6, 0.7, [0.2, -0.05]) == 2


def test_the_wall_follower_enters_every_room_by_what_it_sees():
    phases = _phases(_reactive_config())
    q = phases.learner.init(jax.random.PRNGKey(0)).q
    demo, _ = rooms.evaluate(jax.random.PRNGKey(1), q, setup=phases, kind="demonstrator")
    # 240 s from the start with ε = 0.05: every room (5 in some runs of the 16 measured)
    assert np.sum(demo, axis=-1).min() >= 5


@long_form
def test_demonstrations_with_noise_record_the_demonstrators_action_not_the_slip():
    phases = _phases(_reactive_config())
    batch, _ = rooms.collect_demonstrations(jax.random.PRNGKey(0), phases, 30)
    # replay the executed actions: where the speeds moved otherwise than the label says, the
    # action executed was a slip, and the label is still the follower's action at that state
    label = jax.jit(jax.vmap(functools.partial(rooms.demo_action, phases)))
    zeros = rooms.DemoState(*(jnp.zeros(2, jnp.int32),) * 3)
    slips = 0
    for t in range(30):
        image_speeds = batch.speeds[:, t]
        executed = batch.next_speeds[:, t]
        labelled = np.asarray(
            actions.apply_action(image_speeds, batch.action[:, t], step=0.05, max_speed=0.5)
        )
        slips += int(np.sum(np.any(np.abs(labelled - np.asarray(executed)) > 1e-6, axis=-1)))
    assert slips > 5
    # and the label at a state is the follower's: check the first decision of each world
    env = phases.env_random
    states = jax.vmap(env.reset)(jax.random.split(jax.random.split(jax.random.PRNGKey(0))[0], 2))
    a, _ = label(states.pipeline_state.pose, jnp.zeros((2, 2)), zeros)
    assert a.tolist() == batch.action[:, 0].tolist()


def test_the_exact_binomial_test_and_the_papers_z_sit_side_by_side():
    from scipy import stats

    # 76 of 96 rooms (the paper's count) against p = 0.5, by hand: P(X ≥ 76)
    exact = sum(math.comb(96, k) for k in range(76, 97)) / 2**96
    assert rooms.binomial_test(76, 96, 0.5) == pytest.approx(exact, rel=1e-9)
    entry = rooms.rooms_entry(np.array([5, 4, 6, 4]), 2 / 96)
    assert entry["p_value_vs_random"] == pytest.approx(stats.binom.sf(18, 24, 2 / 96))
    assert entry["z_vs_half"] == pytest.approx(rooms.z_test(19, 24, 0.5)[0])
    assert entry["p_z_vs_random"] == pytest.approx(rooms.z_test(19, 24, 2 / 96)[1])
    assert entry["sd"] == pytest.approx(np.std([5, 4, 6, 4], ddof=1)) and entry["sd_ddof"] == 1
    # random entering none: any room is beyond chance, and none is not
    assert rooms.binomial_test(1, 96, 0.0) == 0.0 and rooms.binomial_test(0, 96, 0.0) == 1.0


def test_z_test():
    z, p = rooms.z_test(76, 96, 0.5)
    assert z == pytest.approx((76 / 96 - 0.5) / math.sqrt(0.25 / 96))
    assert p == pytest.approx(0.5 * math.erfc(z / math.sqrt(2)))
    assert rooms.z_test(48, 96, 0.5) == (0.0, 0.5)
    assert rooms.z_test(3, 96, 0.0) == (math.inf, 0.0)
    assert rooms.z_test(0, 96, 0.0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="trials"):
        rooms.z_test(0, 0, 0.5)


def test_a_curious_phase_too_short_for_a_run_reports_no_runs_and_still_plots(tmp_path):
    # reset_every beyond the updates: no run of the curious phase ends, so none is counted
    config = rooms.load_config(_write(tmp_path, TINY))
    config = dataclasses.replace(
        config, curiosity=dataclasses.replace(config.curiosity, reset_every=9)
    )
    per_world = np.zeros((config.curiosity.updates, config.curiosity.worlds), int)
    assert rooms.runs_rooms(per_world, config.curiosity.reset_every).size == 0
    entry = rooms.rooms_entry(rooms.runs_rooms(per_world, 9), 0.1)
    assert entry["runs"] == 0 and entry["mean"] is None and entry["p_value_vs_random"] is None
    counted = rooms.rooms_entry(np.array([0, 2, 1]), 0.1)
    assert counted["mean"] == 1.0 and counted["per_run"] == [0, 2, 1]
    assert counted["rate"] == pytest.approx(3 / 18) and 0 < counted["p_value_vs_random"] < 1
    assert rooms.rooms_entry(np.array([0, 2, 1]), None)["p_value_vs_random"] is None
    metrics = {
        "rooms": {"random": counted, "imitation_curiosity": counted},
        "rooms_while_learning": {"imitation_curiosity": entry},
        "rooms_while_learning_seconds": 1.2,
    }
    rooms.rooms_plot(tmp_path, config, metrics)
    assert (tmp_path / "rooms.png").stat().st_size > 1000


def test_the_demonstrator_finishes_a_correction_it_started():
    # waypoint 0 is (2, 0) and the robot at (1, 0): a heading of −θₑ is a heading error of θₑ
    def mode(err_degrees, current):
        pose = jnp.array([1.0, 0.0, -np.deg2rad(err_degrees)], jnp.float32)
        plan = rooms.DemoState(waypoint=jnp.int32(0), patience=jnp.int32(0), mode=current)
        _, plan = rooms.demonstrator_action(pose, jnp.array([0.3, 0.3]), plan)
        return int(plan.mode)

    # between 2° and 8° it goes on with what it is doing: steering on, straight straight
    assert [mode(5.0, m) for m in (0, 1, -1, 2)] == [0, 1, 0, 1]
    assert mode(-5.0, -1) == -1 and mode(1.0, 1) == 0
    assert mode(12.0, 0) == 1 and mode(-12.0, 0) == -1
    # spinning beyond 20° and on down to 10°, steering below
    assert mode(25.0, 0) == 2 and mode(-25.0, 1) == -2
    assert mode(15.0, 2) == 2 and mode(15.0, 0) == 1 and mode(5.0, 2) == 1


@long_form
def test_the_demonstrator_starts_at_the_nearest_door_and_never_gives_up():
    poses = jnp.array([[0.5, 0.0, 0.0], [5.0, 0.3, 2.0], [11.5, -0.2, -1.0]], jnp.float32)
    assert rooms.demonstrator_start(poses).waypoint.tolist() == [0, 7, 14]
    config = rooms.with_world_speeds(rooms.RoomsConfig(learner=LearnerConfig(code_size=8)))
    phases = rooms.make_setup(config)
    env = phases.env_random

    @jax.jit
    def drive(key):
        states = jax.vmap(env.reset)(jax.random.split(key, 6))
        plan = rooms.demonstrator_start(states.pipeline_state.pose)

        def body(carry, _):
            states, speeds, plan = carry
            a, plan = jax.vmap(functools.partial(rooms.demo_action, phases))(
                states.pipeline_state.pose, speeds, plan
            )
            states, speeds = jax.vmap(
                lambda s, v, x: rooms.take_action(phases.config.world, env, s, v, x)
            )(states, speeds, a)
            return (states, speeds, plan), (states.obs["bump"].any(-1), plan.patience)

        carry = (states, jnp.zeros((6, 2)), plan)
        (states, _, _), (bump, patience) = jax.lax.scan(body, carry, None, length=1000)
        return states.pipeline_state.rooms_entered, bump, patience

    entered, bump, patience = drive(jax.random.PRNGKey(5))
    # 120 s from random poses in the corridor: no wall touched, every waypoint reached
    assert not np.any(bump) and np.max(patience) < rooms.PATIENCE
    assert np.sum(entered, axis=-1).min() >= 3


@long_form
def test_dagger_labels_the_states_the_policy_drives_to_with_the_demonstrators_actions():
    config = rooms.with_world_speeds(
        rooms.RoomsConfig(
            demo=rooms.DemoConfig(worlds=2),
            pretrain=rooms.PretrainConfig(dagger_epsilon=0.5),
            learner=LearnerConfig(code_size=8),
        )
    )
    phases = rooms.make_setup(config)
    key = jax.random.PRNGKey(3)
    batch, taken = rooms.relabel(key, phases.learner.init(jax.random.PRNGKey(0)).q, phases, 40)
    assert batch.action.shape == taken.shape == (80,) and np.any(batch.action != taken)

    # drive the same worlds with the actions taken: the demonstrator, following the poses,
    # names the labels, and the frames are the ones it saw
    env = phases.env_random
    states = jax.vmap(env.reset)(jax.random.split(jax.random.split(key)[0], 2))
    plan = rooms.demonstrator_start(states.pipeline_state.pose)
    speeds = jnp.zeros((2, 2))
    label = jax.jit(jax.vmap(functools.partial(rooms.demo_action, phases)))
    act = jax.jit(jax.vmap(lambda s, v, x: rooms.take_action(phases.config.world, env, s, v, x)))
    labels, images = [], []
    for t in range(40):
        a, plan = label(states.pipeline_state.pose, speeds, plan)
        labels.append(a)
        images.append(states.obs["image"])
        states, speeds = act(states, speeds, taken.reshape(2, 40)[:, t])
    np.testing.assert_array_equal(batch.action.reshape(2, 40), np.stack(labels, axis=1))
    np.testing.assert_array_equal(batch.image.reshape(2, 40, 64, 64, 1), np.stack(images, 1))


class _StubLearner:
    """What `curious_chunk` asks of a learner, without networks: Q ≡ 0 (so ε = 1 acts at
    random anyway), a reward that tells transitions apart, the real running std, no training."""

    def q_values(self, q_params, image, speeds):
        return jnp.zeros((image.shape[0], 4))

    def reward(self, model_params, batch):
        frames = jnp.mean(batch.next_image.astype(jnp.float32), axis=(1, 2, 3))
        return frames + 10.0 * batch.next_speeds[:, 0] + 100.0 * batch.action

    def online_reward(self, state, batch):
        return self.reward(None, batch)

    def remember(self, state, batch):
        return state

    def forget(self, state, reset):
        return state

    def observe(self, state, reward):
        return state._replace(
            reward_std=reward_lib.running_std_update(state.reward_std, reward, 0.9)
        )

    def train_step(self, state, batch, key):
        zero = jnp.float32(0.0)
        return state, TrainInfo(zero, zero, zero, zero, zero)


@pytest.mark.parametrize(
    ("per_update", "reset_every"), [pytest.param(1, 6, marks=long_form), (3, 2)]
)
def test_the_curious_phase_keeps_the_real_successor_at_a_reset_and_rewards_what_was_taken(
    tmp_path, per_update, reset_every
):
    config = rooms.with_world_speeds(rooms.load_config(_write(tmp_path, TINY)))
    # 2 worlds; a reset after 6 decisions, in updates of 1 or 3 decisions; room for them all
    cc = dataclasses.replace(
        config.curiosity, decisions_per_update=per_update, reset_every=reset_every, memories=32
    )
    phases = _phases(dataclasses.replace(config, curiosity=cc))
    env, learner = phases.env_fixed, _StubLearner()
    zero = jnp.zeros(())
    start = LearnerState(
        zero, zero, zero, zero, zero, reward_lib.running_std_init(cc.worlds), jnp.int32(0)
    )
    fresh = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(1), cc.worlds))
    chunk = functools.partial(rooms.curious_chunk, setup=phases, learner=learner)
    carry = (start, replay.init(cc.memories), fresh, jnp.zeros((cc.worlds, 2)))
    carry, (_, online, entered) = chunk(jax.random.PRNGKey(2), carry, 0, fresh, reset_every)
    assert entered.shape == (reset_every, cc.worlds)
    # the update after which the worlds were reset started the return afresh
    np.testing.assert_array_equal(carry[0].reward_std.ret, 0.0)
    carry, (_, online_after, _) = chunk(jax.random.PRNGKey(2), carry, reset_every, fresh, 1)
    n, w = cc.run_decisions, cc.worlds  # 6 decisions to the reset, then one more update
    stored = (n + per_update) * w
    assert int(carry[1].size) == stored
    memory = jax.tree.map(lambda x: x[:stored].reshape(-1, w, *x.shape[1:]), carry[1].data)

    # replaying the actions taken from the start: the transition stored at the reset holds the
    # frame and speeds its action led to, and the next decision starts from the start at rest
    act = jax.jit(jax.vmap(lambda s, v, x: rooms.take_action(phases.config.world, env, s, v, x)))
    states, speeds = fresh, jnp.zeros((w, 2))
    for t in range(n):
        np.testing.assert_array_equal(memory.image[t], states.obs["image"])
        np.testing.assert_array_equal(memory.speeds[t], speeds)
        states, speeds = act(states, speeds, memory.action[t])
        np.testing.assert_array_equal(memory.next_image[t], states.obs["image"])
        np.testing.assert_array_equal(memory.next_speeds[t], speeds)
    assert np.any(memory.next_image[n - 1] != fresh.obs["image"])  # it had moved
    np.testing.assert_array_equal(memory.image[n], fresh.obs["image"])
    np.testing.assert_array_equal(memory.speeds[n], 0.0)
    # the on-line reward (the one the running std follows) is that of the transitions just
    # taken: an update's is the mean of its decisions'
    per_step = jax.vmap(lambda b: jnp.mean(learner.reward(None, b)))(memory)
    per_update_mean = np.asarray(per_step).reshape(-1, per_update).mean(1)
    np.testing.assert_allclose([*online, *online_after], per_update_mean, rtol=1e-6)


def test_rooms_entered_while_learning_are_counted_once_per_run_before_its_reset():
    # 2 worlds, a reset after every 3 updates; the counts only grow within a run
    per_world = np.array([[0, 1], [1, 1], [2, 3], [0, 0], [0, 1], [1, 1], [1, 0]])
    np.testing.assert_array_equal(rooms.runs_rooms(per_world, 3), [2, 3, 1, 1])


def _imitation_agreement(seed, updates, *, worlds=None, seconds=None):
    """Held-out agreement of imitation at the shipped config's sizes (or smaller ones).

    The demonstrations' key, the Q-network's initialisation and the minibatches come from
    `seed`. As in `rooms.run`: `test_fraction` of the worlds held out, the rest in a replay of
    `memories`, `updates` minibatches of `batch`. Returns (agreement, the majority action's
    share of the held-out states).
    """
    shipped = rooms.load_config(CONFIG)
    demo = dataclasses.replace(
        shipped.demo, worlds=worlds or shipped.demo.worlds, seconds=seconds or shipped.demo.seconds
    )
    config = rooms.with_world_speeds(
        dataclasses.replace(shipped, demo=demo, learner=LearnerConfig(code_size=8))
    )
    phases = rooms.make_setup(config)
    k_demo, k_init, k_imit = jax.random.split(jax.random.PRNGKey(seed), 3)
    batch, _ = rooms.collect_demonstrations(k_demo, phases, config.world.decisions(demo.seconds))
    held_out, train = rooms.split_demo(phases, batch)
    memory = replay.add(replay.init(config.pretrain.memories), train)
    state = phases.learner.init(k_init)
    state, _ = rooms.imitation_updates(
        k_imit, state, memory, learner=phases.learner, steps=updates, batch=config.pretrain.batch
    )
    majority = np.bincount(np.asarray(held_out.action)).max() / len(held_out.action)
    return rooms.agreement(phases.learner, state.q, held_out), majority


@long_form
def test_imitation_learns_the_demonstrator_short():
    agreement, majority = _imitation_agreement(0, 300, worlds=6, seconds=24.0)
    assert agreement > majority + 0.25  # 0.68 and 0.63 for seeds 0 and 1; 0.32 untrained


@pytest.mark.skipif(not os.environ.get("CURIO_SLOW"), reason="set CURIO_SLOW=1 (minutes)")
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_imitation_agrees_with_the_demonstrator_on_90_percent_of_held_out_states(seed):
    updates = rooms.load_config(CONFIG).pretrain.imitation_updates
    agreement, _ = _imitation_agreement(seed, updates)
    print(f"seed {seed}, {updates} updates: held-out agreement {agreement:.4f}")  # -rA shows it
    assert agreement >= 0.9


# --- end to end ---------------------------------------------------------------------------------


def test_end_to_end_on_a_tiny_config(tmp_path, capsys):
    config_path = _write(tmp_path, TINY)
    out = tmp_path / "run"
    assert cli.main(["rooms", "--config", str(config_path), "--out", str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    # the summary gives both counts: the curious policy's own runs beside its evaluation
    lines = capsys.readouterr().out.splitlines()
    printed = {ln.split()[0]: ln for ln in lines if ln.split() and ln.split()[0] in rooms.POLICIES}
    learning = metrics["rooms_while_learning"]["imitation_curiosity"]
    assert f"{learning['mean']:5.2f} ± {learning['sd']:4.2f} (p " in printed["imitation_curiosity"]
    assert printed["imitation"].count("±") == 1
    for policy in ("random", "demonstrator", "imitation", "imitation_curiosity"):
        m = metrics["rooms"][policy]
        assert set(m) >= {"mean", "sd", "runs", "p_value_vs_random"} and m["runs"] == 2
        assert 0 <= m["mean"] <= 6 and 0 <= m["p_value_vs_random"] <= 1
    for key in (
        "imitation_loss",
        "ae_train_loss",
        "ae_test_loss",
        "imitation_curiosity_q_loss",
        "imitation_curiosity_prediction_error",
    ):
        assert np.isfinite(metrics["final"][key])
    for name in (
        "fig4_imitation_loss",
        "fig5_autoencoder_loss",
        "fig6_q_loss",
        "fig7_prediction_error",
        "rooms",
        "trajectories",
    ):
        assert (out / f"{name}.png").stat().st_size > 1000
    assert (out / "config.toml").read_text() == TINY
    curves = np.load(out / "curves.npz")
    # 10 imitation updates, then one DAgger round of 3
    assert curves["imitation_loss"].shape == (13,) and curves["ae_train"].shape == (10,)
    assert len(metrics["final"]["dagger_on_policy_agreement"]) == 1
    assert curves["imitation_curiosity_q_loss"].shape == (8,)  # per update
    # the curious phase's own runs: 2 worlds × 8 updates / reset every 4 = 4 runs, each 20
    # decisions (2.4 s), as long as an evaluation run, so tested against random's rate
    learning = metrics["rooms_while_learning"]["imitation_curiosity"]
    assert learning["runs"] == 4 and len(learning["per_run"]) == 4
    assert 0 <= learning["p_value_vs_random"] <= 1
    assert metrics["rooms_while_learning_seconds"] == pytest.approx(2.4)
    assert curves["rooms_while_learning_imitation_curiosity"].shape == (4,)

    # the checkpoints restore identical models
    config = rooms.with_world_speeds(rooms.load_config(config_path))
    phases = _phases(config)
    fresh = phases.learner.init(jax.random.PRNGKey(9))
    like = {"model": fresh.model, "q": fresh.q}
    with Checkpointer(out / "checkpoints") as ckpt:
        assert ckpt.latest_step() == 1
        pre = ckpt.restore(0, like=like)
        final = ckpt.restore(1, like={"imitation": like, "imitation_curiosity": like})
    images = jnp.asarray(np.random.default_rng(0).integers(0, 255, (3, 64, 64, 1), np.uint8))
    speeds = jnp.zeros((3, 2))
    assert not np.allclose(
        phases.learner.q_values(pre["q"], images, speeds),
        phases.learner.q_values(final["imitation_curiosity"]["q"], images, speeds),
    )
    np.testing.assert_array_equal(
        phases.learner.q_values(pre["q"], images, speeds),
        phases.learner.q_values(final["imitation"]["q"], images, speeds),
    )

    # a used directory is refused and nothing in it is lost
    before = (out / "metrics.json").read_bytes()
    capsys.readouterr()
    assert cli.main(["rooms", "--config", str(config_path), "--out", str(out), "--quiet"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "metrics.json").read_bytes() == before
    bad = _write(tmp_path, "[pretrain]\nbatch = -1\n", "bad.toml")
    assert cli.main(["rooms", "--config", str(bad), "--out", str(tmp_path / "r2")]) == 2
    assert not (tmp_path / "r2").exists()
