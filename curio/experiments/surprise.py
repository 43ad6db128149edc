"""Seed A's surprise experiment in the simulated pen: phases, seeds, checkpoints, outputs.

Phase 1, the non-reactive behaviour; phase 2, the curious behaviour; phase 3, the 5 lb payload
with the curious behaviour still on. A control run goes alongside with the same key: identical
up to the payload, then the non-reactive behaviour again. The whole run is a pure function of
a key: step t draws its randomness from `fold_in(key, t)`, so it can be cut into chunks, each
one `lax.scan`, checkpointed between chunks and resumed with the same result.

The truth of the rotation question: every `truth_every` steps from `truth_lead` steps before
the payload (every `truth_dense_every` over the payload's first `truth_dense_steps`), the world
state is copied and the rotate policy rolled out from it with the world's own step
(`truth_rollouts` roll-outs of `truth_horizon` steps, vmapped, each with its own sensor noise):
a Monte-Carlo estimate of the discounted current that the rotation GVF predicts there.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import itertools
import json
import pathlib
import shutil
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from curio import programs
from curio.agents.surprise import RANGES, ROTATION, AgentConfig, SurpriseAgent
from curio.config import check_table, read_toml
from curio.core.behavior import ROTATE_CCW
from curio.experiments import console
from curio.experiments import surprise_metrics as sm
from curio.experiments import surprise_plots as plots

__all__ = ["RunConfig", "SurpriseConfig", "load_config", "run", "surprise_held"]


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """The phases and the payload (seed A: about 10, 2 and at least 5 minutes; 5 lb).

    Attributes:
      nonreactive_minutes: phase 1, the non-reactive behaviour.
      curious_minutes: phase 2, the curious behaviour before the payload.
      payload_minutes: phase 3, after the payload is added.
      payload_kg: the payload (5 lb = 2.3 kg).
      dt: the cycle, s (30 ms).
      chunk_steps: steps per `lax.scan` call; a checkpoint is written after each.
        seed: the experiment's key: worlds, behaviours and the pixel tiler's draw.
      truth_every: steps between two Monte-Carlo estimates of the rotation question's truth.
      truth_lead: steps before the payload from which the truth is estimated (the error before
        the load is the level relearning is measured against).
      truth_rollouts: roll-outs of the rotate policy a state; their mean is the estimate.
      truth_horizon: steps a roll-out lasts; γ^H of the value lies beyond it (0.8⁴⁰ ≈ 1e-4).
      truth_dense_every, truth_dense_steps: over the first `truth_dense_steps` steps of the
        payload the truth is estimated every `truth_dense_every` steps instead, to resolve
        relearning that takes seconds.
      surprise_from_minutes: when surprise starts being measured: before it the GVFs learn but
        their Z is not measured (NaN in the time series) and its averages stay at zero; they
        start from zero then. 0 (the default) measures Z from the first step, learning from
        w = 0 included. The paper does not say: its Figure 2's caption names one phase-1
        spike, the rotation GVF's, "just after bumping", while averages from zero with w = 0
        spike both GVFs in the first seconds (docs/surprise.md). It must end before the curious
        phase, whose switching rule reads Z.
    """

    nonreactive_minutes: float = 10.0
    curious_minutes: float = 2.0
    payload_minutes: float = 5.0
    payload_kg: float = 2.3
    dt: float = 0.03
    chunk_steps: int = 2000
    seed: int = 0
    truth_every: int = 100
    truth_lead: int = 2000
    truth_rollouts: int = 2
    truth_horizon: int = 40
    truth_dense_every: int = 20
    truth_dense_steps: int = 2000
    surprise_from_minutes: float = 0.0

    def steps(self, minutes: float) -> int:
        return round(minutes * 60 / self.dt)

    @property
    def curious_start(self) -> int:
        return self.steps(self.nonreactive_minutes)

    @property
    def surprise_start(self) -> int:
        return self.steps(self.surprise_from_minutes)

    @property
    def payload_start(self) -> int:
        return self.curious_start + self.steps(self.curious_minutes)

    @property
    def total(self) -> int:
        return self.payload_start + self.steps(self.payload_minutes)


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """The pen's sensors (`curio.envs.SensorNoise`; its docstring gives each default's source).

    Attributes:
      sensor_noise: the webcam's, the current's and the wheels' noise on (else exact camera and
        wheels and an unrounded current; the current's own 20 mA noise is there either way).
      pixel_sd, gain_sd, current_resolution, wheel_speed_sd: the `SensorNoise` fields.
    """

    sensor_noise: bool = False
    pixel_sd: float = 3.0
    gain_sd: float = 0.01
    current_resolution: float = 1.0
    wheel_speed_sd: float = 0.005

    def noise(self):
        from curio.envs import SensorNoise

        if not self.sensor_noise:
            return None
        return SensorNoise(
            pixel_sd=self.pixel_sd,
            gain_sd=self.gain_sd,
            current_resolution=self.current_resolution,
            wheel_speed_sd=self.wheel_speed_sd,
        )


@dataclasses.dataclass(frozen=True)
class SurpriseConfig:
    """The whole experiment: `[run]`, `[world]` and `[agent]` of the TOML file."""

    run: RunConfig = dataclasses.field(default_factory=RunConfig)
    world: WorldConfig = dataclasses.field(default_factory=WorldConfig)
    agent: AgentConfig = dataclasses.field(default_factory=AgentConfig)


# allowed ranges of every number: (low, high, closed high); None for no bound
_RANGES: dict[str, dict[str, tuple]] = {
    "run": {
        "nonreactive_minutes": (0.0, None),
        "curious_minutes": (0.0, None),
        "payload_minutes": (0.0, None),
        "payload_kg": (0.0, 50.0),
        "dt": (1e-3, 0.085),
        "chunk_steps": (1, None),
        "seed": (0, 2**31 - 1),
        "truth_every": (1, None),
        "truth_lead": (0, None),
        "truth_rollouts": (1, 64),
        "truth_horizon": (1, 1000),
        "truth_dense_every": (1, None),
        "truth_dense_steps": (0, None),
        "surprise_from_minutes": (0.0, None),
    },
    "world": {
        "pixel_sd": (0.0, 64.0),
        "gain_sd": (0.0, 0.5),
        "current_resolution": (0.0, 100.0),
        "wheel_speed_sd": (0.0, 0.1),
    },
    "agent": RANGES,
}


def load_config(path: str | pathlib.Path) -> SurpriseConfig:
    """Read a surprise experiment TOML file into a SurpriseConfig.

    Raises:
      ValueError: naming the file and the key, for an unknown section or key, a value of the
        wrong type, or a value out of its range.
    """
    path = pathlib.Path(path)
    data = read_toml(path)
    sections = {"run": RunConfig, "world": WorldConfig, "agent": AgentConfig}
    for name in data:
        if name not in sections:
            raise ValueError(f"{path}: unknown section [{name}]; allowed: {sorted(sections)}")
    built = {
        name: cls(**check_table(path, name, cls, data.get(name, {}), _RANGES[name]))
        for name, cls in sections.items()
    }
    config = SurpriseConfig(**built)
    run_config = config.run
    if not 0 < run_config.curious_start < run_config.payload_start < run_config.total:
        raise ValueError(
            f"{path}: run: every phase must last at least one step of dt = {run_config.dt} s"
        )
    if run_config.surprise_start >= run_config.curious_start:
        raise ValueError(
            f"{path}: run: surprise_from_minutes = {run_config.surprise_from_minutes} must be "
            f"below nonreactive_minutes = {run_config.nonreactive_minutes}: the curious "
            "behaviour's switching rule reads Z"
        )
    return config


# --- the run ------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=4)
def _make(config: SurpriseConfig):
    """The world, the agent, and the jitted init and chunk functions for a config (kept for
    the next run of the same config in this process: a resume does not trace them again)."""
    from curio import envs

    rc = config.run
    env = envs.Pen(dt=rc.dt, noise=config.world.noise())
    agent = SurpriseAgent(config.agent)
    curious_start, payload_start, surprise_start = (
        rc.curious_start,
        rc.payload_start,
        rc.surprise_start,
    )
    rotate_command = agent.wheels[ROTATE_CCW]
    gammas = config.agent.rotation_gamma ** jnp.arange(rc.truth_horizon, dtype=jnp.float32)
    cumulant_sign = -1.0 if config.agent.draw_cumulant else 1.0

    def init(key):
        state = env.reset(jax.random.fold_in(key, 0))
        return state, agent.init(jax.random.fold_in(key, 2), state.obs)

    def one_step(carry, t, key, control):
        state, astate = carry
        curious = (t >= curious_start) & ~(control & (t >= payload_start))
        kg = jnp.where(t >= payload_start, rc.payload_kg, 0.0)
        state = env.with_payload(state, kg)
        astate = astate._replace(curious_mode=curious)
        k_step = jax.random.fold_in(jax.random.fold_in(key, 1), t)
        # step t's record: the transition that ends in this observation, and the action taken
        bump = jnp.any(state.obs["bump"])
        world = state.pipeline_state  # the state this step's observation was read from
        astate, command, info = agent.act(astate, state.obs, k_step)
        state = env.step(state, command)
        measured = t >= surprise_start
        astate = astate._replace(horde=surprise_held(astate.horde, measured))
        z = jnp.where(measured, info.z, jnp.nan)
        out = (z, info.rupee, info.policy, info.action, kg, bump, info.prediction[ROTATION])
        return (state, astate), (out, world)

    def chunk(carry, start, length, key, control):
        def body(c, t):
            return one_step(c, t, key, control)

        return jax.lax.scan(body, carry, start + jnp.arange(length))

    def truth(like, world):
        """The rotate policy's discounted cumulant from `world`, Monte Carlo (see the module)."""

        def rollout(m):
            start = like.replace(
                pipeline_state=world.replace(key=jax.random.fold_in(world.key, m + 1))
            )

            def body(s, _):
                s = env.step(s, rotate_command)
                return s, s.obs["current"]

            current = jax.lax.scan(body, start, None, length=rc.truth_horizon)[1]
            return cumulant_sign * jnp.sum(gammas * current)

        return jnp.mean(jax.vmap(rollout)(jnp.arange(rc.truth_rollouts)))

    def truth_many(worlds):
        like = env.reset(jax.random.key(0))  # a State to put each copied world into
        return jax.vmap(lambda w: truth(like, w))(worlds)

    # axes: seeds × (curious run, control run)
    init_all = jax.jit(jax.vmap(jax.vmap(init)))
    chunk_all = jax.jit(
        jax.vmap(jax.vmap(chunk, in_axes=(0, None, None, 0, 0)), in_axes=(0, None, None, 0, 0)),
        static_argnums=2,
    )
    truth_all = jax.jit(jax.vmap(jax.vmap(truth_many)))
    return env, agent, init_all, chunk_all, truth_all


