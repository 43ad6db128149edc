"""curio replay: the agent's GVFs rerun exactly over a log, gaps skipped, new hordes on it."""

from __future__ import annotations

import json
import pathlib

import jax.numpy as jnp
import numpy as np
import pytest

from curio.agents.surprise import AgentConfig, SurpriseAgent
from curio.cli import main
from curio.core import behavior, horde, horde_compiled
from curio.core.fast_horde import FastHorde
from curio.experiments import replay

STEPS = 240


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "log"
    return replay.simulate_log(out, steps=STEPS, chunk_records=50)


@pytest.mark.parametrize("engine", ["exact", "scan", "compiled"])
def test_the_agents_gvfs_replay_to_the_logged_delta(log_dir, engine):
    if engine == "compiled" and not horde_compiled.available():
        pytest.skip("needs numba (curio[replay])")
    tr = replay.load_transitions(log_dir)
    assert len(tr) == STEPS + 1 and tr.skipped == 0  # the initial features, then every cycle
    agent = SurpriseAgent(AgentConfig())
    # three whole chunks: the carry crosses two chunk boundaries, and one loop shape compiles
    # (a ragged last chunk would compile a second one)
    result = replay.replay(tr, agent.horde, agent.pi, chunk=STEPS // 3, engine=engine)
    assert result.steps == STEPS and result.delta.shape == (STEPS, 2)
    assert np.any(np.abs(result.delta) > 0)  # something was learned and compared
    if engine == "exact":  # Horde.update itself: the very numbers the agent logged
        assert result.max_delta_error == 0.0
    else:  # the same arithmetic, summed in another order
        assert result.max_delta_error < 1e-6 * (1 + np.abs(result.delta).max())


def test_a_lost_chunk_cuts_the_stream_there(log_dir, tmp_path, capsys):
    import shutil

    copy = tmp_path / "log"
    shutil.copytree(log_dir, copy)
    chunks = sorted(p for p in copy.iterdir() if p.name.startswith("chunk"))
    chunks[1].unlink()  # cycles 50-99 lost
    tr = replay.load_transitions(copy)
    assert len(tr) == STEPS + 1 - 50
    assert tr.skipped == 1 and np.isnan(tr.mu).sum() == 1  # only the jump over the gap
    agent = SurpriseAgent(AgentConfig())
    result = replay.replay(tr, agent.horde, agent.pi)
    assert np.all(np.isfinite(result.delta))
    assert bool(np.asarray(result.last.skipped).any()) is False
    # the loss is said by cycle range, and δ is checked only before it: after the gap the robot
    # had learned from the 50 cycles the log lost, so the replay's δ differs there
    assert tr.lost == ("gap: records 50..99 (50) are missing",)
    assert tr.check_until == 51  # the initial features and cycles 0-49
    exact = replay.replay(tr, agent.horde, agent.pi, engine="exact")
    assert exact.max_delta_error == 0.0
    after = np.abs(exact.delta[51:] - tr.delta[51 : exact.steps])
    assert np.nanmax(after) > 0  # what the check would have wrongly blamed on the replay
    assert main(["replay", str(copy), "--engine", "exact"]) == 0
    printed = capsys.readouterr().out
    assert "the log: gap: records 50..99 (50) are missing" in printed
    assert "checked over the first 51 rows only" in printed


def test_held_cycles_replay_as_the_live_agent_learned_them(tmp_path):
    # the wheels held for cycles 30-39 and 100: the agent learns each as the stop they did
    out = replay.simulate_log(
        tmp_path / "log", steps=STEPS, chunk_records=50, holds=((30, 40), (100, 101))
    )
    from curio import log as robot_log

    records = robot_log.read(out).records
    held = np.r_[30:40, 100]
    np.testing.assert_array_equal(np.flatnonzero(records["stopped"]), held)
    np.testing.assert_array_equal(records["command"][held], 0.0)
    assert np.all(records["action"][held] != behavior.STOP)  # the behaviour chose to drive
    tr = replay.load_transitions(out)
    assert tr.skipped == 0  # learned from, not skipped
    # row c + 1 is cycle c (row 0: the initial features): the transition from a held cycle
    # is learned with the stop, μ = 1, and every other one with the action chosen
    np.testing.assert_array_equal(tr.action[held + 1], behavior.STOP)
    np.testing.assert_array_equal(tr.mu[held + 1], 1.0)
    others = np.setdiff1d(np.arange(STEPS - 1), held)
    np.testing.assert_array_equal(tr.action[others + 1], records["action"][others])
    np.testing.assert_array_equal(tr.mu[others + 1], records["mu"][others])
    agent = SurpriseAgent(AgentConfig())
    exact = replay.replay(tr, agent.horde, agent.pi, engine="exact")
    assert exact.max_delta_error == 0.0 and tr.check_until is None  # every row, holds included
    assert np.abs(exact.delta[held + 1]).max() > 0  # δ after the holds was compared, not 0 = 0


def test_an_older_log_without_the_executed_action_skips_its_held_cycles(log_dir, tmp_path):
    from curio import log as robot_log

    lg = robot_log.read(log_dir)
    out = tmp_path / "held"
    with robot_log.Writer(out, lg.meta, chunk_records=100) as w:
        for t in range(len(lg)):
            record = {k: v[t] for k, v in lg.records.items() if not k.startswith("learned_")}
            record["stopped"] = np.bool_(30 <= t < 40)
            w.append(record)
    (out / "initial.json").write_text((log_dir / "initial.json").read_text())
    tr = replay.load_transitions(out)
    # as its agent learned: nothing from a held cycle (μ NaN, the traces cut)
    assert tr.skipped == 10 and np.isnan(tr.mu[31:41]).all()


def test_a_wide_horde_learns_the_same_with_the_fast_path(log_dir):
    tr = replay.load_transitions(log_dir)
    spec, pi = replay.wide_spec(tr, 60)
    assert 45 <= len(spec.questions) <= 75
    plain = replay.replay(tr, horde.Horde(spec), pi)
    fast = replay.replay(tr, FastHorde(spec, window=8), pi)
    scale = 1 + np.abs(plain.delta).max()
    np.testing.assert_allclose(fast.delta, plain.delta, rtol=1e-3, atol=1e-3 * scale)


def test_mismatched_horde_is_refused(log_dir):
    tr = replay.load_transitions(log_dir)
    spec = horde.product_spec(
        signals=("current",), policies=("p",), gammas=(0.5,), features={"pixels": (99, 3)}
    )
    with pytest.raises(ValueError, match="feature group"):
        replay.replay(tr, horde.Horde(spec), jnp.ones((1, 5)) / 5)


def test_cli_replays_and_reports(log_dir, tmp_path, capsys):
    out = tmp_path / "figures.json"
    assert main(["replay", str(log_dir), "--json", str(out), "--chunk", "100"]) == 0
    figures = json.loads(out.read_text())
    assert figures["transitions"] == STEPS and figures["gvfs"] == 2
    assert figures["max_delta_error"] < 1e-3 and figures["real_time_factor"] > 0
    assert "final Z" in capsys.readouterr().out
    assert main(["replay", str(log_dir), "--json", str(out), "--engine", "exact"]) == 0
    assert json.loads(out.read_text())["max_delta_error"] == 0.0


def test_cli_errors(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nothing")]) == 2
    assert "not a curio robot log" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    assert main(["replay", str(tmp_path / "full"), "--simulate", "10"]) == 2
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"
    assert main(["replay", str(tmp_path), "--gvfs", "0"]) == 2
    assert pathlib.Path(tmp_path / "full").exists()


def test_an_index_outside_its_group_is_refused(log_dir):
    import dataclasses

    tr = replay.load_transitions(log_dir)
    x = dict(tr.x)
    x["pixels"] = x["pixels"].copy()
    x["pixels"][7, 3] = tr.feature_groups["pixels"][0]  # one past the last feature
    agent = SurpriseAgent(AgentConfig())
    with pytest.raises(ValueError, match=r"x/pixels row 7 holds an index outside \[0, 1600\)"):
        replay.replay(dataclasses.replace(tr, x=x), agent.horde, agent.pi)
