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
from curio.experiments import surprise_plots as sp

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
        ts[f"prediction{suffix}"] = np.zeros((n_seeds, total))
        ts[f"truth{suffix}"] = np.full((n_seeds, total), np.nan)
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
    ts["bump"][0, 300:310] = True  # 10 of the 195 forward steps of phase 3 push at a wall
    ts["bump"][0, 150:155] = True  # ccw steps: not forward ones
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
    # the truth, 100, sampled every 10 steps from 100; a 10 % error before the payload
    for key in ("truth", "truth_control"):
        ts[key][:, 100::10] = 100.0
    for key in ("prediction", "prediction_control"):
        ts[key][:] = 110.0
    ts["prediction"][0, 150:200] = 200.0  # seed 0: 100 % off until 200, then 5 %
    ts["prediction"][0, 200:] = 105.0
    ts["prediction_control"][0, 150:300] = 200.0  # control: off until 300
    ts["prediction_control"][0, 300:] = 105.0
    ts["prediction_control"][1, 150:] = 200.0  # control seed 1: never back (censored)
    return ts


EXPECTED = {
    "rotation_z_peak_phase1": [5.0, 0.0],  # seed 1's NaN steps are skipped
    "rotation_z_peak_phase1_after_warmup": [0.0, 0.0],  # WARMUP ≥ 50: the last step only
    "rotation_peak_over_phase1_peak_after_warmup": [NAN, NAN],
    "rotation_z_peak_phase2": [0.0, 0.0],
    "rotation_z_peak_after_payload": [1.0, 0.1],
    "forward_z_peak_phase2": [3.0, 0.02],
    "forward_z_peak_after_payload": [0.15, 0.07],
    "forward_quiet_share_after_payload": [1.0, 249 / 250],  # a NaN Z is not quiet
    "forward_z_peak_after_payload_nonreactive": [0.0, 0.0],
    "forward_steps_at_wall_phase1": [0.0, 0.0],
    "forward_steps_at_wall_phase2": [0.0, 0.0],
    "forward_steps_at_wall_after_payload": [10 / 195, 0.0],
    "forward_peak_ratio": [0.05, 3.5],
    "rotation_peak_over_phase1_peak": [0.2, NAN],  # over a zero peak: NaN
    "rotation_peak_over_forward_peak": [1 / 0.15, 0.1 / 0.07],
    "ccw_stretch_after_payload": [35.0, 50.0],
    "ccw_stretch_before_payload": [10.0, 25.0],
    "ccw_stretch_ratio": [3.5, 2.0],
    "rotation_policy_fraction_before_payload": [0.3, 0.5],
    "rotation_policy_fraction_surprised": [0.8, NAN],
    "rotation_policy_fraction_after_relearning": [0.25, 0.4],
    "steps_to_relearn": [50.0, 0.0],
    "steps_to_relearn_nonreactive": [150.0, 250.0],
    "seconds_to_relearn": [1.5, 0.0],
    "censored": [0.0, 0.0],
    "censored_nonreactive": [0.0, 1.0],
    "relearn_speedup_by_z": [3.0, 250.0],  # a zero-step relearning counts as one step
    "truth_error_before_payload": [0.1, 0.1],
    # seed 0: the 5-sample window from 190 averages (1 + 4 · 0.05)/5 = 0.24 > 0.15; from 200
    # it is 0.05; seed 1 is within 1.5 × 0.1 from the payload on
    "steps_to_truth": [50.0, 0.0],
    "truth_censored": [0.0, 0.0],
    "steps_to_truth_nonreactive": [150.0, 250.0],
    "truth_censored_nonreactive": [0.0, 1.0],
    "relearn_speedup_by_truth": [3.0, 250.0],
    # no ccw step precedes a sample before the payload: nothing to return to, censored
    "steps_to_truth_on_rotation_states": [250.0, 250.0],
    "steps_to_truth_on_rotation_states_nonreactive": [250.0, 250.0],
    "relearn_speedup_by_truth_on_rotation_states": [1.0, 1.0],
}


def metrics_of(ts, schedule=None):
    return sm.compute_metrics(ts, schedule or METRIC_SCHED)["metrics"]


