"""Several seeds of the rooms experiment: `curio rooms --seeds N` and `rooms.run_seeds`.

CI runs the seeds' machinery (the seed directories and their config text, the summary, resuming
and refusing) with each seed's run stood in for by a stub that writes what `run` writes, and a
real `run` refusing a setup built for another config; the whole experiment over two seeds,
each seed equal to its single run, is the long form (about 40 s of compiles), under
`make test-slow`.
"""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from curio import cli
from curio.experiments import rooms
from curio.experiments.rooms import seeds as seeds_module
from tests.experiments.test_rooms import TINY, _write
from tests.helpers import long_form

# the tiny config without DAgger or a curious phase: the seeds' machinery, not the phases, is
# tested here (test_rooms.py runs every phase end to end)
FAST = TINY.replace(
    'policies = ["random", "demonstrator", "imitation", "imitation_curiosity"]',
    'policies = ["random", "imitation"]',
).replace("dagger_rounds = 1", "dagger_rounds = 0")
assert FAST.count("dagger_rounds = 0") == 1 and 'policies = ["random", "imitation"]' in FAST


def test_seed_text_sets_the_top_level_seed_and_keeps_the_rest():
    text = "# my run\nseed = 3   # the key\n\n[demo]\nworlds = 4\n"
    assert rooms.seed_text(text, 12) == "# my run\nseed = 12   # the key\n\n[demo]\nworlds = 4\n"
    assert rooms.seed_text("[demo]\nworlds = 4\n", 5) == "seed = 5\n[demo]\nworlds = 4\n"
    # a `seed` inside a table is not the experiment's
    inside = "[demo]\nseed = 9\n"
    out = rooms.seed_text(inside, 2)
    assert tomllib.loads(out) == {"seed": 2, "demo": {"seed": 9}}


def _stub_run(calls):
    """A stand-in for `rooms.run`: the seed's metrics (its mean rooms its seed), written where
    `run` writes them, with the config text it was given."""

    def run(config, out, *, config_text=None, progress=True, setup=None, overwrite=False):
        calls.append((config.seed, setup))
        out.mkdir(parents=True)
        (out / "config.toml").write_text(config_text)
        entry = {"mean": float(config.seed % 7), "runs": 2}
        metrics = {
            "rooms": {"random": {"mean": 0.0, "runs": 2}, "imitation": entry},
            "rooms_while_learning": {"imitation_curiosity": {"mean": 5.0, "runs": 0}},
            "random_rate": 0.0,
        }
        (out / "metrics.json").write_text(json.dumps(metrics))
        rng = np.random.default_rng(config.seed)  # the curves a run saves, Figs. 4–7's
        np.savez(
            out / "curves.npz",
            imitation_loss=rng.random(300),
            ae_train=rng.random(200),
            ae_test=rng.random(4),
            ae_test_at=np.arange(4) * 50,
            imitation_curiosity_q_loss=rng.random(250),
            imitation_curiosity_fm_loss=rng.random(250),
        )
        return metrics

    return run


