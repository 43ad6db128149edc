"""Seed B's phases are pure functions of a key and their inputs, so they vmap over seeds.

Vmapped over three seeds' keys, each phase gives what each seed gives alone (to rounding: the
vmapped programs are other programs). The phases' drivers (`imitate`'s DAgger rounds,
`curious`'s chunks) loop on the host between them, with progress lines, and are not vmapped.

A file of its own, so that its compiles run beside `test_rooms.py`'s on another CI worker.
`make test` runs the evaluation's check; the demonstrations' and the networks' updates' are
the long forms, under `make test-slow` (CI's 6 minutes): with a batch of weights the updates'
gradients compile slowly on a CPU (the curious update about 19 s against 6 s for one seed, the
pre-training updates about 8 s, on this 2-core machine), and the demonstrations' vmapped and
single programs together take about 12 s of CI's time.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from curio.experiments import rooms
from curio.experiments.rooms.pretraining import flat
from curio.models import replay
from tests.experiments.test_rooms import TINY, _phases, _write
from tests.helpers import long_form


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    path = _write(tmp_path_factory.mktemp("vmap"), TINY)
    return _phases(rooms.with_world_speeds(rooms.load_config(path)))


@pytest.fixture(scope="module")
def keys():
    return jax.random.split(jax.random.key(11), 3)


@long_form
def test_collecting_demonstrations_vmaps_over_seeds(setup, keys):
    decisions = 20
    demo, entered = jax.vmap(lambda k: rooms.collect_demonstrations(k, setup, decisions))(keys)
    for i, k in enumerate(keys):
        one, one_entered = rooms.collect_demonstrations(k, setup, decisions)
        np.testing.assert_array_equal(demo.action[i], one.action)
        np.testing.assert_array_equal(demo.image[i], one.image)
        np.testing.assert_array_equal(entered[i], one_entered)
    assert not np.array_equal(demo.action[0], demo.action[1])  # the seeds' drives differ


def test_the_evaluation_vmaps_over_seeds(setup, keys):
    q = setup.learner.init(jax.random.key(0)).q
    rooms_in, poses = jax.vmap(lambda k: rooms.evaluate(k, q, setup=setup, kind="q"))(keys)
    for i, k in enumerate(keys):
        one_rooms, one_poses = rooms.evaluate(k, q, setup=setup, kind="q")
        np.testing.assert_array_equal(rooms_in[i], one_rooms)
        np.testing.assert_allclose(poses[i], one_poses, atol=1e-5)


@long_form
def test_the_curious_update_vmaps_over_seeds(setup, keys):
    state0 = setup.learner.init(jax.random.key(0))
    cc = setup.config.curiosity
    fresh = jax.vmap(setup.env_fixed.reset)(jax.random.split(jax.random.key(5), cc.worlds))
    carry = (state0, replay.init(cc.memories), fresh, jnp.zeros((cc.worlds, 2), jnp.float32))
    carries = jax.tree.map(lambda x: jnp.stack([x] * 3), carry)

    def update(k, c):
        return rooms.curious_update(
            k, c, jnp.int32(0), fresh, setup=setup, learner=setup.curious_learner
        )

    _, (info, online, _) = jax.vmap(update)(keys, carries)
    for i, k in enumerate(keys):
        _, (one_info, one_online, _) = update(k, carry)
        np.testing.assert_allclose(info.q_loss[i], one_info.q_loss, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(online[i], one_online, rtol=1e-4, atol=1e-6)
    assert not np.allclose(info.q_loss[0], info.q_loss[1])  # the seeds' updates differ


@long_form
def test_the_pretraining_updates_vmap_over_seeds(setup, keys):
    state0 = setup.learner.init(jax.random.key(0))
    demo, _ = rooms.collect_demonstrations(keys[0], setup, 20)
    memory = replay.add(replay.init(400), flat(demo))

    def pretrain(k):
        return rooms.model_updates(k, state0, memory, learner=setup.learner, steps=3, batch=8)

    def imitate(k):
        return rooms.imitation_updates(k, state0, memory, learner=setup.learner, steps=3, batch=8)

    _, (ae, _) = jax.vmap(pretrain)(keys)
    _, imitation = jax.vmap(imitate)(keys)
    for i, k in enumerate(keys):
        np.testing.assert_allclose(ae[i], pretrain(k)[1][0], rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(imitation[i], imitate(k)[1], rtol=1e-4, atol=1e-6)
    assert not np.allclose(ae[0], ae[1])  # the seeds' minibatches differ
