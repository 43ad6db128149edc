"""DQfD's large-margin loss kept in seed B's curious phase (`[curiosity] imitation_weight`).

The loss by hand on a tiny batch, the curious step with λ = 0 being today's step operation for
operation, λ > 0 reaching only the Q-network, `curious_update` handing the demonstrations to the
learner only when λ > 0, and bad keys refused with the file, the key and the range.
"""

from __future__ import annotations

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from curio.experiments import rooms
from curio.models import Learner, LearnerConfig, LearnerState, TrainInfo, replay
from curio.models import reward as reward_lib
from curio.models.imitation import margin_loss
from tests.helpers import long_form

SHIPPED = pathlib.Path(__file__).parents[2] / "configs" / "curious_rooms.toml"

# --- the loss by hand -----------------------------------------------------------------------------


def test_the_margin_loss_by_hand():
    q = jnp.array(
        [
            [1.0, 2.0, 0.0, 0.5],  # a_E = 0 is beaten: max(1, 2.8, 0.8, 1.3) − 1 = 1.8
            [3.0, 0.0, 0.0, 0.0],  # a_E = 0 leads by 3 > 0.8: 0
            [0.1, 0.2, 0.6, 0.3],  # a_E = 2 leads by 0.3 < 0.8: max(0.9, 1.0, 0.6, 1.1) − 0.6 = 0.5
        ]
    )
    action = jnp.array([0, 0, 2])
    per_row = [1.8, 0.0, 0.5]
    np.testing.assert_allclose(float(margin_loss(q, action, 0.8)), np.mean(per_row), rtol=1e-6)
    for row, expected in enumerate(per_row):
        got = margin_loss(q[row : row + 1], action[row : row + 1], 0.8)
        np.testing.assert_allclose(float(got), expected, atol=1e-6)
    # margin 0: 0 exactly where a_E is a greedy action, else how far it is behind the best
    np.testing.assert_allclose(
        float(margin_loss(q, action, 0.0)), np.mean([1.0, 0.0, 0.0]), atol=1e-6
    )


def test_the_margin_loss_is_zero_once_the_demonstrated_action_leads_by_the_margin():
    # a_E's value exceeds every other by the margin or more: no loss; by less: a positive one
    q = jnp.array([[0.0, 1.8, 1.0, 0.5], [5.0, 4.0, 4.2, -1.0]])
    action = jnp.array([1, 0])
    assert float(margin_loss(q, action, 0.8)) == pytest.approx(0.0, abs=1e-6)
    assert float(margin_loss(q, action, 0.81)) > 0.0
    # and its gradient: −1 on a_E and +1 on the best other action, per row, over the batch
    grad = jax.grad(lambda x: margin_loss(x, action, 1.0))(q)
    np.testing.assert_allclose(np.asarray(grad), [[0, -0.5, 0.5, 0], [-0.5, 0, 0.5, 0]])


# --- the curious step -----------------------------------------------------------------------------
#
# Programs are compared as traced (jaxprs), not run: the same jaxpr is the same XLA program, and
# so the same bits, and tracing costs no compilation (a compiled curious step takes minutes of
# CI's CPU). The learner's state is only shapes (`jax.eval_shape`).


def _batch(key, n, *, action=None):
    k_i, k_n, k_a, k_s = jax.random.split(key, 4)
    img = jax.random.randint(k_i, (n, 64, 64, 1), 0, 256).astype(jnp.uint8)
    nxt = jax.random.randint(k_n, (n, 64, 64, 1), 0, 256).astype(jnp.uint8)
    speeds = 0.05 * jax.random.randint(k_s, (n, 2), -3, 4).astype(jnp.float32)
    a = jax.random.randint(k_a, (n,), 0, 4) if action is None else action
    return replay.Batch(
        image=img, speeds=speeds, action=a.astype(jnp.int32), next_image=nxt, next_speeds=speeds
    )


def _learner():
    learner = Learner(LearnerConfig(code_size=4, target_period=1), streams=1)
    return learner, jax.eval_shape(learner.init, jax.random.key(0))


def test_lambda_zero_is_todays_curious_step_operation_for_operation():
    learner, state = _learner()
    batch, demo = _batch(jax.random.key(2), 3), _batch(jax.random.key(3), 3)
    key = jax.random.key(1)

    def program(**demo_args):  # the demonstrations are closed over: unused, they are absent
        return str(
            jax.make_jaxpr(lambda s, b, k: learner.train_step(s, b, k, **demo_args))(
                state, batch, key
            )
        )

    today = program()
    assert program(demo=demo, demo_weight=0.0) == today
    assert program(demo=None, demo_weight=1.0) == today
    assert program(demo=demo, demo_weight=0.5) != today  # the check can fail


