"""curio.core: the pure learning math of GVFs, light enough for a Raspberry Pi.

Imports only jax and numpy (`horde_compiled`, the replay's Numba loop, imports Numba when it
is first used, where it is installed). The public contract (see docs/design.md):

    from curio.core import gtd, surprise, behavior
    state = gtd.init(num_features)
    state, delta = gtd.update(state, x=..., x_next=..., cumulant=..., gamma=..., gamma_next=...,
                              rho=..., alpha=..., beta=..., lam=...)
    s, z = surprise.update(s, delta)
    j = behavior.switch(key, current, z, tau=0.2)
"""

from curio.core import (
    behavior,
    engine,
    gtd,
    horde,
    horde_compiled,
    horde_scan,
    progress,
    surprise,
    td,
    tiles,
)
from curio.core.behavior import BehaviorOutput, CuriousState, NonReactiveState
from curio.core.engine import Engine
from curio.core.gtd import GTDState
from curio.core.horde import Horde, HordeInfo, HordeSpec, HordeState, Question
from curio.core.progress import ProgressInfo, ProgressState
from curio.core.surprise import SurpriseState
from curio.core.td import TDState
from curio.core.tiles import HashedTiler, PixelTiler, UniformTiler

__all__ = [
    "BehaviorOutput",
    "CuriousState",
    "Engine",
    "GTDState",
    "HashedTiler",
    "Horde",
    "HordeInfo",
    "HordeSpec",
    "HordeState",
    "NonReactiveState",
    "PixelTiler",
    "ProgressInfo",
    "ProgressState",
    "Question",
    "SurpriseState",
    "TDState",
    "UniformTiler",
    "behavior",
    "engine",
    "gtd",
    "horde",
    "horde_compiled",
    "horde_scan",
    "progress",
    "surprise",
    "td",
    "tiles",
]
