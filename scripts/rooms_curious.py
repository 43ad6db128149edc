"""The curious phase alone, from the pre-trained networks of a `curio rooms` run, per reward.

    python scripts/rooms_curious.py --run runs/rooms --policy imitation_curiosity \
        --reward error novelty --imitation-weight 0 1 --json ablation.json

For each reward (`learner.reward`: error, disagreement, progress, novelty) the curious phase of
`--policy` runs as `curio rooms` runs it (the run's config and keys), starting from the run's
step-0 checkpoint (`imitation_curiosity`, `dream`) or from fresh networks (`curiosity`); then the
trained Q-network drives the evaluation's runs with learning off. Printed: rooms entered in the
curious phase's own runs and in the evaluation, per run, the raw reward of the last 100
updates, and the Q-policy's agreement with the demonstrator on the held-out demonstrations
before and after the curious phase.

`--imitation-weight` λ (`[curiosity] imitation_weight`, default the run's config) keeps DQfD's
large-margin loss on the demonstrations beside the Q-loss. A run directory does not hold its
demonstrations, so they are collected again here with the run's key and config, as `curio
rooms` collected them (the same held-out split; `demo.files` recordings join the training
part); the printed agreement of the step-0 network on the held-out part says whether they are
the ones it was trained on (`final.imitation_agreement_test` in the run's metrics.json).

`--no-dagger` starts instead from the imitation before the DAgger rounds: the run's
`imitation_updates` are done again here from the run's keys on those demonstrations (the
autoencoder and forward model are the step-0 checkpoint's: imitation does not change them, so
they are what the run had then). `--evaluate-start` also drives the starting Q-network in the
evaluation with learning off, under `imitation`'s key (as `curio rooms` evaluates `imitation`)
and under the curious policy's key (the runs its evaluation after the curious phase gets), and
with the curious phase's ε (what its runs while learning would enter if learning changed
nothing).

Note: a checkpoint holds the networks, not the optimiser's state, so Adam starts afresh here,
where `curio rooms` carries the imitation's Adam state into Q-learning.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import time

import jax
import numpy as np

from curio.agents.checkpoint import Checkpointer
from curio.config import check_value
from curio.experiments import rooms
from curio.experiments.rooms.curious import concat
from curio.models import Learner, replay


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="a `curio rooms` run directory")
    parser.add_argument(
        "--policy",
        default="imitation_curiosity",
        choices=["curiosity", "imitation_curiosity", "dream"],
    )
    parser.add_argument("--reward", nargs="+", default=["error"])
    parser.add_argument("--updates", type=int, default=None, help="curious updates")
    parser.add_argument("--q-learning-rate", type=float, default=None, help="Adam's Q step")
    parser.add_argument(
        "--eta", type=float, default=None, help="η of the reward (0: no reward, a control)"
    )
    parser.add_argument(
        "--imitation-weight",
        type=float,
        nargs="+",
        default=None,
        help="λ of the large-margin loss on the demonstrations, one curious phase each",
    )
    parser.add_argument(
        "--imitation-margin", type=float, default=None, help="its margin (the config's: 0.8)"
    )
    parser.add_argument(
        "--no-dagger", action="store_true", help="start from the imitation before DAgger"
    )
    parser.add_argument(
        "--evaluate-start", action="store_true", help="evaluate the starting Q-network too"
    )
    parser.add_argument("--json", default=None, help="append the results to this JSON file")
    args = parser.parse_args()
    run = pathlib.Path(args.run)
    config = rooms.with_world_speeds(rooms.load_config(run / "config.toml"))
    if args.updates is not None:
        config = dataclasses.replace(
            config, curiosity=dataclasses.replace(config.curiosity, updates=args.updates)
        )
    bounds = rooms.RANGES["curiosity"]
    if args.imitation_margin is not None:
        check_value("--imitation-margin", args.imitation_margin, 0.0, bounds["imitation_margin"])
        config = dataclasses.replace(
            config,
            curiosity=dataclasses.replace(config.curiosity, imitation_margin=args.imitation_margin),
        )
    ph = rooms.make_setup(config)
    key = jax.random.PRNGKey(config.seed)
    k_demo, k_init, _, k_imit, k_cur, k_eval = jax.random.split(key, 6)
    t0 = time.perf_counter()
    demo, _ = rooms.collect_demonstrations(k_demo, ph, config.world.decisions(config.demo.seconds))
    test, train = rooms.split_demo(ph, demo)
    files = [
        rooms.load_demonstrations(
            f, speed_step=config.world.speed_step, max_speed=config.world.max_speed
        )
        for f in config.demo.files
    ]
    if files:
        train = concat([train, *files])
    demos = replay.add(replay.init(config.pretrain.memories), train)
    print(f"demonstrations collected again: {int(demos.size)}; {time.perf_counter() - t0:.0f} s")
    fresh = ph.learner.init(k_init)
    with Checkpointer(run / "checkpoints", max_to_keep=None) as ckpt:
        saved = ckpt.restore(0, {"model": fresh.model, "q": fresh.q})
    pretrained = fresh._replace(model=saved["model"], q=saved["q"], target_q=saved["q"])
    if args.no_dagger:  # as `rooms.imitate` starts: fresh Q-network and Adam, the run's key
        t0 = time.perf_counter()
        pretrained, _ = rooms.imitation_updates(
            k_imit,
            fresh._replace(model=saved["model"]),
            demos,
            learner=ph.learner,
            steps=config.pretrain.imitation_updates,
            batch=config.pretrain.batch,
        )
        pretrained = pretrained._replace(q_opt=fresh.q_opt)  # Adam restarts, as from step 0
        print(
            f"imitation without DAgger: {config.pretrain.imitation_updates} updates; "
            f"{time.perf_counter() - t0:.0f} s"
        )

    def agreement(q_params):
        return rooms.agreement(ph.learner, q_params, test) if test is not None else float("nan")

    before = agreement(pretrained.q)
    print(f"starting Q-network: agreement with the demonstrator on held-out states {before:.4f}")
    index = ["curiosity", "imitation_curiosity", "dream"].index(args.policy)
    k_policy = jax.random.fold_in(k_eval, rooms.POLICIES.index(args.policy))
    start_rooms = {}
    if args.evaluate_start:  # under imitation's key, and under the curious policy's
        k_imitation = jax.random.fold_in(k_eval, rooms.POLICIES.index("imitation"))
        for name, k in (("imitation", k_imitation), (args.policy, k_policy)):
            entered, _ = rooms.evaluate(k, pretrained.q, setup=ph, kind="q")
            start_rooms[name] = np.sum(np.asarray(entered), -1).astype(int).tolist()
            print(
                f"starting Q-network, evaluation under {name}'s key: "
                f"{np.mean(start_rooms[name]):.2f} {start_rooms[name]}"
            )
        # and with the curious phase's ε, learning off: what its runs while learning would
        # enter if learning changed nothing
        eps = config.curiosity.epsilon
        at_eps = rooms.make_setup(
            dataclasses.replace(
                config, evaluation=dataclasses.replace(config.evaluation, epsilon=eps)
            )
        )
        entered, _ = rooms.evaluate(k_policy, pretrained.q, setup=at_eps, kind="q")
        start_rooms[f"epsilon_{eps:g}"] = np.sum(np.asarray(entered), -1).astype(int).tolist()
        print(
            f"starting Q-network, evaluation with ε = {eps:g}: "
            f"{np.mean(start_rooms[f'epsilon_{eps:g}']):.2f} {start_rooms[f'epsilon_{eps:g}']}"
        )
    fresh_worlds = jax.vmap(ph.env_fixed.reset)(jax.random.split(k_cur, config.curiosity.worlds))
    k_run = jax.random.fold_in(k_cur, index)
    base = config.dream_learner() if args.policy == "dream" else config.learner
    weights = args.imitation_weight or [config.curiosity.imitation_weight]
    for w in weights:
        check_value("--imitation-weight", w, 0.0, bounds["imitation_weight"])
    results = []
    for reward in args.reward:
        for weight in weights:
            t0 = time.perf_counter()
            cfg = dataclasses.replace(
                config, curiosity=dataclasses.replace(config.curiosity, imitation_weight=weight)
            )
            setup = rooms.make_setup(cfg) if weight != config.curiosity.imitation_weight else ph
            changes = {"reward": reward}
            if args.q_learning_rate is not None:
                changes["q_learning_rate"] = args.q_learning_rate
            if args.eta is not None:
                check_value("--eta", args.eta, 0.0, rooms.RANGES["learner"]["eta"])
                changes["eta"] = args.eta
            lrn = Learner(dataclasses.replace(base, **changes), streams=config.curiosity.worlds)
            start = fresh if args.policy == "curiosity" else pretrained
            trained, curves, learning = rooms.curious(
                k_init,
                k_run,
                setup,
                lrn,
                start,
                fresh_worlds,
                demos=None if args.policy == "curiosity" else demos,
                name=f"{args.policy} λ={weight:g}",
                progress=True,
            )
            entered, poses = rooms.evaluate(k_policy, trained.q, setup=setup, kind="q")
            evaluation = np.sum(np.asarray(entered), -1).astype(int)
            margin = curves.get("margin_loss")
            row = {
                "run": str(run),
                "seed": config.seed,
                "policy": args.policy,
                "reward": reward,
                "q_learning_rate": lrn.config.q_learning_rate,
                "eta": lrn.config.eta,
                "imitation_weight": weight,
                "imitation_margin": cfg.curiosity.imitation_margin,
                "updates": config.curiosity.updates,
                "start": "imitation" if args.no_dagger else "step 0",
                "start_evaluation": start_rooms,
                "while_learning": learning.astype(int).tolist(),
                "evaluation": evaluation.tolist(),
                "raw_reward_last_100": float(np.mean(curves["reward"][-100:])),
                "margin_loss_last_100": None if margin is None else float(np.mean(margin[-100:])),
                "agreement_before": before,
                "agreement_after": agreement(trained.q),
                "farthest_x_m": float(np.max(np.asarray(poses)[..., 0])),
                "seconds": time.perf_counter() - t0,
            }
            results.append(row)
            print(
                f"{args.policy} reward={reward} λ={weight:g} seed {config.seed}: while "
                f"learning {np.mean(learning):.2f} {row['while_learning']}; evaluation "
                f"{np.mean(evaluation):.2f} {row['evaluation']}; raw reward "
                f"{row['raw_reward_last_100']:.4g}; held-out agreement "
                f"{before:.3f} -> {row['agreement_after']:.3f}; {row['seconds']:.0f} s",
                flush=True,
            )
    if args.json:
        path = pathlib.Path(args.json)
        earlier = json.loads(path.read_text()) if path.exists() else []
        path.write_text(json.dumps(earlier + results, indent=2))


if __name__ == "__main__":
    main()
