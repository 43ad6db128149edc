"""The protocol every agent follows, whichever body it drives.

An agent is a static object (its config, its networks' or horde's layout) with pure methods over
an explicit state, so the simulated worlds (`curio.experiments`, under `lax.scan`) and the robot
shell (`curio.robot`, on a 30 ms clock) drive it alike:

    state = agent.init(key, obs)                          # from the first observation
    state, command, info = agent.act(state, obs, key)     # one cycle: learn, then act
    state = agent.not_taken(state, command)               # the wheels did `command` instead

`command` is a Drive Direct [left, right] in m/s; `info` is a NamedTuple of arrays that the shell
logs. `not_taken` is the shell's word that the wheels did not carry out the command `act` gave
(a watchdog or driver hold: then `command` is the stop (0, 0) the hold sent, or NaN where the
shell does not know what reached the wheels): an agent that learns from its actions learns
from the executed one (`curio.agents.surprise.SurpriseAgent.not_taken` says why its μ is 1).
An agent that trains networks beside the cycle (seed B's) adds

    state, info = agent.learn(state, batch, key)

which the robot runs off the cycle, swapping the new parameters in between cycles.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

__all__ = ["Agent", "LearningAgent"]


@runtime_checkable
class Agent(Protocol):
    """An agent: `init`, `act` and `not_taken`, each pure and jittable."""

    def init(self, key, obs) -> Any: ...

    def act(self, state, obs, key) -> tuple[Any, Any, Any]: ...

    def not_taken(self, state, command) -> Any: ...


@runtime_checkable
class LearningAgent(Agent, Protocol):
    """An agent whose networks learn from batches of experience off the cycle."""

    def learn(self, state, batch, key) -> tuple[Any, Any]: ...