def test_the_seeds_machinery_dirs_texts_spread_resume_and_refusals(tmp_path, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(seeds_module, "run", _stub_run(calls))
    config_path = _write(tmp_path, FAST)
    out = tmp_path / "seeds"
    args = ["rooms", "--config", str(config_path), "--out", str(out), "--quiet", "--seeds", "3"]
    assert cli.main(args) == 0
    assert [seed for seed, _ in calls] == [3, 4, 5]
    assert len({id(setup) for _, setup in calls}) == 1  # one Setup, one compile, for every seed
    for seed in (3, 4, 5):
        assert (out / f"seed_{seed}" / "config.toml").read_text() == rooms.seed_text(FAST, seed)
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["seeds"] == [3, 4, 5]
    assert summary["rooms"]["imitation"]["per_seed"] == [3.0, 4.0, 5.0]
    assert summary["rooms"]["imitation"]["mean"] == pytest.approx(4.0)
    assert summary["rooms"]["imitation"]["sd"] == pytest.approx(1.0)
    assert summary["rooms"]["imitation"]["seeds_reaching_paper_M"] == 1  # 5.0 only
    assert summary["rooms_while_learning"] == {}  # a policy with no runs is left out
    assert (out / "rooms_seeds.png").stat().st_size > 1000
    assert (out / "curves_seeds.png").stat().st_size > 1000  # Figs. 4–7 over the seeds
    printed = capsys.readouterr().out
    assert "seeds 3–5" in printed and " 1/3" in printed
    # a used directory is refused and left as it was
    before = (out / "metrics.json").read_bytes()
    assert cli.main(args) == 2
    assert "--resume" in capsys.readouterr().err and (out / "metrics.json").read_bytes() == before
    # resuming keeps the seeds that finished under the same text and runs the rest
    (out / "seed_4" / "metrics.json").unlink()
    (out / "seed_5" / "config.toml").write_text("seed = 5\n")  # another config's seed
    calls.clear()
    assert cli.main([*args, "--resume"]) == 0
    assert [seed for seed, _ in calls] == [4, 5]
    resumed = json.loads((out / "metrics.json").read_text())
    assert resumed["rooms"] == summary["rooms"]
    assert len(resumed["timings_s"]["per_seed_run_here"]) == 2
    # resuming with fewer seeds than --out holds, or beside --overwrite, is refused
    calls.clear()
    assert cli.main([*args[:-1], "2", "--resume"]) == 2
    assert "seed_5" in capsys.readouterr().err and calls == []
    assert cli.main([*args, "--resume", "--overwrite"]) == 2
    assert "exclude each other" in capsys.readouterr().err
    assert cli.main([*args[:-1], "1", "--resume"]) == 2
    assert "--resume is for --seeds" in capsys.readouterr().err
    # --overwrite runs every seed again
    assert cli.main([*args, "--overwrite"]) == 0 and [s for s, _ in calls] == [3, 4, 5]


def test_the_curves_figure_is_left_out_when_a_run_has_no_curves(tmp_path):
    (tmp_path / "seed_0").mkdir()
    assert seeds_module.curves_seeds_plot(tmp_path, [tmp_path / "seed_0"]) is False
    assert not (tmp_path / "curves_seeds.png").exists()


@long_form
def test_seeds_run_in_turn_each_as_its_own_run_and_their_spread_is_written(tmp_path, capsys):
    config_path = _write(tmp_path, FAST)
    out = tmp_path / "seeds"
    args = ["rooms", "--config", str(config_path), "--out", str(out), "--quiet", "--seeds", "2"]
    assert cli.main(args) == 0
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["seeds"] == [3, 4]
    for seed in (3, 4):
        saved = (out / f"seed_{seed}" / "config.toml").read_text()
        assert saved == rooms.seed_text(FAST, seed)  # the user's text, the seed's key
        assert rooms.load_config(out / f"seed_{seed}" / "config.toml").seed == seed
    per_seed = {s: json.loads((out / f"seed_{s}" / "metrics.json").read_text()) for s in (3, 4)}
    for policy in ("random", "imitation"):
        entry = summary["rooms"][policy]
        means = [per_seed[s]["rooms"][policy]["mean"] for s in (3, 4)]
        assert entry["per_seed"] == means and entry["seeds"] == 2
        assert entry["mean"] == pytest.approx(np.mean(means))
        assert entry["sd"] == pytest.approx(np.std(means, ddof=1))
        assert entry["seeds_reaching_paper_M"] == sum(m >= 4.75 for m in means)
    assert summary["rooms_while_learning"] == {}  # no curious phase in this config
    assert (out / "rooms_seeds.png").stat().st_size > 1000
    assert (out / "curves_seeds.png").stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "seeds 3–4" in printed and "imitation" in printed and "/2" in printed
    # a seed of the set is the single run of that seed: the same keys, the same numbers
    single = _write(tmp_path, rooms.seed_text(FAST, 4), "single.toml")
    assert (
        cli.main(["rooms", "--config", str(single), "--out", str(tmp_path / "one"), "--quiet"]) == 0
    )
    alone = json.loads((tmp_path / "one" / "metrics.json").read_text())
    for policy in ("random", "imitation"):
        assert alone["rooms"][policy]["per_run"] == per_seed[4]["rooms"][policy]["per_run"]
    np.testing.assert_array_equal(
        np.load(tmp_path / "one" / "curves.npz")["imitation_loss"],
        np.load(out / "seed_4" / "curves.npz")["imitation_loss"],
    )
    # a used directory is refused and left as it was; --seeds below 1 is refused
    before = (out / "metrics.json").read_bytes()
    assert cli.main(args) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "metrics.json").read_bytes() == before
    assert cli.main([*args[:-1], "0", "--overwrite"]) == 2
    assert "--seeds must be at least 1" in capsys.readouterr().err
    assert (out / "metrics.json").read_bytes() == before


def test_a_setup_for_another_config_is_refused(tmp_path):
    setup = rooms.make_setup(rooms.with_world_speeds(rooms.load_config(_write(tmp_path, FAST))))
    longer = rooms.load_config(_write(tmp_path, FAST.replace("runs = 2", "runs = 3"), "l.toml"))
    with pytest.raises(ValueError, match="only the seed may differ"):
        rooms.run(longer, tmp_path / "r", setup=setup, progress=False)
    assert not (tmp_path / "r").exists()