def run(
    config: SurpriseConfig,
    out: str | pathlib.Path,
    *,
    seeds: int = 1,
    resume: bool = False,
    overwrite: bool = False,
    config_text: str | None = None,
    stop_after_chunks: int | None = None,
    progress: bool = True,
) -> dict[str, Any] | None:
    """Run the experiment for `seeds` seeds and write everything into `out`.

    Writes `config.toml` (the config used) and `config.json` (every resolved number), one
    `chunks/chunk_XXXXX.npz` per chunk and orbax checkpoints in `checkpoints/`, then
    `timeseries.npz`, `metrics.json`, `figure2.png` and `figure3.png`.

    Args:
      config: the experiment.
      out: the run directory.
      seeds: seeds run at once with vmap.
      resume: continue from the last checkpoint in `out` (the same config and seeds).
      overwrite: replace a run already in `out` (otherwise that is an error, so nothing saved
        is lost by mistake).
      config_text: the TOML text to save as the config used (default: written from `config`).
      stop_after_chunks: stop after this many chunks (for tests of resuming), returning None.
      progress: draw a progress bar on stderr.

    Returns:
      The metrics dict, or None when stopped early.
    """
    if seeds < 1:
        raise ValueError(f"seeds must be at least 1, got {seeds}")
    out = pathlib.Path(out)
    rc = config.run
    resolved = {"seeds": seeds, **dataclasses.asdict(config)}
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    saved = out / "config.json"
    if resume:
        if not saved.exists():
            raise ValueError(f"{out}: nothing to resume (no config.json)")
        before = json.loads(saved.read_text())
        if before != json.loads(json.dumps(resolved)):
            raise ValueError(f"{out}: --resume needs the same config and seeds as the first run")
    else:
        earlier = [p for p in (out / "chunks", out / "checkpoints") if any(p.glob("*"))]
        if earlier and not overwrite:
            raise ValueError(
                f"{out} already holds a run; continue it with --resume, or replace it with "
                "--overwrite, or choose another --out"
            )
        for path in earlier:
            shutil.rmtree(path)
        (out / "chunks").mkdir(parents=True, exist_ok=True)
        saved.write_text(json.dumps(resolved, indent=2))
        (out / "config.toml").write_text(config_text or _to_toml(config))

    bounds = [*range(0, rc.total, rc.chunk_steps), rc.total]
    chunks = list(itertools.pairwise(bounds))
    _, _, init_all, chunk_all, truth_all = _make(config)
    base = jax.random.key(rc.seed)
    keys = jax.vmap(lambda s: jax.random.fold_in(base, s))(jnp.arange(2, seeds + 2))
    keys = jnp.stack([keys, keys], axis=1)  # the control run shares its seed's key
    control = jnp.tile(jnp.array([False, True]), (seeds, 1))

    with contextlib.ExitStack() as stack:
        opened = []

        def checkpoints():
            """The run's checkpointer, opened at first use: a fresh run's first use comes while
            its first chunk runs, so that importing orbax (a third of a second) waits for
            nothing."""
            if not opened:
                from curio.agents.checkpoint import Checkpointer

                opened.append(stack.enter_context(Checkpointer(out / "checkpoints")))
            return opened[0]

        latest = checkpoints().latest_step() if resume else None
        first = 0 if latest is None else latest + 1
        bar = console.ChunkBar(len(chunks), first=first, enabled=progress)
        # the chunk program for the length of the first chunk to run (all but a shorter last)
        steps = chunks[first][1] - chunks[first][0] if first < len(chunks) else None
        with bar.chunk():  # the bar's first: it compiles the programs
            carry, compiled, worlds_info, whole = _compile(
                init_all, chunk_all, keys, control, steps, f"{config!r} seeds={seeds}"
            )
            bar.loaded_whole(whole)
        # the truth's roll-outs compile beside the chunks after the first (which comes as soon
        # as it can); the first chunks do not sample the truth
        truth = _Ahead(truth_all, worlds_info)
        if latest is not None:
            carry = _unpack(checkpoints().restore(latest, like=_pack(carry)), carry)
        for index in range(first, len(chunks)):
            if stop_after_chunks is not None and index >= stop_after_chunks:
                return None
            start, end = chunks[index]
            with bar.chunk():
                if end - start == steps:
                    carry, (series, worlds) = compiled(carry, start, keys, control)
                else:  # a shorter last chunk: its own program
                    carry, (series, worlds) = chunk_all(carry, start, end - start, keys, control)
                series = (*series, _truth(truth, worlds, start, end, rc))
            ckpt = checkpoints()  # while the chunk runs (JAX dispatches it and returns)
            arrays = {name: np.asarray(v) for name, v in zip(sm.RUN_KEYS, series, strict=True)}
            tmp = out / "chunks" / f".chunk_{index:05d}.npz"
            np.savez(tmp, **arrays)
            tmp.rename(out / "chunks" / f"chunk_{index:05d}.npz")  # whole, or not there
            ckpt.save(index, _pack(carry))
            bar.done(index + 1)
            truth.start()

    parts = [np.load(out / "chunks" / f"chunk_{i:05d}.npz") for i in range(len(chunks))]
    ts = {}
    for name in sm.RUN_KEYS:
        whole = np.concatenate([p[name] for p in parts], axis=2)  # [seeds, 2, T, ...]
        ts[name], ts[f"{name}_control"] = whole[:, 0], whole[:, 1]
    np.savez_compressed(out / "timeseries.npz", **ts)
    schedule = sm.Schedule(
        curious_start=rc.curious_start,
        payload_start=rc.payload_start,
        total=rc.total,
        dt=rc.dt,
        tau=config.agent.tau,
        k=config.agent.k,
    )
    metrics = sm.compute_metrics(ts, schedule)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    with console.stage("drawing figure2.png, figure3.png and relearning.png", enabled=progress):
        plots.plot_figure2(ts, schedule, out / "figure2.png")
        plots.plot_figure3(ts, schedule, out / "figure3.png")
        plots.plot_relearning(ts, schedule, out / "relearning.png")
    return metrics