@long_form
def test_lambda_above_zero_reaches_only_the_q_network_with_its_margin_loss():
    learner, _ = _learner()
    state = learner.init(jax.random.key(0))
    batch, demo = _batch(jax.random.key(2), 3), _batch(jax.random.key(3), 3)
    key = jax.random.key(1)
    step = jax.jit(learner.train_step, static_argnames=("demo_weight", "demo_margin"))
    today, info = step(state, batch, key)
    with_demo, info1 = step(state, batch, key, demo, demo_weight=1.0, demo_margin=0.8)
    same = lambda a, b: all(  # noqa: E731
        np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )
    # the curiosity module does not see the demonstrations; the Q-network does
    assert same(with_demo.model, today.model) and same(with_demo.model_opt, today.model_opt)
    assert not same(with_demo.q, today.q)
    # the diagnostics: the TD loss alone, as today, and J_E at the old parameters by hand
    assert float(info1.q_loss) == pytest.approx(float(info.q_loss), rel=1e-5)
    q_demo = learner.q_values(state.q, demo.image, demo.speeds)
    assert float(info1.margin_loss) == pytest.approx(
        float(margin_loss(q_demo, demo.action, 0.8)), rel=1e-5
    )
    assert float(info.margin_loss) == 0.0


class _Recorder:
    """A stand-in learner whose `train_step` writes down, while it is traced, what it was given."""

    def __init__(self):
        self.calls = []

    def q_values(self, q_params, images, speeds):
        return jnp.zeros((images.shape[0], 4))

    def online_reward(self, state, batch):
        return jnp.zeros(batch.action.shape[0])

    def observe(self, state, reward):
        return state

    def remember(self, state, batch):
        return state

    def forget(self, state, reset):
        return state

    def train_step(self, state, batch, key, *demo, **options):
        self.calls.append((len(batch.action), [len(d.action) for d in demo], options))
        zero = jnp.float32(0.0)
        return state, TrainInfo(zero, zero, zero, zero, zero)


TINY = """
[demo]
worlds = 2
seconds = 0.6
[pretrain]
memories = 64
batch = 4
[curiosity]
updates = 2
worlds = 1
memories = 8
reset_every = 2
decisions_per_update = 1
"""


@pytest.mark.parametrize("weight", [0.0, 0.5])
def test_the_curious_update_hands_the_demonstrations_over_only_with_a_weight(tmp_path, weight):
    path = tmp_path / "c.toml"
    path.write_text(TINY + f"imitation_weight = {weight}\nimitation_margin = 0.25\n")
    config = rooms.with_world_speeds(rooms.load_config(path))
    assert config.curiosity.imitation_weight == weight
    setup = rooms.make_setup(config)
    fresh = jax.eval_shape(
        jax.vmap(setup.env_fixed.reset), jax.random.split(jax.random.PRNGKey(0), 1)
    )
    zero = jnp.zeros(())
    state = LearnerState(zero, zero, zero, zero, zero, reward_lib.running_std_init(1), jnp.int32(0))
    demos = replay.add(replay.init(16), _batch(jax.random.key(4), 16))
    carry = (state, replay.init(8), fresh, jnp.zeros((1, 2)))
    for given in (None, demos):
        learner = _Recorder()
        rooms.curious_update.trace(
            jax.random.PRNGKey(5), carry, jnp.int32(0), fresh, given, setup=setup, learner=learner
        )
        if given is None or weight == 0:  # today's call: the on-line batch and the key only
            assert learner.calls == [(4, [], {})]
        else:  # and `pretrain.batch` demonstrations, λ and the margin
            assert learner.calls == [(4, [4], {"demo_weight": 0.5, "demo_margin": 0.25})]


# --- config ---------------------------------------------------------------------------------------


def test_the_demonstration_loss_is_off_by_default_and_on_in_the_shipped_config():
    config = rooms.load_config(SHIPPED)
    # curio's departure: λ = 0.1 keeps the imitation through the curious phase (docs/rooms.md)
    assert config.curiosity.imitation_weight == pytest.approx(0.1)
    assert config.curiosity.imitation_margin == pytest.approx(0.8)  # DQfD's
    assert rooms.CuriosityConfig().imitation_weight == 0.0  # the paper's, one key away


@pytest.mark.parametrize(
    ("line", "words"),
    [
        (
            "imitation_weight = -0.1",
            ["curiosity.imitation_weight", "out of range", "[0.0, 1000.0]"],
        ),
        ("imitation_weight = 1e9", ["curiosity.imitation_weight", "out of range"]),
        ('imitation_weight = "big"', ["curiosity.imitation_weight", "must be a number"]),
        ("imitation_margin = -1.0", ["curiosity.imitation_margin", "out of range", "[0.0, 100.0]"]),
        ("imitation_margin = nan", ["curiosity.imitation_margin", "out of range"]),
        (
            "imitation_wieght = 1.0",
            ["curiosity.imitation_wieght", "not a known key", "imitation_weight"],
        ),
    ],
)
def test_bad_demonstration_loss_keys_are_refused_naming_file_key_and_range(tmp_path, line, words):
    path = tmp_path / "bad.toml"
    path.write_text(f"[curiosity]\n{line}\n")
    with pytest.raises(ValueError) as err:
        rooms.load_config(path)
    message = str(err.value)
    assert str(path) in message
    for word in words:
        assert word in message
