"""Seed B's agent (`curio.agents.rooms`): decisions every `decision_cycles` cycles, the replay's
transition and its reward computed by hand, the executed action after a hold, one curious update
swapped in without a recompile, and the pre-trained networks read from a `curio rooms` run."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from curio.agents.rooms import (
    LEARNED_FIELDS,
    RoomsAgent,
    RoomsAgentConfig,
    load_pretrained,
    rooms_config,
    run_fov,
)
from curio.models import actions, networks, replay
from curio.models.learner import LearnerConfig
from tests.helpers import ROOT

# small but the networks' own shapes (their convolutions are fixed): 2 cycles a decision, a
# ring of 4, ε = 0 so the choices are the Q-network's
CONFIG = RoomsAgentConfig(
    epsilon=0.0, memories=4, batch=3, decisions_per_update=1, decision_cycles=2, min_memories=1
)
LEARNER = LearnerConfig(code_size=8, members=1)
AGENT = RoomsAgent(CONFIG, LEARNER)
ACT = jax.jit(AGENT.act)
NOT_TAKEN = jax.jit(AGENT.not_taken)
FRAMES = np.random.default_rng(0).integers(0, 256, (8, 64, 64, 1), dtype=np.uint8)


def _obs(t):
    return {"image": FRAMES[t]}


@pytest.fixture(scope="module")
def start():
    return AGENT.init(jax.random.PRNGKey(0), _obs(0))


def _run(state, cycles, *, hold_at=()):
    out = []
    for t in range(cycles):
        state, command, info = ACT(state, _obs(t), jax.random.key(t))
        if t in hold_at:
            state = NOT_TAKEN(state, np.zeros(2, np.float32))
        out.append((state, np.asarray(command), jax.device_get(info)))
    return out


def test_the_shipped_config_reads_and_bad_keys_are_named():
    agent, learner = rooms_config((ROOT / "configs" / "robot_rooms.toml").read_text())
    assert agent == RoomsAgentConfig() and agent.memories == 128  # the paper's replay
    assert learner.code_size == 32 and learner.reward == "error"
    with pytest.raises(ValueError, match=r"f.toml: agent.memories = 0 is out of range"):
        rooms_config("[agent]\nmemories = 0\n", "f.toml")
    with pytest.raises(ValueError, match=r"agent.epsilonn is not a known key"):
        rooms_config("[agent]\nepsilonn = 0.1\n")
    with pytest.raises(ValueError, match=r"learner.reward must be one of"):
        rooms_config('[learner]\nreward = "fun"\n')
    with pytest.raises(ValueError, match=r"min_memories = 9 must be at most agent.memories = 4"):
        rooms_config("[agent]\nmemories = 4\nmin_memories = 9\n")


def test_the_executed_action_is_the_chosen_one_or_the_one_that_gives_the_speeds():
    ex = jax.jit(AGENT.executed_action)
    zero, v = np.zeros(2, np.float32), np.array([0.05, 0.0], np.float32)
    assert int(ex(zero, 2, np.array([0.0, 0.05], np.float32))) == 2  # carried out
    assert int(ex(v, 2, zero)) == 1  # held: (0.05, 0) → (0, 0) is left down
    assert int(ex(zero, 0, zero)) == -1  # held at rest: no action stops from rest
    assert int(ex(zero, -1, zero)) == -1  # no action chosen yet
    top = np.array([0.5, 0.5], np.float32)
    assert int(ex(top, 2, top)) == 2  # at the limit left up and right up both give it


def test_decisions_store_the_transition_and_its_reward_as_the_learner_computes_it(start):
    run = _run(start, 5)
    infos = [i for _, _, i in run]
    assert [bool(i.decision) for i in infos] == [True, False, True, False, True]
    # the first decision has no transition behind it; the second stores cycle 0 → 2
    assert [int(i.memories) for i in infos] == [0, 0, 1, 1, 2]
    a0 = int(infos[0].action)
    v1 = np.asarray(actions.apply_action(jnp.zeros(2), a0))
    np.testing.assert_allclose(run[0][1], v1)  # the command is the speeds after the action
    np.testing.assert_allclose(run[1][1], v1)  # kept until the next decision
    memory = run[2][0].replay
    np.testing.assert_array_equal(memory.data.image[0], FRAMES[0])
    np.testing.assert_array_equal(memory.data.next_image[0], FRAMES[2])
    np.testing.assert_allclose(memory.data.next_speeds[0], v1)
    assert int(memory.data.action[0]) == a0 == int(infos[2].learned_action)
    # rₜ = η/2‖φ(s′) − θ(φ(s), a)‖² by hand from the networks of the start state
    ae, fm, q = AGENT.learner.modules(start.learner)
    s, s2 = networks.to_float(FRAMES[0][None]), networks.to_float(FRAMES[2][None])
    z, z2 = ae.encode(s), ae.encode(s2)
    want = 0.5 * LEARNER.eta * np.sum((z2 - fm(z, jnp.array([a0]), v1[None])[0]) ** 2)
    np.testing.assert_allclose(infos[2].reward, want, rtol=1e-5)
    assert np.isnan(infos[1].reward) and np.isnan(infos[0].reward)
    # ε = 0: the action is argmax Q(s, v, ·) of that cycle's frame and speeds
    q2 = q(s2, v1[None])[0]
    np.testing.assert_allclose(infos[2].q, q2, rtol=1e-5)
    assert int(infos[2].action) == int(np.argmax(q2))
    assert int(infos[4].decisions) == 3


def test_a_held_cycle_is_learned_as_the_stop_the_wheels_did_or_skipped(start):
    # held after the first decision: the wheels stopped, and from rest no action stops
    run = _run(start, 3, hold_at=(0,))
    np.testing.assert_array_equal(run[0][0].speeds, [0.0, 0.0])
    np.testing.assert_array_equal(run[1][1], [0.0, 0.0])  # the agent now sends the stop
    info = run[2][2]
    assert bool(info.held) and int(info.learned_action) == -1 and np.isnan(info.reward)
    assert int(info.memories) == 0  # skipped, not learned as the action it chose
    # the port down (NaN): the speeds stay what was sent, and the transition is skipped
    state = NOT_TAKEN(run[0][0], np.full(2, np.nan, np.float32))
    assert bool(state.lost)
    state, _, info = ACT(state, _obs(1), jax.random.key(1))
    state, _, info = ACT(state, _obs(2), jax.random.key(2))
    assert bool(info.held) and int(info.memories) == 0 and not bool(state.lost)


def test_one_update_changes_the_networks_and_swaps_in_without_a_recompile(start):
    state = _run(start, 5)[-1][0]
    assert AGENT.ready(state, 0) and not AGENT.ready(state, 5)
    learned, info = jax.jit(AGENT.learn)(
        state, AGENT.sample(state, jax.random.key(7)), jax.random.key(8)
    )
    assert np.isfinite(info.q_loss) and int(learned.learner.step) == 1
    before = jax.tree.leaves(state.learner.q)
    after = jax.tree.leaves(learned.learner.q)
    assert any(not np.array_equal(a, b) for a, b in zip(before, after, strict=True))
    # the acting state moved on meanwhile: its replay and speeds stay, the networks are new
    acting = _run(state, 1)[-1][0]
    swapped = AGENT.swap(acting, learned)
    assert swapped.replay is acting.replay and swapped.speeds is acting.speeds
    assert swapped.learner.reward_std is acting.learner.reward_std
    assert all(a is b for a, b in zip(jax.tree.leaves(swapped.learner.q), after, strict=True))
    compiled = ACT._cache_size()
    ACT(swapped, _obs(3), jax.random.key(3))
    assert ACT._cache_size() == compiled
    # a learner process (`curio.robot.learner`) is sent `for_learner`, keeps its own networks
    # and sends back `learned`: the same two states, by another road
    part, back = AGENT.for_learner(state), AGENT.learned(learned)
    assert all(getattr(part.learner, f) is None for f in LEARNED_FIELDS)
    assert part.replay is state.replay and part.learner.reward_std is state.learner.reward_std
    assert back.replay is None and back.learner.reward_std is None
    assert len(jax.tree.leaves(part)) + len(jax.tree.leaves(back)) == len(jax.tree.leaves(state))
    pairs = (
        (AGENT.swap(part, learned), AGENT.swap(state, learned)),
        (AGENT.swap(acting, back), swapped),
    )
    for a, b in pairs:
        assert jax.tree.structure(a) == jax.tree.structure(b)
        assert all(x is y for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_the_pretrained_networks_are_read_from_a_rooms_run(tmp_path, start):
    from curio.agents.checkpoint import Checkpointer

    run = tmp_path / "rooms"
    run.mkdir()
    (run / "config.toml").write_text(
        "seed = 0\n[world]\nspeed_step = 0.05\nmax_speed = 0.5\n"
        '[learner]\ncode_size = 8\nmembers = 1\nreward = "error"\n'
    )
    with pytest.raises(ValueError, match="not a `curio rooms` run directory"):
        load_pretrained(run)
    with Checkpointer(run / "checkpoints", max_to_keep=None) as ckpt:
        ckpt.save(0, {"model": start.learner.model, "q": start.learner.q})
    config, nets, fov = load_pretrained(run)
    assert config == LEARNER
    assert fov is None  # the run's [world] leaves the camera at the world's default
    agent = RoomsAgent(CONFIG, config, pretrained=nets)
    state = agent.init(jax.random.PRNGKey(5), _obs(0))  # another key: the networks are the run's
    for got, want in zip(
        jax.tree.leaves(state.learner.q), jax.tree.leaves(start.learner.q), strict=True
    ):
        np.testing.assert_array_equal(got, want)
    for got, want in zip(
        jax.tree.leaves(state.learner.target_q), jax.tree.leaves(start.learner.q), strict=True
    ):
        np.testing.assert_array_equal(got, want)


def test_a_frame_of_another_shape_is_refused_with_what_is_needed(start):
    with pytest.raises(ValueError, match=r"64×64 grey frames.*got \[120, 160, 3\]"):
        AGENT.act(start, {"image": np.zeros((120, 160, 3), np.uint8)}, jax.random.key(0))
    _ = replay  # the ring's layout is `curio.models.replay`'s


def test_the_runs_field_of_view_is_read_and_checked(tmp_path):
    # the fake Create's rooms camera takes it, so pre-trained networks see what they learned from
    (tmp_path / "config.toml").write_text("[world]\nfov = 2.094\n")
    assert run_fov(tmp_path) == pytest.approx(2.094)
    (tmp_path / "config.toml").write_text("[world]\ndt = 0.03\n")
    assert run_fov(tmp_path) is None
    for bad in ("4.0", "0", "true", '"wide"'):
        (tmp_path / "config.toml").write_text(f"[world]\nfov = {bad}\n")
        with pytest.raises(ValueError, match=r"\[world\] fov must be a number in \(0, π\)"):
            run_fov(tmp_path)
    with pytest.raises(ValueError, match="cannot read the config"):
        run_fov(tmp_path / "missing")


def test_a_cycle_handed_the_acting_view_equals_one_handed_the_whole_state(start):
    # the robot hands the jitted cycle `acting(state)` (`make_step(view=...)`): the same
    # change, command and info, from fewer arrays, at a decision and between decisions
    assert AGENT.acting(start).learner.q_opt is None
    cycle = jax.jit(AGENT.cycle)
    whole, view = cycle, lambda s, o, k: cycle(AGENT.acting(s), o, k)  # the view outside the jit
    assert len(jax.tree.leaves(AGENT.acting(start))) < len(jax.tree.leaves(start))
    state = start
    for t in range(2 * CONFIG.decision_cycles):
        got = view(state, _obs(t), jax.random.key(t))
        want = whole(state, _obs(t), jax.random.key(t))
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_array_equal(a, b)
        state = AGENT.advance(state, want[0])
    assert int(state.decisions) == 2


def test_a_cycle_and_the_learner_write_disjoint_fields_that_cover_the_learner_state():
    from curio.agents import rooms as rooms_agent
    from curio.models.learner import LearnerState

    cycle, learned = set(rooms_agent.CYCLE_LEARNER_FIELDS), set(rooms_agent.LEARNED_FIELDS)
    assert cycle | learned == set(LearnerState._fields) and not cycle & learned
    # a RoomsChange is the cycle's own fields of RoomsState and the learner's cycle fields
    change = set(rooms_agent.RoomsChange._fields)
    assert cycle <= change and change - cycle <= set(rooms_agent.RoomsState._fields) - {"learner"}
    # acting leaves out only fields the learner thread owns, which swap brings in
    state = AGENT.init(jax.random.key(0), _obs(0))
    acting = AGENT.acting(state).learner
    dropped = {f for f in LearnerState._fields if getattr(acting, f) is None}
    assert dropped and dropped <= learned
    assert all(getattr(state.learner, f) is not None for f in dropped)