def _compile(init_all, chunk_all, keys, control, steps: int | None, key: str):
    """The runs' first carry, the chunk program of `steps` steps compiled for it (None: no
    chunk to run, and no chunk program), the shapes of a chunk's world states, and how many
    of the two programs came whole.

    Both programs come whole from `curio.programs` where the `curio` command keeps them (`key`:
    the config and the seeds, which with curio's code decide both), loaded at once, the
    initialisation's on a thread: a warm start then neither traces nor lowers them. Otherwise
    they compile at once, the initialisation's on a thread of its own: XLA's compile releases the
    interpreter lock, and each is traced only once (the chunk's from the initialisation's
    output shapes). One after the other, a first run (an empty compilation cache) spent 3.9 s
    on the initialisation and 4.8 s on the chunk before its first chunk ran.
    """
    init_key, chunk_key = f"{key} init", f"{key} chunk of {steps} steps"
    loading = _on_thread(lambda: programs.load("surprise-init", init_key), "curio-load-init")
    chunk = programs.load("surprise-chunk", chunk_key) if steps is not None else None
    init = loading()
    whole = (init is not None) + (chunk is not None)
    if init is None:
        lowered = init_all.lower(keys)
        wait = _on_thread(
            lambda: programs.compile_and_save("surprise-init", init_key, lowered),
            "curio-compile-init",
        )
        shapes = lowered.out_info
    else:
        wait, shapes = (lambda: init), init.out_info
    # the chunk is lowered for the shapes and types alone, whichever way the init came
    shapes = jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype), shapes)
    try:
        if steps is not None and chunk is None:
            chunk_lowered = chunk_all.lower(shapes, 0, steps, keys, control)
            chunk = programs.compile_and_save("surprise-chunk", chunk_key, chunk_lowered)
    except BaseException:
        with contextlib.suppress(BaseException):
            wait()  # joined; the chunk's error is the one raised
        raise
    worlds = None if chunk is None else chunk.out_info[1][1]
    return wait()(keys), chunk, worlds, whole


