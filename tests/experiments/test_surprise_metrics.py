"""Analysis of the payload experiment: relearn step, metrics on hand-built series, figures."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curio.experiments import surprise_metrics as sm

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NAN = math.nan


def reference_relearn_step(z, payload_start, total, tau, k):
    """The definition, transcribed loop by loop: onset, then the first quiet k-window."""
    below = [bool(v < tau) for v in z]  # NaN < τ is False: surprised
    onset = next((t for t in range(payload_start, total) if not below[t]), None)
    if onset is None:
        return payload_start
    for t in range(onset, total - k + 1):
        if all(below[t : t + k]):
            return t
    return total


def empty_ts(n_seeds, total):
    """A time series of the right shapes: zero Z, forward policy and action, no payload."""
    ts = {}
    for suffix in ("", "_control"):
        ts[f"z{suffix}"] = np.zeros((n_seeds, total, 2))
        ts[f"rupee{suffix}"] = np.zeros((n_seeds, total, 2))
        ts[f"policy{suffix}"] = np.ones((n_seeds, total), np.int32)
        ts[f"action{suffix}"] = np.zeros((n_seeds, total), np.int32)
        ts[f"payload{suffix}"] = np.zeros((n_seeds, total))
        ts[f"bump{suffix}"] = np.zeros((n_seeds, total), bool)
    return ts


# --- relearn_step ----------------------------------------------------------------------------

SCHED = sm.Schedule(curious_start=10, payload_start=50, total=200, tau=0.2, k=20)


def test_relearn_no_surprise_returns_payload_start():
    z = np.full(200, 0.1)
    assert sm.relearn_step(z, SCHED) == 50
    # Z exactly τ counts as surprised (Equation 2 holds the policy while Z ≥ τ)
    z[120] = 0.2
    assert sm.relearn_step(z, SCHED) == 121


def test_relearn_spike_of_known_length():
    z = np.zeros(200)
    z[60:90] = 1.5  # surprised on [60, 90), quiet from 90 for ≥ k steps
    assert sm.relearn_step(z, SCHED) == 90
    # a spike starting right at the payload
    z = np.zeros(200)
    z[50:51] = 0.3
    assert sm.relearn_step(z, SCHED) == 51


def test_relearn_surprise_that_never_ends_is_censored():
    z = np.zeros(200)
    z[70:] = 0.5
    assert sm.relearn_step(z, SCHED) == 200
    # quiet at the end but for fewer than k steps: still censored
    z[185:] = 0.0  # 15 quiet steps < k = 20
    assert sm.relearn_step(z, SCHED) == 200
    z[180:] = 0.0  # exactly k quiet steps, the last window [180, 200) fits
    assert sm.relearn_step(z, SCHED) == 180


def test_relearn_short_dip_inside_the_surprise_is_ignored():
    z = np.zeros(200)
    z[60:120] = 1.0
    z[80:99] = 0.0  # a dip of 19 < k steps
    assert sm.relearn_step(z, SCHED) == 120
    z[80:100] = 0.0  # a dip of exactly k steps ends the surprise
    assert sm.relearn_step(z, SCHED) == 80


def test_relearn_nan_counts_as_not_below_tau():
    z = np.zeros(200)
    z[60:70] = 1.0
    z[75] = np.nan  # breaks the quiet window that started at 70
    assert sm.relearn_step(z, SCHED) == 76
    # a NaN after the payload is itself a surprise onset
    z = np.zeros(200)
    z[100] = np.nan
    assert sm.relearn_step(z, SCHED) == 101
    # NaN before the payload (an unset variance at start-up) plays no part
    z = np.zeros(200)
    z[:5] = np.nan
    assert sm.relearn_step(z, SCHED) == 50


def test_relearn_surprise_before_payload_is_ignored():
    z = np.zeros(200)
    z[15:45] = 4.0  # phase 1/2 spike
    assert sm.relearn_step(z, SCHED) == 50
    z[30:55] = 4.0  # a surprise straddling the payload counts from payload_start on
    assert sm.relearn_step(z, SCHED) == 55


def test_relearn_k_longer_than_the_payload_phase():
    schedule = sm.Schedule(curious_start=1, payload_start=5, total=10, k=20)
    assert sm.relearn_step(np.zeros(10), schedule) == 5  # never surprised
    assert sm.relearn_step(np.r_[np.zeros(6), 1.0, np.zeros(3)], schedule) == 10


@settings(max_examples=300, deadline=None)
@given(
    data=st.data(),
    total=st.integers(3, 40),
    k=st.integers(1, 45),
)
def test_relearn_matches_the_loop_reference(data, total, k):
    payload_start = data.draw(st.integers(2, total - 1))
    values = st.sampled_from([0.0, 0.1, 0.19, 0.2, 0.5, -1.0, NAN, math.inf, -math.inf])
    z = np.array(data.draw(st.lists(values, min_size=total, max_size=total)))
    schedule = sm.Schedule(curious_start=1, payload_start=payload_start, total=total, k=k)
    r = sm.relearn_step(z, schedule)
    assert r == reference_relearn_step(z, payload_start, total, 0.2, k)
    assert isinstance(r, int) and payload_start <= r <= total
    if payload_start < r < total:  # relearned: quiet for k steps from r, surprised just before
        assert np.all(z[r : r + k] < 0.2) and not z[r - 1] < 0.2


# --- compute_metrics -------------------------------------------------------------------------

METRIC_SCHED = sm.Schedule(curious_start=50, payload_start=150, total=400, dt=0.03, tau=0.2, k=20)


def hand_built_ts():
    """Two seeds whose every metric is known by hand (see the comments)."""
    ts = empty_ts(2, 400)
    z, policy, action = ts["z"], ts["policy"], ts["action"]
    policy[:, :50] = -1  # phase 1: non-reactive
    # seed 0: a phase-1 spike (ignored), surprise on [160, 200) → r = 200, 50 steps
    z[0, 10, 0] = 5.0
    z[0, 160:200, 0] = 1.0
    z[0, :, 1] = 0.05
    z[0, 100, 1] = 3.0  # before the payload: not a peak after it
    z[0, 300, 1] = 0.15
    policy[0, 50:80] = 0  # 30 of the 100 curious steps before the payload
    policy[0, 150:190] = 0  # 40 of the 50 surprised steps
    policy[0, 200:250] = 0  # 50 of the 200 steps after relearning
    action[0, 50:60] = 4  # 10 / 100
    action[0, 150:185] = 4  # 35 / 50
    action[0, 200:220] = 4  # 20 / 200
    action[0, 60:70] = 3  # clockwise rotations are not counted
    # seed 1: never surprised → r = 150, an empty surprised segment
    z[1, :5, 0] = np.nan
    z[1, 150:, 0] = 0.1
    z[1, :, 1] = 0.02
    z[1, 200, 1] = np.nan  # skipped by the peak
    z[1, 399, 1] = 0.07
    policy[1, 50:100] = 0  # 50 / 100
    policy[1, 150:250] = 0  # 100 / 250
    action[1, 50:75] = 4  # 25 / 100
    action[1, 300:350] = 4  # 50 / 250
    # control run: seed 0 relearns at 300 (150 steps), seed 1 never does (censored, 250)
    ts["z_control"][0, 150:300, 0] = 1.0
    ts["z_control"][1, 150:, 0] = 1.0
    ts["policy_control"][:] = -1
    ts["payload"][:, 150:] = 2.27
    ts["payload_control"][:, 150:] = 2.27
    return ts


EXPECTED = {
    "rotation_z_peak_after_payload": [1.0, 0.1],
    "forward_z_peak_after_payload": [0.15, 0.07],
    "rotation_policy_fraction_before_payload": [0.3, 0.5],
    "rotation_policy_fraction_surprised": [0.8, NAN],
    "rotation_policy_fraction_after_relearning": [0.25, 0.4],
    "rotation_action_fraction_before_payload": [0.1, 0.25],
    "rotation_action_fraction_surprised": [0.7, NAN],
    "rotation_action_fraction_after_relearning": [0.1, 0.2],
    "steps_to_relearn": [50.0, 0.0],
    "steps_to_relearn_nonreactive": [150.0, 250.0],
    "seconds_to_relearn": [1.5, 0.0],
    "censored": [0.0, 0.0],
    "censored_nonreactive": [0.0, 1.0],
}


def test_metrics_by_hand():
    metrics = sm.compute_metrics(hand_built_ts(), METRIC_SCHED)
    assert set(metrics) == set(EXPECTED)
    for name, per_seed in EXPECTED.items():
        got = metrics[name]
        assert set(got) == {"mean", "std", "per_seed"}, name
        np.testing.assert_allclose(got["per_seed"], per_seed, rtol=1e-12, err_msg=name)
        present = [v for v in per_seed if not math.isnan(v)]
        assert got["mean"] == pytest.approx(np.mean(present), rel=1e-12), name
        assert got["std"] == pytest.approx(np.std(present), rel=1e-12, abs=1e-15), name
    # spelled out for the headline numbers
    assert metrics["steps_to_relearn"] == {"mean": 25.0, "std": 25.0, "per_seed": [50.0, 0.0]}
    assert metrics["rotation_policy_fraction_surprised"]["mean"] == pytest.approx(0.8)
    assert metrics["rotation_policy_fraction_surprised"]["std"] == 0.0
    assert metrics["rotation_policy_fraction_after_relearning"]["mean"] == pytest.approx(0.325)


def test_metrics_are_json_ready_plain_floats():
    metrics = sm.compute_metrics(hand_built_ts(), METRIC_SCHED)
    text = json.dumps(metrics)
    assert json.loads(text).keys() == metrics.keys()
    for summary in metrics.values():
        assert type(summary["mean"]) is float and type(summary["std"]) is float
        assert all(type(v) is float for v in summary["per_seed"])
        assert len(summary["per_seed"]) == 2


def test_metrics_empty_segment_everywhere_is_nan():
    ts = hand_built_ts()
    ts["z"][0, 150:, 0] = 0.0  # now neither seed is surprised
    metrics = sm.compute_metrics(ts, METRIC_SCHED)
    surprised = metrics["rotation_policy_fraction_surprised"]
    assert math.isnan(surprised["mean"]) and math.isnan(surprised["std"])
    assert all(math.isnan(v) for v in surprised["per_seed"])
    assert metrics["steps_to_relearn"]["per_seed"] == [0.0, 0.0]
    # the after-relearning segment is then the whole payload phase [150, 400)
    assert metrics["rotation_policy_fraction_after_relearning"]["per_seed"] == pytest.approx(
        [90 / 250, 0.4]
    )


def test_metrics_censored_seed():
    ts = hand_built_ts()
    ts["z"][0, 160:, 0] = 1.0  # seed 0 surprised to the end
    metrics = sm.compute_metrics(ts, METRIC_SCHED)
    assert metrics["censored"]["per_seed"] == [1.0, 0.0]
    assert metrics["steps_to_relearn"]["per_seed"] == [250.0, 0.0]
    assert math.isnan(metrics["rotation_policy_fraction_after_relearning"]["per_seed"][0])
    assert metrics["rotation_policy_fraction_surprised"]["per_seed"][0] == pytest.approx(90 / 250)


# --- bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize("key", ["z", "policy", "bump", "z_control", "action_control"])
def test_missing_key_is_named(key):
    ts = hand_built_ts()
    del ts[key]
    with pytest.raises(ValueError, match=f"'{key}'"):
        sm.compute_metrics(ts, METRIC_SCHED)


@pytest.mark.parametrize(
    ("key", "shape"),
    [
        ("z", (2, 400, 3)),
        ("z", (2, 399, 2)),  # T ≠ total
        ("rupee", (3, 400, 2)),
        ("policy_control", (2, 399)),
        ("payload", (2, 400, 1)),
        ("bump_control", (1, 400)),
    ],
)
def test_mismatched_shape_is_named(key, shape):
    ts = hand_built_ts()
    ts[key] = np.zeros(shape, ts[key].dtype)
    with pytest.raises(ValueError, match=f"'{key}'"):
        sm.compute_metrics(ts, METRIC_SCHED)


def test_bad_types_and_values_are_named():
    ts = hand_built_ts()
    ts["policy"] = ts["policy"].astype(float)
    with pytest.raises(ValueError, match="'policy'"):
        sm.compute_metrics(ts, METRIC_SCHED)
    ts = hand_built_ts()
    ts["action_control"][0, 3] = 7
    with pytest.raises(ValueError, match="'action_control'"):
        sm.compute_metrics(ts, METRIC_SCHED)
    with pytest.raises(ValueError, match="'z'"):
        sm.plot_figure2({**hand_built_ts(), "z": np.zeros((2, 401, 2))}, METRIC_SCHED, "x.png")


def test_relearn_step_checks_its_input():
    with pytest.raises(ValueError, match="z_rotation"):
        sm.relearn_step(np.zeros((2, 200)), SCHED)
    with pytest.raises(ValueError, match="z_rotation"):
        sm.relearn_step(np.zeros(199), SCHED)


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("curious_start", dict(curious_start=0, payload_start=5, total=10)),
        ("curious_start", dict(curious_start=1.5, payload_start=5, total=10)),
        ("payload_start", dict(curious_start=5, payload_start=5, total=10)),
        ("total", dict(curious_start=1, payload_start=10, total=10)),
        ("tau", dict(curious_start=1, payload_start=5, total=10, tau=math.nan)),
        ("tau", dict(curious_start=1, payload_start=5, total=10, tau=math.inf)),
        ("k", dict(curious_start=1, payload_start=5, total=10, k=0)),
        ("dt", dict(curious_start=1, payload_start=5, total=10, dt=0.0)),
    ],
)
def test_schedule_validation_names_the_field(field, kwargs):
    with pytest.raises(ValueError, match=f"^{field}:"):
        sm.Schedule(**kwargs)


def test_schedule_accepts_numpy_scalars():
    schedule = sm.Schedule(np.int64(1), np.int32(5), np.int64(10), tau=np.float32(0.25))
    assert (type(schedule.total), type(schedule.tau)) == (int, float)


# --- figures ---------------------------------------------------------------------------------

PLOT_SCHED = sm.Schedule(curious_start=600, payload_start=1000, total=1600, k=40)


def synthetic_run(n_seeds):
    """A run that looks like the paper's: noise, a phase-1 spike, a payload spike, and a
    curious behaviour that rotates while surprised. Seed 2 stays surprised (censored)."""
    rng = np.random.default_rng(0)
    ts = empty_ts(n_seeds, PLOT_SCHED.total)
    t = np.arange(PLOT_SCHED.total)
    for s in range(n_seeds):
        z = 0.05 * rng.standard_normal((PLOT_SCHED.total, 2))
        z[120:160, 0] += 0.6 * np.exp(-(t[120:160] - 120) / 15)
        end = (1250, 1400, PLOT_SCHED.total)[s % 3]
        z[1010:end, 0] += 1.2 * np.exp(-(t[1010:end] - 1010) / 400) + 0.3
        ts["z"][s] = z
        ts["z_control"][s] = z
        ts["z_control"][s, 1010:, 0] += 0.3
        policy = np.full(PLOT_SCHED.total, -1)
        blocks = rng.integers(0, 2, size=(PLOT_SCHED.total - 600) // 40 + 1)
        policy[600:] = np.repeat(blocks, 40)[: PLOT_SCHED.total - 600]
        policy[1000:end] = 0
        ts["policy"][s] = policy
        ts["action"][s] = np.where(
            policy == 0, 4, np.where(rng.random(PLOT_SCHED.total) < 0.1, 3, 0)
        )
        ts["payload"][s, 1000:] = 2.27
    return ts


@pytest.mark.parametrize(("n_seeds", "seed"), [(1, 0), (3, 2)])
@pytest.mark.parametrize("plot", [sm.plot_figure2, sm.plot_figure3])
def test_plots_write_png(tmp_path, plot, n_seeds, seed):
    path = plot(synthetic_run(n_seeds), PLOT_SCHED, tmp_path / "sub" / "figure.png", seed=seed)
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 10_000


@pytest.mark.parametrize("plot", [sm.plot_figure2, sm.plot_figure3])
def test_plots_of_a_never_surprised_seed(tmp_path, plot):
    path = plot(hand_built_ts(), METRIC_SCHED, str(tmp_path / "figure.png"), seed=1)
    assert path.read_bytes().startswith(PNG_SIGNATURE)


@pytest.mark.parametrize("seed", [-1, 3, 1.0, True])
def test_plot_seed_out_of_range(tmp_path, seed):
    with pytest.raises(ValueError, match="seed"):
        sm.plot_figure3(synthetic_run(3), PLOT_SCHED, tmp_path / "x.png", seed=seed)


def test_rotation_histogram_bins():
    schedule = sm.Schedule(curious_start=10, payload_start=30, total=55, k=10)
    action = np.zeros(55, np.int64)
    action[[5, 12, 25, 31, 32, 41, 54]] = 4  # step 5 is before the curious period
    bounds = {"before_payload": (10, 30), "surprised": (30, 42), "after_relearning": (42, 55)}
    starts, counts = sm._rotation_histogram(action, bounds, schedule)
    np.testing.assert_array_equal(starts, [10, 20, 30, 40, 50])  # the last bin is 5 steps
    np.testing.assert_array_equal(counts, [[1, 0, 0], [1, 0, 0], [0, 2, 0], [0, 1, 0], [0, 0, 1]])


def test_import_does_not_pull_in_matplotlib():
    code = (
        "import sys, curio.experiments.surprise_metrics\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib')\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
