"""Seed B's rooms experiment: demonstrations, pre-training, curiosity, and the rooms count.

Phases, each a jitted `lax.scan` over worlds batched with `vmap`:

1. **Demonstrations.** A scripted explorer drives like a person told to see as much as possible:
   along the corridor, into each room and out again, then the other side, door after door. It
   steers with the paper's four actions (raise or lower one wheel's speed by a step), and it
   corrects its heading only once an error is plain and then finishes the correction, so that
   what it does can mostly be told from what the camera and the wheel speeds show. Its
   transitions (and any tele-operation recordings named in the config) fill the
   15,000-memory replay.
2. **Pre-training.** The curiosity module (autoencoder + forward model) on the demonstrations'
   frames, with a held-out test split (Fig. 5); the Q-network imitates the demonstrator to the
   paper's one-hot targets, `imitation_updates` minibatches of 32 (Fig. 4).
3. **Curiosity.** Q-learning on the intrinsic reward, on-line, with a 128-memory replay, from the
   imitation (`imitation_curiosity`, the paper's), from scratch (`curiosity`), and from the
   imitation with dream roll-outs (`dream`). Figs. 6 and 7.
4. **Evaluation.** 16 runs of equal length from the fixed start pose for every policy, rooms
   entered of 6, z-tests against the rate the random policy shows.

A decision is taken every `action_repeat` world steps of 30 ms; between decisions the wheels
keep their speeds.

Files, one job each:

- `config.py`: the TOML file's sections as frozen dataclasses, their ranges, `load_config`,
  `to_toml`.
- `worlds.py`: `Setup`, the worlds and learners one config builds, and one decision in a world.
- `demonstrations.py`: the waypoint explorer and the wall follower, the demonstration phase,
  tele-operation recordings and `teleop`.
- `pretraining.py`: the curiosity module's and imitation's updates, DAgger.
- `curious.py`: the curious phase.
- `evaluation.py`: the evaluation runs, rooms entered.
- `stats.py`: the z-test and the exact binomial test.
- `metrics.py`, `plots.py`: metrics.json and the figures.
- `view.py`: the terminal (tele-operation's frame, progress lines).
- `run.py`: `run`, the whole experiment, and `imitation_stages`.
- `seeds.py`: `run_seeds`, several seeds in turn (`curio rooms --seeds N`), and their spread.

Every phase is a function of its key and its arrays, with the `Setup` (and the learner) a
static argument, so the programs compile once per setup.
"""

from curio.experiments.rooms.config import (
    NUM_ROOMS,
    POLICIES,
    RANGES,
    SECTIONS,
    CuriosityConfig,
    DemoConfig,
    EvalConfig,
    PretrainConfig,
    RoomsConfig,
    WorldConfig,
    load_config,
    to_toml,
    with_world_speeds,
)
from curio.experiments.rooms.curious import curious, curious_chunk, curious_update, runs_rooms
from curio.experiments.rooms.demonstrations import (
    PATIENCE,
    WALL_SIDE,
    WAYPOINTS,
    DemoState,
    collect_demonstrations,
    column_offsets,
    demo_action,
    demonstrator_action,
    demonstrator_start,
    drive,
    explorer_action,
    load_demonstrations,
    save_demonstrations,
    sensed_depth,
    teleop,
    towards,
)
from curio.experiments.rooms.evaluation import evaluate
from curio.experiments.rooms.metrics import build_metrics, rooms_entry
from curio.experiments.rooms.plots import draw_figures, rooms_plot
from curio.experiments.rooms.pretraining import (
    agreement,
    dagger_updates,
    imitate,
    imitation_updates,
    model_updates,
    relabel,
    split_demo,
)
from curio.experiments.rooms.run import imitation_stages, run
from curio.experiments.rooms.seeds import run_seeds, seed_text
from curio.experiments.rooms.stats import binomial_test, z_test
from curio.experiments.rooms.worlds import Setup, make_setup, take_action

__all__ = [
    "NUM_ROOMS",
    "PATIENCE",
    "POLICIES",
    "RANGES",
    "SECTIONS",
    "WALL_SIDE",
    "WAYPOINTS",
    "CuriosityConfig",
    "DemoConfig",
    "DemoState",
    "EvalConfig",
    "PretrainConfig",
    "RoomsConfig",
    "Setup",
    "WorldConfig",
    "agreement",
    "binomial_test",
    "build_metrics",
    "collect_demonstrations",
    "column_offsets",
    "curious",
    "curious_chunk",
    "curious_update",
    "dagger_updates",
    "demo_action",
    "demonstrator_action",
    "demonstrator_start",
    "draw_figures",
    "drive",
    "evaluate",
    "explorer_action",
    "imitate",
    "imitation_stages",
    "imitation_updates",
    "load_config",
    "load_demonstrations",
    "make_setup",
    "model_updates",
    "relabel",
    "rooms_entry",
    "rooms_plot",
    "run",
    "run_seeds",
    "runs_rooms",
    "save_demonstrations",
    "seed_text",
    "sensed_depth",
    "split_demo",
    "take_action",
    "teleop",
    "to_toml",
    "towards",
    "with_world_speeds",
    "z_test",
]