def _on_thread(fn, name: str):
    """Start `fn()` on a thread; returns `wait() -> fn's result`, which joins it and raises
    on the caller's thread what `fn` raised."""
    import threading

    box: dict[str, Any] = {}

    def run():
        try:
            box["result"] = fn()
        except BaseException as exc:
            box["error"] = exc

    thread = threading.Thread(target=run, name=name, daemon=True)
    thread.start()

    def wait():
        thread.join()
        if "error" in box:
            raise box["error"]
        return box["result"]

    return wait


class _Ahead:
    """The truth's roll-out program (`truth_all`) compiled on a thread (`start`, after the first
    chunk) while the next chunks run, which sample no truth (it starts `truth_lead` steps
    before the load); called, it waits for that compile and runs the compiled program. Traced
    and compiled where it was first needed, it held a cold run up for seconds at the chunk
    that first samples the truth.

    Args:
      truth_all: the jitted roll-outs (`_make`'s).
      worlds: the shapes of a chunk's world states (None: nothing compiled ahead, and calls go
        to `truth_all`).
    """

    def __init__(self, truth_all, worlds):
        self._program, self._worlds, self._wait = truth_all, worlds, None

    def start(self) -> None:
        """Begin the compile (once; nothing where there are no shapes to compile for)."""
        worlds, self._worlds = self._worlds, None
        if worlds is None:
            return
        index = jax.ShapeDtypeStruct((_TRUTH_BLOCK,), jnp.int32)
        truth_all = self._program
        self._wait = _on_thread(
            lambda: truth_all.lower(jax.eval_shape(_pick, worlds, index)).compile(),
            "curio-truth",
        )

    def __call__(self, picked):
        self.start()  # the truth is needed before the compile was begun: begin it, and wait
        if self._wait is not None:
            self._program, self._wait = self._wait(), None
        return self._program(picked)


