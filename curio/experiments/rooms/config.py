"""The rooms experiment's configuration: the TOML file's sections as frozen dataclasses, the
range of every number beside them, reading a file (`load_config`) and writing one (`to_toml`)."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Any

from curio.config import check_table, check_value, read_toml
from curio.experiments.rooms.demonstrations import WALL_SIDE
from curio.models.learner import RANGES as LEARNER_RANGES
from curio.models.learner import REWARDS, LearnerConfig

POLICIES = ("random", "demonstrator", "imitation", "curiosity", "imitation_curiosity", "dream")
NUM_ROOMS = 6


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """The world and the action set.

    Attributes:
      dt: the world's step, s (30 ms).
      action_repeat: world steps per decision (the wheels keep their speeds in between).
      speed_step: an action's change of one wheel's speed, m/s.
      max_speed: the Create's limit, m/s.
      fov: the webcam's horizontal field of view, rad (the paper does not give it).
    """

    dt: float = 0.03
    action_repeat: int = 4
    speed_step: float = 0.05
    max_speed: float = 0.5
    fov: float = 1.047

    def camera(self):
        """The 64×64 grey webcam with this field of view."""
        from curio.envs import camera as cam

        return cam.Camera(height=64, width=64, channels=1, fov=self.fov)

    @property
    def decision_seconds(self) -> float:
        return self.dt * self.action_repeat

    def decisions(self, seconds: float) -> int:
        return max(1, round(seconds / self.decision_seconds))


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """The scripted demonstrator's data.

    Attributes:
      worlds: demonstrator worlds run at once, each from its own random pose in the corridor.
      seconds: simulated seconds each drives.
      cruise_speed: its forward speed, m/s.
      turn_speed: its wheels' speed when turning on the spot, m/s.
      files: tele-operation recordings added to the data: `.npz` files of `images` and
        `actions` (`curio rooms --teleop`), or the `demo/` directory of a drive on the robot
        shell (`curio robot --teleop`).
      reactive: the demonstrator is the reactive wall follower (`explorer_action`), which
        decides from the depth the frame shows and the wheel speeds; false: the waypoint
        explorer (`demonstrator_action`), which acts on its pose and a hidden plan.
      wall_distance: the wall follower's distance to the wall on its left, m.
      opening_distance: a wall on the left farther than this is an opening it turns into, m.
      arc_inner, arc_outer: its wheel speeds rounding an opening, m/s.
      noise: probability that the action executed in a demonstration is drawn uniformly
        instead of the demonstrator's; the demonstrator's own action is what is recorded, so
        the data hold its corrections from the states the slips lead to.
    """

    worlds: int = 16
    seconds: float = 120.0
    cruise_speed: float = 0.3
    turn_speed: float = 0.1
    files: tuple[str, ...] = ()
    reactive: bool = False
    wall_distance: float = 0.6
    opening_distance: float = 1.1
    arc_inner: float = 0.2
    arc_outer: float = 0.4
    noise: float = 0.0


@dataclasses.dataclass(frozen=True)
class PretrainConfig:
    """Pre-training of the curiosity module and of the Q-network by imitation.

    Attributes:
      memories: the replay's size (15,000).
      batch: minibatch size (32).
      imitation_updates: imitation updates of a minibatch each (the paper's 2,000 "epochs" of
        32 read as 2,000 updates agree with the demonstrator on 91-92 % of held-out states;
        8,000 on 93-96 %, and more do no better).
      model_updates: autoencoder + forward-model updates (the paper's 1,600 epochs).
      test_fraction: fraction of the demonstrator worlds held out as the test set.
      test_every: updates between test-loss evaluations.
      dagger_rounds: rounds of DAgger after the imitation updates (curio's addition, 0: off).
        In a round the imitation policy drives `demo.worlds` worlds from random poses for
        `dagger_seconds`, ε-greedy with `dagger_epsilon`, the demonstrator labels every state
        it visits with its own action, and `dagger_updates` imitation updates follow on
        minibatches drawn half from the demonstrations, half from the labelled states (a
        second ring of `memories`).
      dagger_seconds: simulated seconds of each round.
      dagger_updates: imitation updates after each round.
      dagger_epsilon: ε of the imitation policy while it drives in a round.
    """

    memories: int = 15000
    batch: int = 32
    imitation_updates: int = 8000
    model_updates: int = 1600
    test_fraction: float = 0.125
    test_every: int = 50
    dagger_rounds: int = 0
    dagger_seconds: float = 30.0
    dagger_updates: int = 2000
    dagger_epsilon: float = 0.05


@dataclasses.dataclass(frozen=True)
class CuriosityConfig:
    """The curious phase.

    An update is the paper's epoch: `decisions_per_update` decisions in every world, each into
    the replay, then one training step. The worlds go back to the start pose after every
    `reset_every` updates, so each world's stretch between resets is one run from the start,
    `reset_every × decisions_per_update` decisions long, and its rooms entered are counted as
    the paper counted them ("reset to an initial starting position every 100 epochs for a
    total of 16 runs").

    Attributes:
      updates: training steps of every curious learner (the paper's 1,600 epochs).
      memories: the on-line replay's size (128).
      worlds: worlds acting at once, all filling the one replay.
      epsilon: ε of the behaviour while learning.
      reset_every: updates between resets to the start pose (the paper's 100 epochs).
      decisions_per_update: decisions in every world before each update.
      chunk: updates per jitted call (a progress line after each).
      q_learning_rate: Adam's step for the Q-network while curious (the imitation's is
        `learner.q_learning_rate`; Adam's moments carry over from the imitation).
      imitation_weight: λ, the weight of DQfD's large-margin loss on the pre-training
        demonstrations beside the Q-loss while curious (curio's; Hester et al. 2018). 0 is the
        paper's: the imitation is left to Q-learning, which overwrites it. Only the learners
        that start from the imitation (`imitation_curiosity`, `dream`) get it; `curiosity`
        has seen no demonstrations.
      imitation_margin: the margin l(a_E, a) of that loss for a ≠ a_E (DQfD's 0.8); the loss
        is 0 where the demonstrated action's value leads all others by at least this.
    """

    updates: int = 1600
    memories: int = 128
    worlds: int = 8
    epsilon: float = 0.1
    reset_every: int = 800
    decisions_per_update: int = 1
    chunk: int = 200
    q_learning_rate: float = 3e-4
    imitation_weight: float = 0.0
    imitation_margin: float = 0.8

    @property
    def run_decisions(self) -> int:
        """Decisions of one run: a world's stretch from one reset to the next."""
        return self.reset_every * self.decisions_per_update

    @property
    def runs(self) -> int:
        """Complete runs in the curious phase, over all worlds."""
        return (self.updates // self.reset_every) * self.worlds


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """The rooms evaluation (seed B, section III).

    Attributes:
      runs: runs per policy, from the fixed start pose (16).
      seconds: simulated seconds of every run.
      epsilon: ε of every policy but `random` during the runs (without it, 16 runs of a
        deterministic policy from one pose would be 16 copies of one run).
      policies: which policies to evaluate, of POLICIES.
    """

    runs: int = 16
    seconds: float = 240.0
    epsilon: float = 0.05
    policies: tuple[str, ...] = POLICIES


@dataclasses.dataclass(frozen=True)
class RoomsConfig:
    """The whole experiment: the TOML file's sections."""

    world: WorldConfig = dataclasses.field(default_factory=WorldConfig)
    demo: DemoConfig = dataclasses.field(default_factory=DemoConfig)
    pretrain: PretrainConfig = dataclasses.field(default_factory=PretrainConfig)
    curiosity: CuriosityConfig = dataclasses.field(default_factory=CuriosityConfig)
    learner: LearnerConfig = dataclasses.field(default_factory=LearnerConfig)
    dream: LearnerConfig | None = None  # filled in by load_config: the learner with dreams
    evaluation: EvalConfig = dataclasses.field(default_factory=EvalConfig)
    seed: int = 0

    def dream_learner(self) -> LearnerConfig:
        if self.dream is not None:
            return self.dream
        return dataclasses.replace(
            self.learner, dream_horizon=5, members=max(5, self.learner.members)
        )


SECTIONS = {
    "world": WorldConfig,
    "demo": DemoConfig,
    "pretrain": PretrainConfig,
    "curiosity": CuriosityConfig,
    "learner": LearnerConfig,
    "evaluation": EvalConfig,
}
# (low, high) of each number; None for no bound
RANGES: dict[str, dict[str, tuple]] = {
    "world": {
        "dt": (1e-3, 0.085),
        "action_repeat": (1, 100),
        "speed_step": (1e-3, 0.5),
        "max_speed": (0.01, 0.5),
        "fov": (0.1, 3.0),
    },
    "demo": {
        "worlds": (1, 4096),
        "seconds": (0.0, None),
        "cruise_speed": (0.0, 0.5),
        "turn_speed": (0.0, 0.5),
        "wall_distance": (0.2, 2.0),
        "opening_distance": (0.3, 5.0),
        "arc_inner": (0.0, 0.5),
        "arc_outer": (0.0, 0.5),
        "noise": (0.0, 1.0),
    },
    "pretrain": {
        "memories": (32, 10**6),
        "batch": (1, 4096),
        "imitation_updates": (0, None),
        "model_updates": (0, None),
        "test_fraction": (0.0, 0.9),
        "test_every": (1, None),
        "dagger_rounds": (0, 100),
        "dagger_seconds": (0.0, None),
        "dagger_updates": (0, None),
        "dagger_epsilon": (0.0, 1.0),
    },
    "curiosity": {
        "updates": (1, None),
        "memories": (1, 10**6),
        "worlds": (1, 4096),
        "epsilon": (0.0, 1.0),
        "reset_every": (1, None),
        "decisions_per_update": (1, 10_000),
        "chunk": (1, None),
        "q_learning_rate": (0.0, 1.0),
        "imitation_weight": (0.0, 1000.0),
        "imitation_margin": (0.0, 100.0),
    },
    "learner": LEARNER_RANGES,  # beside LearnerConfig, in curio.models.learner
    "evaluation": {"runs": (1, 4096), "seconds": (0.0, None), "epsilon": (0.0, 1.0)},
}


def load_config(path: str | pathlib.Path) -> RoomsConfig:
    """Read a rooms experiment TOML file into a RoomsConfig.

    Sections `[world]`, `[demo]`, `[pretrain]`, `[curiosity]`, `[learner]`, `[dream]` (keys of
    `[learner]` that the dream learner changes; the rest it shares), `[evaluation]`, and a
    top-level `seed`.

    Raises:
      ValueError: naming the file and the key, for an unknown section or key, a value of the
        wrong type or out of its range, an unknown policy, or a dream learner without an
        ensemble.
    """
    path = pathlib.Path(path)
    data = read_toml(path)
    allowed = sorted([*SECTIONS, "dream", "seed"])
    for name in data:
        if name not in allowed:
            raise ValueError(f"{path}: unknown section or key {name!r}; allowed: {allowed}")
    built: dict[str, Any] = {}
    rewards = {}
    for name in ("learner", "dream"):
        table = dict(data.get(name, {}))
        if "reward" in table:
            rewards[name] = table.pop("reward")
            if rewards[name] not in REWARDS:
                raise ValueError(
                    f"{path}: {name}.reward must be one of {list(REWARDS)}, got {rewards[name]!r}"
                )
            data = {**data, name: table}
    for name, cls in SECTIONS.items():
        values = check_table(path, name, cls, data.get(name, {}), RANGES[name])
        if name == "learner" and "learner" in rewards:
            values["reward"] = rewards["learner"]
        try:
            built[name] = cls(**values)
        except ValueError as err:
            raise ValueError(f"{path}: [{name}] {err}") from err
    dream_values = check_table(
        path, "dream", LearnerConfig, data.get("dream", {}), RANGES["learner"]
    )
    if "dream" in rewards:
        dream_values["reward"] = rewards["dream"]
    dream_values.setdefault("dream_horizon", 5)
    if built["learner"].members < 2:
        dream_values.setdefault("members", 5)
    dream = dataclasses.replace(built["learner"], **dream_values)
    seed = check_value(f"{path}: seed", data.get("seed", 0), 0, (0, 2**31 - 1))
    for policy in built["evaluation"].policies:
        if policy not in POLICIES:
            raise ValueError(
                f"{path}: evaluation.policies: unknown policy {policy!r}; allowed: {POLICIES}"
            )
    if "random" not in built["evaluation"].policies:
        raise ValueError(
            f"{path}: evaluation.policies must include 'random': every p-value is against the "
            f"rate random shows, got {list(built['evaluation'].policies)}"
        )
    for name, cfg in (("learner", built["learner"]), ("dream", dream)):
        if cfg.dream_horizon > 0 and cfg.members < 2:
            raise ValueError(
                f"{path}: {name}.members must be at least 2 with dream_horizon > 0 (the "
                f"imagined reward is the ensemble's disagreement), got {cfg.members}"
            )
    world = built["world"]
    if built["demo"].reactive and world.fov < math.radians(2 * WALL_SIDE[1]) - 1e-3:
        raise ValueError(
            f"{path}: world.fov must be at least {math.radians(2 * WALL_SIDE[1]):.3f} rad "
            f"({2 * WALL_SIDE[1]:.0f}°) with demo.reactive = true (the wall follower looks for the "
            f"wall at {WALL_SIDE[0]:.0f}–{WALL_SIDE[1]:.0f}° to its left), got {world.fov}"
        )
    for name, cfg in (("learner", built["learner"]), ("dream", dream)):
        if (cfg.speed_step, cfg.max_speed) != (world.speed_step, world.max_speed):
            raise ValueError(
                f"{path}: {name}.speed_step and max_speed must equal world's "
                f"({world.speed_step}, {world.max_speed}); set them in [world] only"
            )
    return RoomsConfig(**built, dream=dream, seed=seed)


def with_world_speeds(config: RoomsConfig) -> RoomsConfig:
    """`config` with the learners' speed step and limit set to the world's."""
    w = config.world
    learner = dataclasses.replace(config.learner, speed_step=w.speed_step, max_speed=w.max_speed)
    dream = dataclasses.replace(
        config.dream_learner(), speed_step=w.speed_step, max_speed=w.max_speed
    )
    return dataclasses.replace(config, learner=learner, dream=dream)


def to_toml(config: RoomsConfig) -> str:
    """The TOML text of `config`, every section written out, `[dream]` in full."""
    lines = [f"seed = {config.seed}", ""]
    sections = {**{k: getattr(config, k) for k in SECTIONS}, "dream": config.dream_learner()}
    for section, values in sections.items():
        lines.append(f"[{section}]")
        for key, value in dataclasses.asdict(values).items():
            if isinstance(value, bool):
                text = "true" if value else "false"
            elif isinstance(value, tuple | list):
                text = json.dumps(list(value))
            else:
                text = repr(value)
            lines.append(f"{key} = {text}")
        lines.append("")
    return "\n".join(lines)
