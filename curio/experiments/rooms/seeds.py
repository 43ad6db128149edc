"""Several seeds of the rooms experiment (`curio rooms --seeds N`) and their spread.

One seed's rooms count is an anecdote: a closed-loop run turns rounding into another draw of
the same experiment, and one network's 16-run mean moves by up to half a room with the runs' ε
draws alone. `run_seeds` runs seeds `config.seed`, …, `config.seed + N − 1` one after the
other, each into `OUT/seed_S/` as `curio rooms` with `seed = S` writes it (the same keys, so the
same numbers as that single run), in one `Setup`, so every phase compiles once for all the
seeds. Then `OUT/metrics.json` gives each policy's mean rooms per seed and their spread,
`OUT/rooms_seeds.png` draws them, and `OUT/curves_seeds.png` draws the training curves of
Figs. 4–7 over the seeds.

The seeds run in turn, not as one vmapped program: every phase is a pure function of its key
and vmaps over seeds (`tests/experiments/test_rooms_vmap.py`), but on a CPU the vmapped
networks' updates are slower to compile and to run. Measured at the test suite's tiny sizes on
the 2-core CPU machine: one curious update vmapped over 3 seeds compiled in 19 s against 6 s
for one seed, and ran in 0.21 s against 3 × 0.04 s.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re
import shutil
import time
import tomllib
from typing import Any

import numpy as np

from curio.experiments.rooms.config import RoomsConfig, to_toml, with_world_speeds
from curio.experiments.rooms.plots import _save, window_mean
from curio.experiments.rooms.run import RUN_FILES, run
from curio.experiments.rooms.view import log
from curio.experiments.rooms.worlds import make_setup

PAPER_M = 4.75  # seed B's mean rooms entered of 6 (section III)
# a single run's, and the seeds' summary figures
_SEEDS_FILES = (*RUN_FILES, "rooms_seeds.png", "curves_seeds.png")


def seed_text(text: str, seed: int) -> str:
    """A config file's text with its top-level `seed` set to `seed` (added if it has none).

    The rest of the text, comments included, is kept, so each seed's `config.toml` reads as the
    file the user wrote.
    """
    pattern = re.compile(r"^(\s*seed\s*=\s*)(-?\d+)", re.MULTILINE)
    first_table = re.search(r"^\s*\[", text, re.MULTILINE)
    head = len(text) if first_table is None else first_table.start()
    found = pattern.search(text, 0, head)
    if found is None:
        out = f"seed = {seed}\n{text}"
    else:
        out = f"{text[: found.start(2)]}{seed}{text[found.end(2) :]}"
    if tomllib.loads(out).get("seed") != seed:  # a form the pattern does not know
        raise ValueError(f"could not set seed = {seed} in the config's text")
    return out


def spread(per_seed: list[float]) -> dict[str, Any]:
    """A policy's mean rooms per seed, summarised over the seeds (sd with ddof 1)."""
    x = np.asarray(per_seed, np.float64)
    return {
        "per_seed": [float(v) for v in x],
        "mean": float(x.mean()),
        "sd": float(x.std(ddof=1)) if len(x) > 1 else 0.0,
        "min": float(x.min()),
        "max": float(x.max()),
        "seeds_reaching_paper_M": int(np.sum(x >= PAPER_M)),
        "seeds": len(x),
    }


def seeds_metrics(per_seed: dict[int, dict[str, Any]], timings: dict[str, Any]) -> dict[str, Any]:
    """The top-level metrics.json of a several-seed run, from each seed's metrics."""
    seeds = sorted(per_seed)
    first = per_seed[seeds[0]]
    out: dict[str, Any] = {"seeds": seeds, "paper_M": PAPER_M, "runs_per_seed": {}}
    for table in ("rooms", "rooms_while_learning"):
        out[table] = {
            policy: spread([per_seed[s][table][policy]["mean"] for s in seeds])
            for policy, entry in first[table].items()
            if entry["runs"]
        }
        out["runs_per_seed"][table] = {p: e["runs"] for p, e in first[table].items()}
    out["random_rate"] = spread([per_seed[s]["random_rate"] for s in seeds])
    out["timings_s"] = timings
    return out