def surprise_held(horde_state, measured):
    """The horde's state with every GVF's surprise averages at zero unless Z is `measured`
    (`RunConfig.surprise_from_minutes`): they start from zero the step measuring starts."""
    groups = tuple(
        g._replace(
            surprise=jax.tree.map(lambda a: jnp.where(measured, a, jnp.zeros_like(a)), g.surprise)
        )
        for g in horde_state.groups
    )
    return horde_state._replace(groups=groups)


def _truth(truth_all, worlds, start: int, end: int, rc: RunConfig) -> np.ndarray:
    """The rotation question's Monte-Carlo truth at this chunk's sample steps, NaN elsewhere,
    [seeds, 2, end − start]."""
    first = rc.payload_start - rc.truth_lead
    steps = np.arange(start, end)
    sparse = (steps >= first) & ((steps - first) % rc.truth_every == 0)
    offset = steps - rc.payload_start
    dense = (offset >= 0) & (offset < rc.truth_dense_steps) & (offset % rc.truth_dense_every == 0)
    sampled = np.flatnonzero(sparse | dense)
    shape = (*jax.tree.leaves(worlds)[0].shape[:2], end - start)
    out = np.full(shape, np.nan, np.float32)
    # in blocks of a fixed size, the last one padded: each chunk samples a different number of
    # steps, and a new count would compile the roll-outs again
    for lo in range(0, sampled.size, _TRUTH_BLOCK):
        block = sampled[lo : lo + _TRUTH_BLOCK]
        padded = np.pad(block, (0, _TRUTH_BLOCK - block.size), mode="edge")
        picked = _pick(worlds, jnp.asarray(padded, jnp.int32))
        out[:, :, block] = np.asarray(truth_all(picked))[:, :, : block.size]
    return out


