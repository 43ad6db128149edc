"""Agents: the pure step that turns an observation into a wheel command, one module an agent.

- `surprise`: seed A's agent, two GVFs learned with GTD(λ), their surprise, and the switching
  behaviour it steers (`SurpriseAgent`, `AgentConfig` with its `RANGES`).
- `rooms`: seed B's curious DQN agent, the autoencoder, forward model and Q-network with its
  on-line replay (`RoomsAgent`, `RoomsAgentConfig` with its `RANGES`, `load_pretrained` from a
  `curio rooms` run).
- `keyboard`: the keyboard in an agent's place, for tele-operation (seed B's demonstrations).
- `checkpoint`: saving and restoring an agent's (or a whole run's) pytree state.
- `base`: the protocol they follow, `init(key, obs)`, `act(state, obs, key)`, `not_taken(state,
  command)` and `learn(state, batch, key)` for an agent that trains networks.

The simulated worlds (`curio.experiments`) and the robot shell (`curio.robot`) drive the same
agent; an agent knows nothing of where its observations come from. Modules are imported by name
(`from curio.agents import surprise`), so `import curio.agents` stays light.
"""

__all__ = ["base", "checkpoint", "keyboard", "rooms", "surprise"]
