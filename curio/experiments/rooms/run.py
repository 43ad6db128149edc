"""A whole rooms run (`run`): demonstrations, pre-training, the curious phase, evaluation, then
metrics.json, curves, checkpoints and figures; and `imitation_stages`, imitation and DAgger
alone under the same keys.

The run's key splits six ways: (demonstrations, the learner's initialisation, the model's
pre-training, imitation, the curious phase, evaluation).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil
import time
from typing import Any

import jax
import numpy as np

from curio.experiments.rooms.config import POLICIES, RoomsConfig, to_toml, with_world_speeds
from curio.experiments.rooms.curious import concat, curious
from curio.experiments.rooms.demonstrations import collect_demonstrations, load_demonstrations
from curio.experiments.rooms.evaluation import evaluate
from curio.experiments.rooms.metrics import build_metrics
from curio.experiments.rooms.plots import draw_figures
from curio.experiments.rooms.pretraining import agreement as agreement_with
from curio.experiments.rooms.pretraining import (
    flat,
    imitate,
    model_updates,
    split_demo,
)
from curio.experiments.rooms.view import log
from curio.experiments.rooms.worlds import Setup, make_setup
from curio.models import replay
from curio.models.learner import LearnerState

# what a run directory holds that marks it as used (`--overwrite` replaces them)
RUN_FILES = ("checkpoints", "metrics.json", "curves.npz")


def imitation_stages(config: RoomsConfig) -> dict[str, dict[str, Any]]:
    """Imitation alone, evaluated after the plain updates and after each DAgger round.

    The same demonstrations, keys and evaluation as `run` (the autoencoder is not trained:
    imitation does not use it), plus `random` and `demonstrator` under the same keys.

    Returns:
      {stage: {"rooms": rooms entered per run [runs], "agreement": held-out agreement,
      "on_policy": agreement on the states the policy drove to in the rounds so far}}, the
      stages "random", "demonstrator", "imitation", "dagger_1", ….
    """
    config = with_world_speeds(config)
    setup = make_setup(config)
    pc, w = config.pretrain, config.world
    k_demo, k_init, _, k_imit, _, k_eval = jax.random.split(jax.random.key(config.seed), 6)
    demo, _ = collect_demonstrations(k_demo, setup, w.decisions(config.demo.seconds))
    test, train = split_demo(setup, demo)
    memory = replay.add(replay.init(pc.memories), train)
    state = setup.learner.init(k_init)
    out: dict[str, dict[str, Any]] = {}

    def rooms_of(name, kind, q_params):
        k = jax.random.fold_in(k_eval, POLICIES.index(name))
        entered, _ = evaluate(k, q_params, setup=setup, kind=kind)
        return np.sum(np.asarray(entered), -1).astype(int).tolist()

    for name in ("random", "demonstrator"):
        out[name] = {"rooms": rooms_of(name, name, state.q), "agreement": 1.0, "on_policy": []}

    def stage(name, st, on_policy):
        agreement = agreement_with(setup.learner, st.q, test) if test is not None else float("nan")
        out[name] = {
            "rooms": rooms_of("imitation", "q", st.q),
            "agreement": agreement,
            "on_policy": on_policy,
        }

    imitate(k_imit, setup, state, memory, stage=stage)
    return out


def run(
    config: RoomsConfig,
    out: str | pathlib.Path,
    *,
    overwrite: bool = False,
    config_text: str | None = None,
    progress: bool = True,
    setup: Setup | None = None,
) -> dict[str, Any]:
    """Run every phase and write the run directory.

    `out` gets `config.toml`, `config.json`, orbax checkpoints in `checkpoints/` (step 0: the
    pre-trained learner; step 1: every trained learner by policy), `curves.npz`,
    `fig4_imitation_loss.png`, `fig5_autoencoder_loss.png`, `fig6_q_loss.png`,
    `fig7_prediction_error.png`, `rooms.png` (rooms entered per policy), `trajectories.png`
    and `metrics.json`.

    Args:
      config: the experiment.
      out: the run directory.
      overwrite: replace a run already in `out` (otherwise that is an error and nothing in
        `out` is touched).
      config_text: the TOML text to save (default: written from `config`).
      progress: per-phase progress lines on stderr.
      setup: the `Setup` to run in, built by `make_setup` from this config or one that differs
        only in `seed` (several seeds then share its compiled programs); default: built here.

    Returns:
      the metrics dict.

    Raises:
      ValueError: `out` already holds a run and `overwrite` is not set, or `setup` was built
        for a config that differs from this one in more than its seed.
    """
    from curio.agents.checkpoint import Checkpointer

    config = with_world_speeds(config)
    if setup is not None and setup.config != dataclasses.replace(config, seed=setup.config.seed):
        raise ValueError("setup was built for another config (only the seed may differ)")
    out = pathlib.Path(out)
    earlier = [out / n for n in RUN_FILES if (out / n).exists()]
    if earlier and not overwrite:
        raise ValueError(
            f"{out} already holds a run; replace it with --overwrite or choose another --out"
        )
    files = [
        load_demonstrations(f, speed_step=config.world.speed_step, max_speed=config.world.max_speed)
        for f in config.demo.files
    ]
    for path in earlier:
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.toml").write_text(config_text or to_toml(config))
    (out / "config.json").write_text(json.dumps(dataclasses.asdict(config), indent=2))

    timings: dict[str, float] = {}
    started = time.perf_counter()
    setup = setup if setup is not None else make_setup(config)
    w, pc, cc = config.world, config.pretrain, config.curiosity
    key = jax.random.key(config.seed)
    k_demo, k_init, k_model, k_imit, k_cur, k_eval = jax.random.split(key, 6)

    # 1. demonstrations
    t0 = time.perf_counter()
    demo_steps = w.decisions(config.demo.seconds)
    demo, demo_entered = collect_demonstrations(k_demo, setup, demo_steps)
    test, train = split_demo(setup, demo)
    if files:
        train = concat([train, *files])
    memory = replay.add(replay.init(pc.memories), train)
    timings["demonstrations"] = time.perf_counter() - t0
    demo_rooms = float(np.mean(np.sum(np.asarray(demo_entered), axis=-1)))
    log(
        progress,
        f"demonstrations: {config.demo.worlds} worlds × {demo_steps} decisions "
        f"({int(memory.size)} memories, {sum(len(f.action) for f in files)} from "
        f"files); {timings['demonstrations']:.1f} s",
    )

    # 2. pre-training: the curiosity module, then imitation
    t0 = time.perf_counter()
    learner = setup.learner
    fresh = learner.init(k_init)
    state = fresh
    test_images = (test.image if test is not None else train.image)[:: max(1, 1)][:512]
    ae_train, fm_train, ae_test, test_at = [], [], [], []
    done = 0
    test_loss = jax.jit(learner.ae_loss)  # made once: a new jit wrapper each time retraces
    keys = jax.random.split(k_model, max(1, -(-pc.model_updates // pc.test_every)))
    for i in range(len(keys)):
        steps = min(pc.test_every, pc.model_updates - done)
        if steps <= 0:
            break
        state, (a_l, f_l) = model_updates(
            keys[i], state, memory, learner=learner, steps=steps, batch=pc.batch
        )
        done += steps
        ae_train.append(np.asarray(a_l))
        fm_train.append(np.asarray(f_l))
        ae_test.append(float(test_loss(state.model, test_images)))
        test_at.append(done)
    ae_train = np.concatenate(ae_train) if ae_train else np.zeros(0)
    fm_train = np.concatenate(fm_train) if fm_train else np.zeros(0)
    timings["pretrain_model"] = time.perf_counter() - t0
    log(
        progress,
        f"pre-training the autoencoder and forward model: {pc.model_updates} updates; "
        f"{timings['pretrain_model']:.1f} s",
    )
    t0 = time.perf_counter()
    state, imit_loss, on_policy = imitate(k_imit, setup, state, memory, progress=progress)
    timings["pretrain_imitation"] = time.perf_counter() - t0
    n_test = setup.held_out_worlds
    agreement = {
        "on_policy": on_policy,
        "test": agreement_with(learner, state.q, test) if test is not None else float("nan"),
        "train": agreement_with(
            learner, state.q, flat(jax.tree.map(lambda x: x[n_test:][:, :200], demo))
        ),
    }
    log(
        progress,
        f"imitation: {pc.imitation_updates} updates"
        + (f" and {pc.dagger_rounds} DAgger rounds" if pc.dagger_rounds else "")
        + ", agreement with the demonstrator "
        f"{agreement['test']:.3f} on held-out states; "
        f"{timings['pretrain_imitation']:.1f} s",
    )
    pretrained = state

    # 3. curiosity
    wanted = config.evaluation.policies
    starts = {
        "curiosity": (setup.curious_learner, fresh),
        "imitation_curiosity": (setup.curious_learner, pretrained),
        "dream": (setup.dream_learner, pretrained),
    }
    trained: dict[str, LearnerState] = {"imitation": pretrained}
    curves: dict[str, dict[str, np.ndarray]] = {}
    learning_rooms: dict[str, np.ndarray] = {}  # rooms entered in each run of the curious phase
    fresh_worlds = jax.vmap(setup.env_fixed.reset)(jax.random.split(k_cur, cc.worlds))
    for index, (name, (lrn, start)) in enumerate(starts.items()):
        if name not in wanted:
            continue
        t0 = time.perf_counter()
        k_run = jax.random.fold_in(k_cur, index)
        # the demonstrations feed the large-margin loss (`curiosity.imitation_weight`) of the
        # learners that start from the imitation; `curiosity` has seen none
        trained[name], curves[name], learning_rooms[name] = curious(
            k_init,
            k_run,
            setup,
            lrn,
            start,
            fresh_worlds,
            demos=None if name == "curiosity" else memory,
            name=name,
            progress=progress,
        )
        timings[name] = time.perf_counter() - t0

    with Checkpointer(out / "checkpoints", max_to_keep=None) as ckpt:
        ckpt.save(0, {"model": pretrained.model, "q": pretrained.q})
        ckpt.save(1, {n: {"model": s.model, "q": s.q} for n, s in trained.items()})

    # 4. evaluation
    ev = config.evaluation
    rooms: dict[str, np.ndarray] = {}
    poses: dict[str, np.ndarray] = {}
    for name in wanted:
        t0 = time.perf_counter()
        kind = name if name in ("random", "demonstrator") else "q"
        q_params = trained[name].q if kind == "q" else pretrained.q
        # each policy its own key whatever else is evaluated, so that its runs do not change
        # with the list (rooms entered vary a lot with the runs' ε draws alone)
        k_policy = jax.random.fold_in(k_eval, POLICIES.index(name))
        entered, path = evaluate(k_policy, q_params, setup=setup, kind=kind)
        rooms[name] = np.asarray(entered)
        poses[name] = np.asarray(path)
        timings[f"eval_{name}"] = time.perf_counter() - t0
        log(
            progress,
            f"evaluation {name}: {np.sum(rooms[name], -1).mean():.2f} rooms of 6 "
            f"(mean of {ev.runs}); {timings[f'eval_{name}']:.1f} s",
        )

    timings["total"] = time.perf_counter() - started
    metrics = build_metrics(
        config,
        rooms,
        ae_train,
        fm_train,
        ae_test,
        imit_loss,
        curves,
        agreement,
        demo_rooms,
        timings,
        learning_rooms,
    )
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    np.savez_compressed(
        out / "curves.npz",
        ae_train=ae_train,
        fm_train=fm_train,
        ae_test=np.asarray(ae_test),
        ae_test_at=np.asarray(test_at),
        imitation_loss=imit_loss,
        **{f"{p}_{k}": v for p, c in curves.items() for k, v in c.items()},
        **{f"rooms_{p}": v for p, v in rooms.items()},
        **{f"rooms_while_learning_{p}": v for p, v in learning_rooms.items()},
    )
    log(progress, "drawing the figures")
    draw_figures(out, config, ae_train, ae_test, test_at, imit_loss, curves, rooms, poses, metrics)
    log(progress, f"done in {timings['total']:.0f} s")
    return metrics