def test_metrics_by_hand():
    metrics = metrics_of(hand_built_ts())
    assert set(metrics) == set(EXPECTED)
    for name, per_seed in EXPECTED.items():
        got = metrics[name]
        assert set(got) == {"mean", "sd_over_seeds", "ddof", "n", "per_seed"}, name
        np.testing.assert_allclose(got["per_seed"], per_seed, rtol=1e-12, err_msg=name)
        present = [v for v in per_seed if not math.isnan(v)]
        assert got["n"] == len(present) and got["ddof"] == 1
        if not present:
            assert math.isnan(got["mean"]) and math.isnan(got["sd_over_seeds"]), name
            continue
        assert got["mean"] == pytest.approx(np.mean(present), rel=1e-12), name
        if len(present) > 1:
            sd = np.std(present, ddof=1)
            assert got["sd_over_seeds"] == pytest.approx(sd, rel=1e-12, abs=1e-15), name
        else:
            assert math.isnan(got["sd_over_seeds"]), name  # no spread from one seed
    # spelled out for the headline numbers: the sample sd of 50 and 0 is 50/√2
    assert metrics["steps_to_relearn"] == {
        "mean": 25.0,
        "sd_over_seeds": pytest.approx(50 / math.sqrt(2)),
        "ddof": 1,
        "n": 2,
        "per_seed": [50.0, 0.0],
    }
    assert metrics["rotation_policy_fraction_surprised"]["mean"] == pytest.approx(0.8)
    assert metrics["rotation_policy_fraction_after_relearning"]["mean"] == pytest.approx(0.325)


def test_claims_by_hand():
    claims = sm.compute_metrics(hand_built_ts(), METRIC_SCHED)["claims"]
    assert set(claims) == set(sm.CLAIMS)
    expect = {
        "forward_calm_after_payload": [True, True],  # 1.0 and 0.996 ≥ 0.95
        "forward_peak_unchanged": [True, False],  # 0.05 and 3.5 against ≤ 1.2
        "load_spike_above_phase1_spike": [False, False],  # 0.2, and NaN fails
        "load_spike_above_forward": [True, False],  # 6.7 and 1.4 against ≥ 3
        "extended_rotation": [True, True],
        "faster_by_surprise": [True, True],
        "faster_by_truth": [True, True],
        "load_spike_above_phase1_spike_after_warmup": [False, False],
        "faster_by_truth_on_rotation_states": [False, False],
    }
    for name, holds in expect.items():
        c = claims[name]
        assert c["holds_per_seed"] == holds, name
        assert c["holds_on"] == sum(holds) and c["seeds"] == 2
        assert c["reproduced"] == all(holds), name  # 90 % of 2 seeds is both


def test_nine_of_ten_seeds_reproduce_a_claim_and_eight_do_not():
    ts = {k: np.concatenate([v] * 5) for k, v in hand_built_ts().items()}  # 10 seeds
    ts["z"][:, 150:, 1] = 0.0  # the forward GVF quiet after the payload everywhere ...
    ts["z"][0, 150:, 1] = 1.0  # ... but on seed 0
    claim = sm.compute_metrics(ts, METRIC_SCHED)["claims"]["forward_calm_after_payload"]
    assert (claim["holds_on"], claim["reproduced"]) == (9, True)
    ts["z"][1, 150:, 1] = 1.0
    claim = sm.compute_metrics(ts, METRIC_SCHED)["claims"]["forward_calm_after_payload"]
    assert (claim["holds_on"], claim["reproduced"]) == (8, False)


def test_metrics_are_json_ready_plain_floats():
    result = sm.compute_metrics(hand_built_ts(), METRIC_SCHED)
    text = json.dumps(result)
    assert json.loads(text).keys() == result.keys()
    for summary in result["metrics"].values():
        assert type(summary["mean"]) is float and type(summary["sd_over_seeds"]) is float
        assert all(type(v) is float for v in summary["per_seed"])
        assert len(summary["per_seed"]) == 2
    lines = sm.report(result, "runs/x")
    assert any("figure2.png" in line for line in lines)
    assert any("ddof 1" in line for line in lines)


def test_metrics_empty_segment_everywhere_is_nan():
    ts = hand_built_ts()
    ts["z"][0, 150:, 0] = 0.0  # now neither seed is surprised
    metrics = metrics_of(ts)
    surprised = metrics["rotation_policy_fraction_surprised"]
    assert math.isnan(surprised["mean"]) and math.isnan(surprised["sd_over_seeds"])
    assert all(math.isnan(v) for v in surprised["per_seed"])
    assert metrics["steps_to_relearn"]["per_seed"] == [0.0, 0.0]
    # the after-relearning segment is then the whole payload phase [150, 400)
    assert metrics["rotation_policy_fraction_after_relearning"]["per_seed"] == pytest.approx(
        [90 / 250, 0.4]
    )