@jax.jit
def _pick(worlds, steps: jax.Array):
    """The worlds' states at `steps` of the chunk (axis 2), as one jitted gather: taken op by op,
    every leaf's indexing dispatched several small programs, about 6 s of a demo run."""
    return jax.tree.map(lambda a: a[:, :, steps], worlds)


# sample steps whose truth one call estimates (a chunk of the shipped config samples 20 to 120)
_TRUTH_BLOCK = 20


def _pack(carry) -> dict[str, jax.Array]:
    """The carry's leaves by position, without the empty ones (orbax cannot save size 0)."""
    leaves = jax.tree.leaves(carry)
    return {f"{i:04d}": leaf for i, leaf in enumerate(leaves) if np.size(leaf)}


def _unpack(packed: dict[str, jax.Array], like):
    """The carry of `like`'s structure with the leaves of `packed` (empty ones from `like`)."""
    leaves, treedef = jax.tree.flatten(like)
    # as fresh arrays: restored ones come back committed to a device, and a carry that is
    # committed where a fresh one is not compiles the chunk program again
    leaves = [
        jnp.asarray(np.asarray(packed.get(f"{i:04d}", leaf))) for i, leaf in enumerate(leaves)
    ]
    return jax.tree.unflatten(treedef, leaves)


def _to_toml(config: SurpriseConfig) -> str:
    lines = []
    for section in ("run", "world", "agent"):
        lines.append(f"[{section}]")
        for key, value in dataclasses.asdict(getattr(config, section)).items():
            text = ("true" if value else "false") if isinstance(value, bool) else repr(value)
            lines.append(f"{key} = {text}")
        lines.append("")
    return "\n".join(lines)