def rooms_seeds_plot(out: pathlib.Path, summary: dict[str, Any]) -> None:
    """`rooms_seeds.png`: each seed's mean rooms per policy, and the mean ± sd over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary["rooms"])
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7, 3.8))
    learning = summary["rooms_while_learning"]
    for side, label, table, color in (
        (-1, "evaluation (learning off)", summary["rooms"], "tab:blue"),
        (1, "the curious phase's own runs", learning, "tab:orange"),
    ):
        for i, name in enumerate(names):
            entry = table.get(name)
            if entry is None:
                continue
            offset = side * 0.18 if name in learning else 0.0
            values = np.asarray(entry["per_seed"])
            jitter = np.linspace(-0.06, 0.06, len(values)) if len(values) > 1 else np.zeros(1)
            ax.plot(x[i] + offset + jitter, values, "o", ms=3, color=color, alpha=0.6)
            ax.errorbar(
                x[i] + offset,
                entry["mean"],
                yerr=entry["sd"],
                fmt="_",
                ms=14,
                capsize=4,
                color=color,
                label=label,
            )
            label = None
    ax.axhline(PAPER_M, color="tab:red", ls="--", label=f"paper, M = {PAPER_M}")
    ax.set_xticks(x, names)
    seeds = summary["seeds"]
    ax.set(
        ylim=(-0.2, 6.5),
        ylabel="rooms entered of 6\n(a seed's mean of its runs; mean ± sd over seeds)",
        title=f"{len(seeds)} seeds ({seeds[0]}–{seeds[-1]}), each dot one seed",
    )
    ax.tick_params(axis="x", rotation=20)
    ax.legend(loc="lower right", fontsize=8)
    _save(fig, out / "rooms_seeds.png")


def curves_seeds_plot(out: pathlib.Path, run_dirs: list[pathlib.Path]) -> bool:
    """`curves_seeds.png`: Figs. 4–7 (imitation loss, autoencoder loss, the curious phase's
    Q-loss and forward-model error) over the seeds: per curve the median over the seeds of its
    100-update means, and a band from the lowest seed's to the highest's.

    Returns whether it was drawn: False, and nothing written, when a run has no `curves.npz`.
    """
    paths = [pathlib.Path(d) / "curves.npz" for d in run_dirs]
    if not paths or not all(p.exists() for p in paths):
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    loaded = []
    for path in paths:
        with np.load(path) as z:
            loaded.append({k: z[k] for k in z.files})
    curious = sorted(
        k[: -len("_q_loss")] for k in loaded[0] if k.endswith("_q_loss") and len(loaded[0][k])
    )
    window = 100

    def band(ax, key, label, color, at=None):
        series = [np.asarray(run[key], np.float64) for run in loaded if key in run]
        if not series or not all(len(s) for s in series):
            return
        size = min(len(s) for s in series)
        if at is None:  # per-update values: their 100-update means
            rows = np.stack([window_mean(s[:size], window) for s in series])
            x = np.arange(rows.shape[1]) * window
        else:  # already sampled at `at`
            rows, x = np.stack([s[:size] for s in series]), np.asarray(loaded[0][at])[:size]
        ax.plot(x, np.median(rows, axis=0), color=color, label=label)
        if len(rows) > 1:
            ax.fill_between(x, rows.min(axis=0), rows.max(axis=0), color=color, alpha=0.2, lw=0)

    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5))
    (a4, a5), (a6, a7) = axes
    band(a4, "imitation_loss", "imitation", "tab:blue")
    a4.set(
        xlabel="imitation update (DAgger rounds' after the plain ones)",
        ylabel="½‖targets − Q(s, ·)‖²",
        title="Fig. 4: imitation loss",
    )
    band(a5, "ae_train", "train", "tab:blue")
    band(a5, "ae_test", "test", "tab:orange", at="ae_test_at")
    a5.set(
        xlabel="pre-training update",
        ylabel="½‖s − φ′(φ(s))‖² per frame",
        title="Fig. 5: autoencoder loss",
    )
    colors = dict(zip(curious, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    for policy in curious:
        band(a6, f"{policy}_q_loss", policy, colors[policy])
        band(a7, f"{policy}_fm_loss", policy, colors[policy])
    a6.set(xlabel="curious update", ylabel="½(y − Q(s, a))²", title="Fig. 6: Q-loss while curious")
    a7.set(
        xlabel="curious update",
        ylabel="½‖φ(s′) − θ(φ(s), a)‖²",
        title="Fig. 7: forward-model prediction error",
    )
    for ax in axes.flat:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle(
        f"{len(paths)} seeds: the median of each seed's 100-update means, the band from the "
        "lowest seed's to the highest's",
        fontsize=10,
    )
    _save(fig, out / "curves_seeds.png")
    return True


def run_seeds(
    config: RoomsConfig,
    out: str | pathlib.Path,
    seeds: int,
    *,
    overwrite: bool = False,
    resume: bool = False,
    config_text: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run seeds `config.seed` … `config.seed + seeds − 1`, each into `out/seed_S/`.

    Args:
      config: the experiment; its `seed` is the first seed.
      out: the directory of the seeds' run directories, their `metrics.json`,
        `rooms_seeds.png` and `curves_seeds.png` (`curves_seeds_plot`).
      seeds: how many seeds, at least 1.
      overwrite: replace what an earlier run left in `out` (otherwise that is an error and
        nothing in `out` is touched).
      resume: keep the seeds an earlier run of the same config finished (their `metrics.json`
        written, their `config.toml` this seed's text) and run the others (a seed directory
        without its `metrics.json` is run again from the start).
      config_text: the TOML text each seed's `config.toml` is written from, its `seed` set to
        the seed's (default: written from `config`).
      progress: progress lines on stderr.

    Returns:
      the summary written to `out/metrics.json`: per policy, each seed's mean rooms entered
      (`rooms`: learning off; `rooms_while_learning`: the curious phase's own runs), their
      mean, sd, min and max, and how many seeds reach the paper's M = 4.75.
    """
    if seeds < 1:
        raise ValueError(f"seeds must be at least 1, got {seeds}")
    if overwrite and resume:
        raise ValueError("overwrite and resume exclude each other: choose one")
    config = with_world_speeds(config)
    out = pathlib.Path(out)
    text = config_text if config_text is not None else to_toml(config)
    texts = {config.seed + i: seed_text(text, config.seed + i) for i in range(seeds)}

    def finished(seed: int) -> bool:
        run_dir = out / f"seed_{seed}"
        saved = run_dir / "config.toml"
        return (
            (run_dir / "metrics.json").exists()
            and saved.exists()
            and (saved.read_text() == texts[seed])
        )

    kept = {seed for seed in texts if resume and finished(seed)}
    earlier = [out / n for n in _SEEDS_FILES if (out / n).exists()]
    earlier += sorted(p for p in out.glob("seed_*") if p.is_dir()) if out.is_dir() else []
    if resume:
        wanted = {f"seed_{seed}" for seed in texts}
        others = [p for p in earlier if p.name.startswith("seed_") and p.name not in wanted]
        if others:
            raise ValueError(
                f"{out} holds seeds this run does not ({', '.join(p.name for p in others)}); "
                "resume with the same config and --seeds, or choose another --out"
            )
        kept_dirs = {f"seed_{seed}" for seed in kept}
        earlier = [p for p in earlier if p.name not in kept_dirs]
    elif earlier and not overwrite:
        raise ValueError(
            f"{out} already holds a run; replace it with --overwrite, finish it with --resume, "
            "or choose another --out"
        )
    for path in earlier:
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    setup = make_setup(config)
    per_seed: dict[int, dict[str, Any]] = {}
    seconds: list[float] = []
    for i, (seed, seed_config_text) in enumerate(texts.items()):
        if seed in kept:
            per_seed[seed] = json.loads((out / f"seed_{seed}" / "metrics.json").read_text())
            log(progress, f"seed {seed} ({i + 1} of {seeds}): finished before, kept")
            continue
        t0 = time.perf_counter()
        log(progress, f"seed {seed} ({i + 1} of {seeds}) into {out / f'seed_{seed}'}")
        per_seed[seed] = run(
            dataclasses.replace(config, seed=seed),
            out / f"seed_{seed}",
            config_text=seed_config_text,
            progress=progress,
            setup=setup,
        )
        seconds.append(time.perf_counter() - t0)
        left = sum(1 for s in list(texts)[i + 1 :] if s not in kept)
        log(
            progress,
            f"seed {seed} done in {seconds[-1]:.0f} s; about {np.mean(seconds) * left:.0f} s to go",
        )
    timings = {"total": time.perf_counter() - started, "per_seed_run_here": seconds}
    summary = seeds_metrics(per_seed, timings)
    (out / "metrics.json").write_text(json.dumps(summary, indent=2))
    rooms_seeds_plot(out, summary)
    curves_seeds_plot(out, [out / f"seed_{seed}" for seed in texts])
    return summary
