"""Seed A's surprise experiment: the config file, the phases, resuming, and the result."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from curio.experiments import surprise
from curio.experiments import surprise_metrics as sm
from tests.helpers import ROOT

TINY = """
[run]
nonreactive_minutes = 0.1   # 200 steps
curious_minutes = 0.05      # 100 steps
payload_minutes = 0.1       # 200 steps
chunk_steps = 125
surprise_from_minutes = 0.05  # Z measured from step 100
"""


def write(tmp_path, text, name="c.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_shipped_config_holds_the_papers_numbers():
    config = surprise.load_config(ROOT / "configs" / "surprise_pen.toml")
    rc, ac = config.run, config.agent
    assert (rc.curious_start, rc.payload_start, rc.total) == (20_000, 24_000, 34_000)
    assert rc.payload_kg == 2.3 and rc.dt == 0.03
    assert (ac.alpha, ac.beta, ac.lam) == (0.05, 0.0005, 0.9)
    assert (ac.rotation_gamma, ac.forward_gamma, ac.surprise_decay) == (0.8, 0.95, 0.01)
    assert (ac.tau, ac.k, ac.trace_tiles, ac.pixels, ac.pixel_tiles) == (0.2, 120, 16, 100, 16)


@pytest.mark.parametrize(
    "text, message",
    [
        ("[camera]\nx = 1\n", r"unknown section \[camera\]"),
        ("[world]\npixel_sd = -1.0\n", r"world.pixel_sd = -1.0 is out of range"),
        ("[world]\nsensor_noise = 1\n", r"world.sensor_noise must be true or false"),
        ("[run]\ntruth_rollouts = 0\n", r"run.truth_rollouts = 0 is out of range"),
        ("[run]\nminutes = 1\n", r"run.minutes is not a known key"),
        ("[agent]\nlam = 1.5\n", r"agent.lam = 1.5 is out of range \[0.0, 1.0\]"),
        ("[agent]\nk = 2.5\n", r"agent.k must be an integer"),
        ("[agent]\nunsigned_surprise = 1\n", r"agent.unsigned_surprise must be true or false"),
        ("[run]\ncurious_minutes = 0.0\n", r"every phase must last at least one step"),
        ("[run]\nsurprise_from_minutes = 10.0\n", r"must be below nonreactive_minutes"),
        ("[run\n", r"cannot read the config"),
    ],
)
def test_bad_config_names_the_file_and_key(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ValueError, match=message) as err:
        surprise.load_config(path)
    assert str(path) in str(err.value)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    config = surprise.load_config(write(out, TINY, "tiny.toml"))
    metrics = surprise.run(config, out / "run", seeds=2, config_text=TINY, progress=False)
    return config, out / "run", metrics


def test_phases_and_payload_timing(tiny_run):
    config, out, _ = tiny_run
    ts = np.load(out / "timeseries.npz")
    rc = config.run
    assert ts["z"].shape == (2, rc.total, 2) and ts["policy"].shape == (2, rc.total)
    # the payload goes on at payload_start, in both runs
    for key in ("payload", "payload_control"):
        np.testing.assert_array_equal(ts[key][:, : rc.payload_start], 0.0)
        np.testing.assert_allclose(ts[key][:, rc.payload_start :], 2.3)
    # non-reactive (policy −1) in phase 1; curious (a target policy) in phase 2, both runs
    for key in ("policy", "policy_control"):
        assert np.all(ts[key][:, : rc.curious_start] == -1)
        assert np.all(ts[key][:, rc.curious_start : rc.payload_start] >= 0)
    # after the payload the curious run stays curious and the control is non-reactive again
    assert np.all(ts["policy"][:, rc.payload_start :] >= 0)
    assert np.all(ts["policy_control"][:, rc.payload_start :] == -1)
    # the two runs are the same run until the payload
    np.testing.assert_array_equal(
        ts["action"][:, : rc.payload_start], ts["action_control"][:, : rc.payload_start]
    )


def test_surprise_is_measured_from_surprise_from_minutes_its_averages_from_zero(tiny_run):
    """Before `surprise_from_minutes` Z is not measured (NaN); on its first step the averages
    start from zero, so a GVF whose step counts reports κδ/√((1 − κ)κδ² + ε) = ±√(κ/(1 − κ))
    (for |δ| ≫ √ε) and one whose step does not (ρ = 0) reports 0/√ε = 0."""
    config, out, _ = tiny_run
    start, kappa = config.run.surprise_start, config.agent.surprise_decay
    assert start == 100
    ts = np.load(out / "timeseries.npz")
    for key in ("z", "z_control"):
        assert np.all(np.isnan(ts[key][:, :start])), key
        assert np.all(np.isfinite(ts[key][:, start:])), key
        first = np.abs(ts[key][:, start])
        zero_start = np.isclose(first, np.sqrt(kappa / (1 - kappa)), rtol=1e-3) | (first == 0)
        assert np.all(zero_start), (key, first)


def test_the_truth_is_the_discounted_current_of_a_rotation_in_place(tiny_run):
    """A rotation in place never meets a wall, so its current is the battery model's for the
    turn at 0.2 m/s a wheel, plus noise: the Monte-Carlo truth must agree with the sum."""
    from curio.envs import BatteryParams

    config, out, _ = tiny_run
    rc, ac = config.run, config.agent
    ts = np.load(out / "timeseries.npz")
    b = BatteryParams()
    for key in ("truth", "truth_control"):
        sampled = np.flatnonzero(~np.isnan(ts[key][0]))
        first = rc.payload_start - rc.truth_lead
        dense = (sampled >= rc.payload_start) & (sampled < rc.payload_start + 2000)
        assert np.all((sampled[~dense] - first) % rc.truth_every == 0)
        assert np.all((sampled[dense] - rc.payload_start) % rc.truth_dense_every == 0)
        assert np.sum(dense) == 10  # every 20 steps over the 200 payload steps of TINY
        for t in sampled:
            kg = 2.3 if t >= rc.payload_start else 0.0
            draw = b.idle + b.rotate * ac.turn_speed * (1 + b.rotate_payload * kg)
            expected = -draw * sum(ac.rotation_gamma**k for k in range(rc.truth_horizon))
            # the current's 20 mA noise: sd 20/√(1 − 0.64) of one roll-out, /√2 for two
            assert ts[key][:, t] == pytest.approx(expected, abs=4 * 20 / 0.6 / np.sqrt(2))
    assert np.all(np.isfinite(ts["prediction"]))


def test_outputs_are_written(tiny_run):
    _, out, metrics = tiny_run
    assert json.loads(json.dumps(metrics)) == json.loads((out / "metrics.json").read_text())
    for name in ("config.toml", "config.json", "timeseries.npz", "metrics.json"):
        assert (out / name).stat().st_size > 0
    for name in ("figure2.png", "figure3.png", "relearning.png"):
        assert (out / name).read_bytes().startswith(b"\x89PNG")
    saved = json.loads((out / "metrics.json").read_text())
    assert set(saved) == {"metrics", "claims"}
    assert set(saved["claims"]) == set(sm.CLAIMS)
    saved = saved["metrics"]
    assert set(saved) >= {
        "rotation_z_peak_after_payload",
        "forward_z_peak_after_payload",
        "rotation_policy_fraction_before_payload",
        "rotation_policy_fraction_surprised",
        "rotation_policy_fraction_after_relearning",
        "steps_to_relearn",
        "steps_to_relearn_nonreactive",
    }  # the keys, spelled out
    assert set(saved) >= set(sm.REQUIRED_METRICS)
    assert len(saved["steps_to_relearn"]["per_seed"]) == 2
    assert (out / "config.toml").read_text() == TINY


def test_a_resumed_run_ends_as_an_uninterrupted_one(tiny_run, tmp_path):
    config, whole, _ = tiny_run
    out = tmp_path / "resumed"
    assert surprise.run(config, out, seeds=2, stop_after_chunks=2, progress=False) is None
    assert not (out / "metrics.json").exists()
    surprise.run(config, out, seeds=2, resume=True, progress=False)
    a, b = np.load(whole / "timeseries.npz"), np.load(out / "timeseries.npz")
    assert set(a) == set(b)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert json.loads((whole / "metrics.json").read_text()) == json.loads(
        (out / "metrics.json").read_text()
    )


def test_resume_refuses_a_different_config(tiny_run, tmp_path):
    config, _, _ = tiny_run
    out = tmp_path / "other"
    # two seeds, as tiny_run, so its compiled programs serve; resuming with one is refused
    surprise.run(config, out, seeds=2, stop_after_chunks=1, progress=False)
    with pytest.raises(ValueError, match="same config and seeds"):
        surprise.run(config, out, seeds=1, resume=True, progress=False)
    with pytest.raises(ValueError, match="nothing to resume"):
        surprise.run(config, tmp_path / "empty", seeds=1, resume=True, progress=False)


@pytest.mark.skipif(
    not os.environ.get("CURIO_SLOW"),
    reason="two seeds at the paper's full durations, with the Monte-Carlo truth (minutes of "
    "CPU): set CURIO_SLOW=1, or run `make test-slow`",
)
def test_the_payload_surprises_the_rotation_gvf_and_not_the_forward_one(tmp_path):
    """The paper's qualitative result, at its durations and the shipped readings, for two
    seeds (about 80 s of CPU): the claims the 10-seed runs reproduce hold on both."""
    import dataclasses

    config = surprise.load_config(ROOT / "configs" / "surprise_pen.toml")
    # few truth roll-outs: this test asserts nothing about the truth, and they cost time
    rc = dataclasses.replace(config.run, truth_every=2000, truth_dense_steps=0)
    config = dataclasses.replace(config, run=rc)
    result = surprise.run(config, tmp_path / "run", seeds=2, progress=False)
    metrics, claims = result["metrics"], result["claims"]
    # the forward GVF stays below τ after the load; the load holds the robot rotating longer
    # than any rotation before it; Z goes quiet sooner than under the non-reactive behaviour
    for name in ("forward_calm_after_payload", "extended_rotation", "faster_by_surprise"):
        assert claims[name]["holds_on"] == 2, (name, claims[name])
    # the load surprises the rotation GVF well past τ and past its peak in phase 2
    after = np.asarray(metrics["rotation_z_peak_after_payload"]["per_seed"])
    before = np.asarray(metrics["rotation_z_peak_phase2"]["per_seed"])
    assert np.all(after > np.maximum(1.3 * before, 2 * config.agent.tau))
    ts = np.load(tmp_path / "run" / "timeseries.npz")
    assert ts["z"].shape == (2, rc.total, 2)


def test_a_used_directory_is_not_overwritten_by_mistake(tiny_run, tmp_path):
    config, _, _ = tiny_run
    out = tmp_path / "used"
    surprise.run(config, out, seeds=2, stop_after_chunks=1, progress=False)  # as tiny_run
    before = sorted(p.name for p in (out / "chunks").iterdir())
    with pytest.raises(ValueError, match="already holds a run"):
        surprise.run(config, out, seeds=2, progress=False)
    assert sorted(p.name for p in (out / "chunks").iterdir()) == before  # nothing lost
    assert surprise.run(config, out, seeds=2, overwrite=True, progress=False) is not None


def test_resume_after_dying_between_a_chunk_and_its_checkpoint(tiny_run, tmp_path):
    import shutil

    config, whole, _ = tiny_run
    out = tmp_path / "crashed"
    surprise.run(config, out, seeds=2, stop_after_chunks=3, progress=False)
    # as if the process died after writing chunk 2's file but before its checkpoint
    shutil.rmtree(out / "checkpoints" / "2")
    surprise.run(config, out, seeds=2, resume=True, progress=False)
    a, b = np.load(whole / "timeseries.npz"), np.load(out / "timeseries.npz")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_agent_step_is_one_jitted_function_on_a_create_observation():
    import jax

    from curio import envs
    from curio.agents.surprise import AgentConfig, SurpriseAgent
    from tests.helpers import assert_compiles_once

    env, agent = envs.Pen(), SurpriseAgent(AgentConfig())
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))  # the world jitted, not op by op
    a = agent.init(jax.random.PRNGKey(1), state.obs)
    step = jax.jit(agent.act)
    a2, command, info = step(a, state.obs, jax.random.PRNGKey(2))
    assert command.shape == (2,) and info.z.shape == (2,) and int(info.policy) == -1
    # each run draws its own pixels
    other = agent.init(jax.random.PRNGKey(5), state.obs)
    assert not np.array_equal(a.pixels.rows, other.pixels.rows)
    next_obs = jax.jit(env.step)(state, command).obs
    assert_compiles_once(
        step,
        ((a2, next_obs, jax.random.PRNGKey(3)), {}),
        ((other, state.obs, jax.random.PRNGKey(4)), {}),
    )


def test_a_second_start_loads_its_programs_whole_and_writes_the_same_run(
    tiny_run, tmp_path, capsys
):
    """With the store the `curio` command keeps (`curio.programs`), the first run keeps its
    initialisation and chunk programs and the second loads them without tracing: the same
    time series, bit for bit, as the run that compiled them in this process's own way."""
    from curio import programs

    config, out, _ = tiny_run
    before = programs.directory()
    programs.enable(tmp_path / "programs")
    try:
        surprise.run(config, tmp_path / "a", seeds=2, config_text=TINY, progress=False)
        programs.wait_for_background()  # a program the session's cache gave back: kept afresh
        assert len(list((tmp_path / "programs").glob("surprise-*.program"))) == 2
        surprise.run(config, tmp_path / "b", seeds=2, config_text=TINY)
    finally:
        programs.enable(before)
    assert "(loaded whole, neither traced nor compiled)" in capsys.readouterr().err
    ts, again = np.load(out / "timeseries.npz"), np.load(tmp_path / "b" / "timeseries.npz")
    assert sorted(ts.files) == sorted(again.files)
    for name in ts.files:
        np.testing.assert_array_equal(ts[name], again[name], err_msg=name)
