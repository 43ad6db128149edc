"""curio.models: seed B's networks (Flax NNX) and their pure training steps.

    from curio.models import Learner, LearnerConfig, replay
    learner = Learner(LearnerConfig(), streams=8)
    state = learner.init(jax.random.key(0))
    state, info = learner.train_step(state, batch, key)   # autoencoder, forward model, Q at once

The pieces: `networks` (the convolutional autoencoder, the forward-model ensemble, the
Q-network), `actions` (raise or lower one wheel's speed), `replay` (a ring of transitions in
arrays), `reward` (η/2‖φ(s′) − θ(φ(s), a)‖², ensemble disagreement, the return's running std),
`dqn` (Bellman target, loss, ε-greedy, a generic DQN step), `imitation` (one-hot targets),
`dream` (imagined roll-outs) and `learner` (all of them as one learner).
"""

from curio.models import actions, dqn, dream, imitation, learner, networks, replay, reward
from curio.models.actions import ACTION_NAMES, NUM_ACTIONS, apply_action
from curio.models.learner import Learner, LearnerConfig, LearnerState, TrainInfo
from curio.models.networks import Autoencoder, ForwardModel, QNetwork, to_float
from curio.models.replay import Batch, ReplayState

__all__ = [
    "ACTION_NAMES",
    "NUM_ACTIONS",
    "Autoencoder",
    "Batch",
    "ForwardModel",
    "Learner",
    "LearnerConfig",
    "LearnerState",
    "QNetwork",
    "ReplayState",
    "TrainInfo",
    "actions",
    "apply_action",
    "dqn",
    "dream",
    "imitation",
    "learner",
    "networks",
    "replay",
    "reward",
    "to_float",
]