def test_metrics_censored_seed():
    ts = hand_built_ts()
    ts["z"][0, 160:, 0] = 1.0  # seed 0 surprised to the end
    metrics = metrics_of(ts)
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
        sp.plot_figure2({**hand_built_ts(), "z": np.zeros((2, 401, 2))}, METRIC_SCHED, "x.png")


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
        for suffix, end_c in (("", end), ("_control", min(end + 200, PLOT_SCHED.total))):
            ts[f"truth{suffix}"][s, 800::20] = 1000.0
            error = np.where((t >= 1000) & (t < end_c), 0.5, 0.05)
            ts[f"prediction{suffix}"][s] = 1000.0 * (1 + error)
    return ts


@pytest.mark.parametrize(("n_seeds", "seed"), [(1, 0), (3, 2)])
@pytest.mark.parametrize("plot", [sp.plot_figure2, sp.plot_figure3])
def test_plots_write_png(tmp_path, plot, n_seeds, seed):
    path = plot(synthetic_run(n_seeds), PLOT_SCHED, tmp_path / "sub" / "figure.png", seed=seed)
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 10_000


@pytest.mark.parametrize("n_seeds", [1, 3])
def test_relearning_plot_writes_png(tmp_path, n_seeds):
    path = sp.plot_relearning(synthetic_run(n_seeds), PLOT_SCHED, tmp_path / "relearning.png")
    assert path.read_bytes().startswith(PNG_SIGNATURE)


@pytest.mark.parametrize("plot", [sp.plot_figure2, sp.plot_figure3])
def test_plots_of_a_never_surprised_seed(tmp_path, plot):
    path = plot(hand_built_ts(), METRIC_SCHED, str(tmp_path / "figure.png"), seed=1)
    assert path.read_bytes().startswith(PNG_SIGNATURE)


@pytest.mark.parametrize("seed", [-1, 3, 1.0, True])
def test_plot_seed_out_of_range(tmp_path, seed):
    with pytest.raises(ValueError, match="seed"):
        sp.plot_figure3(synthetic_run(3), PLOT_SCHED, tmp_path / "x.png", seed=seed)


def test_longest_run():
    assert sm.longest_run([]) == 0 and sm.longest_run([False, False]) == 0
    assert sm.longest_run([True, True, False, True, True, True, False]) == 3
    assert sm.longest_run([True] * 4) == 4


def test_truth_relearn_step_counts_only_the_chosen_samples():
    ts = hand_built_ts()
    where = np.zeros(400, bool)
    where[[100, 110, 250, 260, 270, 280, 290]] = True  # before: 10 % error; after: 5 %
    r, level = sm.truth_relearn_step(ts["prediction"][0], ts["truth"][0], METRIC_SCHED, where)
    assert (r, level) == (250, pytest.approx(0.1))


def test_truth_relearn_step_without_samples_before_the_payload_is_censored():
    truth = np.full(400, np.nan)
    truth[200::10] = 50.0
    r, level = sm.truth_relearn_step(np.full(400, 50.0), truth, METRIC_SCHED)
    assert r == 400 and math.isnan(level)


def test_nan_quantiles_agree_with_numpy():
    rng = np.random.default_rng(3)
    rows = rng.standard_normal((7, 50))
    rows[rng.random((7, 50)) < 0.3] = np.nan
    rows[:, 4] = np.nan  # a column with no value at all
    with np.errstate(all="ignore"), pytest.warns(RuntimeWarning):
        want = np.nanpercentile(rows, [25, 50, 75], axis=0)
    np.testing.assert_allclose(sp._nan_quantiles(rows, (0.25, 0.5, 0.75)), want, rtol=1e-12)


def test_binned_keeps_every_spike():
    values = np.zeros(95)
    values[57] = 3.0
    peaks, starts = sp._binned(values, 10)
    np.testing.assert_array_equal(starts, np.arange(0, 95, 10))
    assert peaks[5] == 3.0 and peaks.sum() == 3.0


def test_import_does_not_pull_in_matplotlib():
    code = (
        "import sys, curio.experiments.surprise_metrics, curio.experiments.surprise_plots\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib')\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
