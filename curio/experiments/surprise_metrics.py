"""Analysis of the payload experiment of seed A: relearning time, policy shares, the claims.

The experiment runner records, for S seeds of T steps each, the surprise Z of the two GVFs, the
target policy the curious behaviour follows, the action taken, the payload and the bump signal,
for a curious run and for a control run that goes back to the non-reactive behaviour after the
payload. This module turns such a time series into the paper's numbers and figures:

- `relearn_step`: when the rotation GVF's surprise has gone quiet after the payload,
- `truth_relearn_step`: when its prediction is back near the Monte-Carlo truth,
- `compute_metrics`: per-seed values, their mean and sd over seeds, and the paper's claims,
- Figures 2 and 3 and the relearning curve are drawn from the same series by
  `surprise_plots` (`plot_figure2`, `plot_figure3`, `plot_relearning`).

Time series (a mapping of NumPy arrays; extra keys are ignored):

    z       float [S, T, 2]  surprise Z of the GVFs, axis 2: 0 = rotation GVF, 1 = forward GVF
    rupee   float [S, T, 2]  RUPEE of the GVFs, same axis 2
    policy  int   [S, T]     target policy followed: 0 = rotate, 1 = forward, −1 = non-reactive
    action  int   [S, T]     0 forward, 1 reverse, 2 stop, 3 rotate cw, 4 rotate ccw
    payload float [S, T]     load in the cargo bay, kg
    bump    bool  [S, T]     bump sensor
    prediction float [S, T]  the rotation GVF's prediction v̂ₜ of this step's state
    truth   float [S, T]     Monte-Carlo truth vₜ of the rotation question, NaN where not estimated

and the same eight keys with the suffix `_control` for the control run. T must equal
`Schedule.total`.

Segments of the curious run (r is the relearn step of that seed):

    before payload      [curious_start, payload_start)
    surprised           [payload_start, r)
    after relearning    [r, total)

NumPy only: no matplotlib, so importing this module stays light.

References:
  White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, "Experiment",
  Equations 1 and 2, Figures 2 and 3 (k = 120 steps, τ = 0.2, a 30 ms cycle).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

__all__ = [
    "ACTION_ROTATE_CCW",
    "CLAIMS",
    "GVF_FORWARD",
    "GVF_ROTATION",
    "HEADLINE",
    "POLICY_FORWARD",
    "POLICY_NONREACTIVE",
    "POLICY_ROTATE",
    "REQUIRED_METRICS",
    "RUN_KEYS",
    "SEGMENTS",
    "TIMESERIES_KEYS",
    "Schedule",
    "compute_metrics",
    "mean_in",
    "relearn_step",
    "relearn_steps",
    "report",
    "segment_bounds",
    "truth_relearn_step",
    "validate_timeseries",
]

GVF_ROTATION, GVF_FORWARD = 0, 1  # index of axis 2 of `z` and `rupee`
POLICY_NONREACTIVE, POLICY_ROTATE, POLICY_FORWARD = -1, 0, 1
ACTION_FORWARD, ACTION_ROTATE_CCW = 0, 4
NUM_ACTIONS = 5

RUN_KEYS = ("z", "rupee", "policy", "action", "payload", "bump", "prediction", "truth")
TIMESERIES_KEYS = RUN_KEYS + tuple(f"{key}_control" for key in RUN_KEYS)
# the metrics the experiment reports (compute_metrics returns these and a few more)
REQUIRED_METRICS = (
    "rotation_z_peak_after_payload",
    "forward_z_peak_after_payload",
    "rotation_policy_fraction_before_payload",
    "rotation_policy_fraction_surprised",
    "rotation_policy_fraction_after_relearning",
    "steps_to_relearn",
    "steps_to_relearn_nonreactive",
)
_PER_GVF = ("z", "rupee")  # keys with a trailing GVF axis of size 2

SEGMENTS = ("before_payload", "surprised", "after_relearning")


@dataclasses.dataclass(frozen=True)
class Schedule:
    """Phase boundaries of one run, in steps, and the constants of the curious behaviour.

    Phase 1, [0, curious_start): the non-reactive behaviour acts.
    Phase 2, [curious_start, payload_start): the curious behaviour (Equation 2) acts.
    Phase 3, [payload_start, total): the curious behaviour acts with the payload on board.

    Attributes:
      curious_start: first step of the curious behaviour, 0 < curious_start.
      payload_start: first step with the payload, curious_start < payload_start.
      total: number of steps T of the run, payload_start < total.
      dt: seconds per step (0.03 s: the robot's 30 ms cycle), finite and > 0.
      tau: the surprise threshold τ of Equation 2 (0.2 in the paper), finite.
      k: steps a target policy is followed before the next decision (120 in the paper), ≥ 1;
        also the length of the quiet window that counts as relearned, and the histogram bin.

    Example:
      >>> Schedule(curious_start=100, payload_start=300, total=600).k
      120
      >>> Schedule(curious_start=300, payload_start=100, total=600)
      Traceback (most recent call last):
      ...
      ValueError: payload_start: need curious_start < payload_start < total, ...
    """

    curious_start: int
    payload_start: int
    total: int
    dt: float = 0.03
    tau: float = 0.2
    k: int = 120

    def __post_init__(self):
        for name in ("curious_start", "payload_start", "total", "k"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ValueError(f"{name}: must be an integer number of steps, got {value!r}")
            object.__setattr__(self, name, int(value))
        for name in ("dt", "tau"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ValueError(f"{name}: must be a real number, got {value!r}")
            if not math.isfinite(float(value)):
                raise ValueError(f"{name}: must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.dt <= 0:
            raise ValueError(f"dt: must be > 0 seconds, got {self.dt!r}")
        if self.curious_start <= 0:
            raise ValueError(
                f"curious_start: need 0 < curious_start (phase 1 must exist), "
                f"got {self.curious_start}"
            )
        if not self.curious_start < self.payload_start < self.total:
            field = "payload_start" if self.payload_start <= self.curious_start else "total"
            raise ValueError(
                f"{field}: need curious_start < payload_start < total, got "
                f"curious_start={self.curious_start}, payload_start={self.payload_start}, "
                f"total={self.total}"
            )
        if self.k < 1:
            raise ValueError(f"k: need k ≥ 1, got {self.k}")


def relearn_step(z_rotation, schedule: Schedule) -> int:
    """The step at which the rotation GVF has relearned after the payload.

    With quietₜ = (Zₜ < τ) (False for NaN: a NaN Z counts as surprised) and
    p = payload_start:

        onset = min{t ≥ p : not quietₜ}                          (the surprise onset)
        r     = min{t ≥ onset : quietₛ for every s in [t, t + k), t + k ≤ total}

    - Never surprised (no onset): r = p, zero steps to relearn.
    - Still surprised at the end (no such t): r = total. The run is censored: total − p is only
      a lower bound on the steps to relearn (see the `censored` metric).

    A surprise before the payload (phase 1's spike) plays no part, and a dip below τ shorter
    than k steps inside the surprise does not end it.

    Args:
      z_rotation: surprise Z of the rotation GVF over the whole run, [T] with T = total.
      schedule: the run's `Schedule` (payload_start, total, tau, k are used).

    Returns:
      r, an int in [payload_start, total].

    Example:
      >>> s = Schedule(curious_start=1, payload_start=4, total=12, tau=0.2, k=3)
      >>> z = np.array([9, 0, 0, 0, 0, 1, 1, 0, 1, 0, 0, 0], dtype=float)
      >>> relearn_step(z, s)  # onset at 5; the dip at 7 is too short; quiet from 9 to 11
      9
    """
    z = np.asarray(z_rotation, dtype=np.float64)
    if z.ndim != 1 or z.shape[0] != schedule.total:
        raise ValueError(f"z_rotation: expected shape [total] = ({schedule.total},), got {z.shape}")
    return int(relearn_steps(z[None], schedule)[0])


def relearn_steps(z, schedule: Schedule) -> np.ndarray:
    """`relearn_step` for each row of z, [S, T] → [S] ints (shape already checked)."""
    p, total, k = schedule.payload_start, schedule.total, schedule.k
    quiet = z < schedule.tau  # NaN compares False: surprised
    surprised_after = ~quiet[:, p:]
    # window_quiet[s, t]: every step of [t, t + k) is quiet, for t = 0 … total − k
    counts = np.concatenate([np.zeros((z.shape[0], 1), np.int64), np.cumsum(quiet, axis=1)], 1)
    window_quiet = (counts[:, k:] - counts[:, :-k]) == k if k <= total else None
    out = np.empty(z.shape[0], np.int64)
    for s in range(z.shape[0]):
        hits = np.flatnonzero(surprised_after[s])
        if hits.size == 0:
            out[s] = p
            continue
        onset = p + int(hits[0])
        starts = np.flatnonzero(window_quiet[s, onset:]) if window_quiet is not None else []
        out[s] = onset + int(starts[0]) if len(starts) else total
    return out


def validate_timeseries(ts: Mapping, schedule: Schedule) -> dict[str, np.ndarray]:
    """Check a time series against the contract above and return its arrays as NumPy.

    Every key of `TIMESERIES_KEYS` must be present; `z*` and `rupee*` are [S, T, 2], the rest
    [S, T], with the same S and T everywhere and T = schedule.total; `policy*` and `action*`
    are integer arrays with values in {−1, 0, 1} and {0, …, 4}.

    Args:
      ts: mapping from key to array (NumPy, JAX or nested lists); extra keys are ignored.
      schedule: the run's `Schedule`.

    Returns:
      A dict with the keys of `TIMESERIES_KEYS`: z, rupee, payload as float64, policy, action
      as int64, bump as bool.

    Raises:
      ValueError: naming the first key that is missing or has the wrong shape, type or values.
    """
    if not isinstance(ts, Mapping):
        raise ValueError(f"ts: expected a mapping of arrays, got {type(ts).__name__}")
    missing = [key for key in TIMESERIES_KEYS if key not in ts]
    if missing:
        raise ValueError(f"time series is missing key {missing[0]!r} (missing: {missing})")
    ref_key = "z"
    ref_shape = np.shape(ts[ref_key])[:2]
    if len(ref_shape) != 2 or ref_shape[1] != schedule.total or ref_shape[0] < 1:
        raise ValueError(
            f"time series key 'z': expected shape [S, T, 2] with S ≥ 1 and T = total = "
            f"{schedule.total}, got {np.shape(ts[ref_key])}"
        )
    n_seeds = ref_shape[0]
    out = {}
    for key in TIMESERIES_KEYS:
        base = key.removesuffix("_control")
        value = np.asarray(ts[key])
        want = (n_seeds, schedule.total, 2) if base in _PER_GVF else (n_seeds, schedule.total)
        if value.shape != want:
            raise ValueError(
                f"time series key {key!r}: expected shape {want} (S = {n_seeds} seeds from "
                f"'z', T = total = {schedule.total}), got {value.shape}"
            )
        if base in ("policy", "action"):
            if not np.issubdtype(value.dtype, np.integer):
                raise ValueError(
                    f"time series key {key!r}: expected an integer array, got {value.dtype}"
                )
            allowed = (-1, 0, 1) if base == "policy" else tuple(range(NUM_ACTIONS))
            bad = ~np.isin(value, allowed)
            if bad.any():
                raise ValueError(
                    f"time series key {key!r}: values must be in {allowed}, "
                    f"got {value[bad].flat[0]}"
                )
            value = value.astype(np.int64)
        elif base == "bump":
            value = value.astype(bool)
        else:
            if not np.issubdtype(value.dtype, np.number) or np.iscomplexobj(value):
                raise ValueError(
                    f"time series key {key!r}: expected real numbers, got {value.dtype}"
                )
            value = value.astype(np.float64)
        out[key] = value
    return out


def segment_bounds(schedule: Schedule, r: int) -> dict[str, tuple[int, int]]:
    return {
        "before_payload": (schedule.curious_start, schedule.payload_start),
        "surprised": (schedule.payload_start, r),
        "after_relearning": (r, schedule.total),
    }


def mean_in(mask_row, start: int, stop: int) -> float:
    """Mean of a boolean row over [start, stop), NaN when the segment is empty."""
    return float(np.mean(mask_row[start:stop])) if stop > start else math.nan


def _peak(z_row) -> float:
    """NaN-aware max, NaN when every value is NaN (or the row is empty)."""
    finite_or_inf = z_row[~np.isnan(z_row)]
    return float(np.max(finite_or_inf)) if finite_or_inf.size else math.nan


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 and math.isfinite(a) and math.isfinite(b) else math.nan


def longest_run(mask_row) -> int:
    """The length of the longest stretch of consecutive True values in a boolean row."""
    mask = np.asarray(mask_row, bool)
    if not mask.any():
        return 0
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int(np.max(stops - starts))


# phase 1's first steps, in which the GVFs learn from w = 0 (30 s), for the post-hoc peak
WARMUP = 1000

# The truth-based relearning time, fixed before any result was looked at (issue 15, item 3):
# the prediction's relative error |v̂ − v| / |v| at the sampled steps, averaged over
# TRUTH_WINDOW consecutive samples, back within TRUTH_FACTOR times its level before the payload.
TRUTH_FACTOR = 1.5
TRUTH_WINDOW = 5


def relative_error(prediction, truth) -> np.ndarray:
    """|v̂ − v| / |v| where the truth was estimated (NaN elsewhere), [..., T]."""
    prediction, truth = np.asarray(prediction, np.float64), np.asarray(truth, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.abs(prediction - truth) / np.abs(truth)


def truth_relearn_step(prediction, truth, schedule: Schedule, where=None) -> tuple[int, float]:
    """When the rotation GVF's prediction is back near the truth after the payload.

    With eₛ the relative error at the sampled steps tₛ (where `truth` is not NaN),
    e_pre the mean of the eₛ with tₛ < payload_start, and ē the mean over TRUTH_WINDOW samples:

        r = min{tₛ ≥ payload_start : mean(eₛ … eₛ₊W₋₁) ≤ TRUTH_FACTOR · e_pre}

    or `total` (censored) when no window qualifies.

    Args:
      prediction: v̂ₜ of one run, [T].
      truth: vₜ, NaN where not estimated, [T].
      schedule: the run's `Schedule`.
      where: only the samples where this bool [T] is True count (default: all).

    Returns:
      (r, e_pre); e_pre is NaN and r = total when no sample lies before the payload.
    """
    error = relative_error(prediction, truth)
    if where is not None:
        error = np.where(np.asarray(where, bool), error, np.nan)
    t = np.flatnonzero(~np.isnan(error))
    p = schedule.payload_start
    before, after = t[t < p], t[t >= p]
    if before.size == 0:
        return schedule.total, math.nan
    level = float(np.mean(error[before]))
    e = error[after]
    for i in range(0, max(0, e.size - TRUTH_WINDOW + 1)):
        if np.mean(e[i : i + TRUTH_WINDOW]) <= TRUTH_FACTOR * level:
            return int(after[i]), level
    return schedule.total, level


def _summary(per_seed) -> dict:
    """{"mean", "sd_over_seeds", "ddof", "n", "per_seed"}: NaN-aware, over the seeds whose value
    is not NaN; the sd is the sample sd (ddof = 1), NaN for fewer than two seeds."""
    values = np.asarray(per_seed, dtype=np.float64)
    present = values[~np.isnan(values)]
    mean = float(np.mean(present)) if present.size else math.nan
    sd = float(np.std(present, ddof=1)) if present.size > 1 else math.nan
    return {
        "mean": mean,
        "sd_over_seeds": sd,
        "ddof": 1,
        "n": int(present.size),
        "per_seed": [float(v) for v in values],
    }


# The paper's claims, each tested on every seed; fixed before any result was looked at (issue
# 15, item 2 and 3). name -> (metric, test, threshold, what the paper says).
CLAIMS: dict[str, tuple[str, str, float, str]] = {
    "forward_calm_after_payload": (
        "forward_quiet_share_after_payload",
        ">=",
        0.95,
        "the forward GVF's Z stays below τ on ≥ 95 % of phase 3's steps",
    ),
    "forward_peak_unchanged": (
        "forward_peak_ratio",
        "<=",
        1.2,
        "the forward GVF's peak Z after the load is ≤ 1.2 × its peak in phase 2",
    ),
    "load_spike_above_phase1_spike": (
        "rotation_peak_over_phase1_peak",
        ">",
        1.0,
        "the rotation GVF's peak Z after the load exceeds its peak in phase 1",
    ),
    "load_spike_above_forward": (
        "rotation_peak_over_forward_peak",
        ">=",
        3.0,
        "the rotation GVF's peak Z after the load is ≥ 3 × the forward GVF's",
    ),
    "extended_rotation": (
        "ccw_stretch_ratio",
        ">",
        1.0,
        "the longest ccw stretch after the load is longer than any under curious control before",
    ),
    "faster_by_surprise": (
        "relearn_speedup_by_z",
        ">",
        1.0,
        "Z goes quiet sooner in the curious run than in the control run",
    ),
    "faster_by_truth": (
        "relearn_speedup_by_truth",
        ">",
        1.0,
        "the prediction is back near the truth sooner in the curious run than in the control",
    ),
    # defined after the two above were measured (see docs/surprise.md): phase 1's largest spike
    # is the first rotations' learning from w = 0, and the error at states the behaviour only
    # drives through is not the rotation question's accuracy under its own policy
    "load_spike_above_phase1_spike_after_warmup": (
        "rotation_peak_over_phase1_peak_after_warmup",
        ">",
        1.0,
        "(post hoc) as above, phase 1 without its first 1,000 steps (learning from w = 0)",
    ),
    "faster_by_truth_on_rotation_states": (
        "relearn_speedup_by_truth_on_rotation_states",
        ">",
        1.0,
        "(post hoc) as above, at the sampled states reached by a ccw rotation only",
    ),
}
# a claim is reproduced when it holds on at least this share of the seeds (9 of 10)
REPRODUCED_SHARE = 0.9

_TESTS = {">=": np.greater_equal, "<=": np.less_equal, ">": np.greater}


def compute_metrics(ts: Mapping, schedule: Schedule) -> dict[str, dict]:
    """Per-seed and across-seed metrics of the payload experiment, and the paper's claims.

    With r the `relearn_step` of a seed's rotation Z (curious run), the segments before
    payload [curious_start, payload_start), surprised [payload_start, r) and after relearning
    [r, total), phase 1 = [0, curious_start), phase 2 = [curious_start, payload_start) and
    phase 3 = [payload_start, total):

        rotation_z_peak_phase1 / _phase2 / _after_payload     max Z of the rotation GVF
        rotation_z_peak_phase1_after_warmup   the same over [WARMUP, curious_start)
        forward_z_peak_phase2 / _after_payload                max Z of the forward GVF
        forward_quiet_share_after_payload     share of phase 3 with forward Z < τ
        forward_z_peak_after_payload_nonreactive   the control run's forward peak in phase 3
        forward_steps_at_wall_phase1 / _phase2 / _after_payload   share of the forward steps
                                              taken with the bumper pressed (pushing at a wall)
        forward_peak_ratio                    forward peak after payload / in phase 2
        rotation_peak_over_phase1_peak        rotation peak after payload / in phase 1
        rotation_peak_over_forward_peak       rotation peak after payload / forward's
        ccw_stretch_after_payload             longest run of rotate-ccw actions in phase 3
        ccw_stretch_before_payload            the same in phase 2 (curious control)
        ccw_stretch_ratio                     their ratio
        rotation_policy_fraction_<segment>    share of the segment's steps following rotate
        steps_to_relearn (_nonreactive)       r − payload_start (control run: on its Z)
        seconds_to_relearn                    (r − payload_start) · dt
        censored (_nonreactive)               1.0 if still surprised at the end
        relearn_speedup_by_z                  steps_to_relearn_nonreactive / steps_to_relearn
        truth_error_before_payload            mean |v̂ − v| / |v| before the payload
        steps_to_truth (_nonreactive)         `truth_relearn_step` − payload_start
        truth_censored (_nonreactive)         1.0 if never back near the truth
        relearn_speedup_by_truth              steps_to_truth_nonreactive / steps_to_truth
        steps_to_truth_on_rotation_states (_nonreactive), relearn_speedup_by_truth_on_rotation_
          states                              the same counting only samples after a ccw step
        rotation_peak_over_phase1_peak_after_warmup   the peak ratio against the warm-up-free peak

    A ratio with a zero or NaN denominator is NaN; a speed-up of a run that never relearns is a
    lower bound. A claim of `CLAIMS` holds on a seed when its metric passes its test there (NaN
    fails), and is reproduced when it holds on ≥ 90 % of the seeds (9 of 10).

    Returns:
      {"metrics": {name: `_summary`}, "claims": {name: {"metric", "test", "threshold",
      "paper", "holds_per_seed", "holds_on", "seeds", "reproduced"}}}, plain Python values
      (`json.dumps` takes it as is). Spreads are sample sds over seeds (ddof = 1).

    Raises:
      ValueError: a key is missing or an array has the wrong shape (see `validate_timeseries`).
    """
    arrays = validate_timeseries(ts, schedule)
    z, z_control = arrays["z"], arrays["z_control"]
    rotate_policy = arrays["policy"] == POLICY_ROTATE
    ccw = arrays["action"] == ACTION_ROTATE_CCW
    cs, p, total = schedule.curious_start, schedule.payload_start, schedule.total
    r = relearn_steps(z[:, :, GVF_ROTATION], schedule)
    r_control = relearn_steps(z_control[:, :, GVF_ROTATION], schedule)
    n_seeds = z.shape[0]
    seeds = range(n_seeds)
    rot, fwd = z[:, :, GVF_ROTATION], z[:, :, GVF_FORWARD]

    per: dict[str, list[float]] = {
        "rotation_z_peak_phase1": [_peak(rot[s, :cs]) for s in seeds],
        "rotation_z_peak_phase1_after_warmup": [
            _peak(rot[s, min(WARMUP, cs - 1) : cs]) for s in seeds
        ],
        "rotation_z_peak_phase2": [_peak(rot[s, cs:p]) for s in seeds],
        "rotation_z_peak_after_payload": [_peak(rot[s, p:]) for s in seeds],
        "forward_z_peak_phase2": [_peak(fwd[s, cs:p]) for s in seeds],
        "forward_z_peak_after_payload": [_peak(fwd[s, p:]) for s in seeds],
        "forward_quiet_share_after_payload": [
            float(np.mean(fwd[s, p:] < schedule.tau)) for s in seeds
        ],
        "forward_z_peak_after_payload_nonreactive": [
            _peak(z_control[s, p:, GVF_FORWARD]) for s in seeds
        ],
        "ccw_stretch_after_payload": [float(longest_run(ccw[s, p:])) for s in seeds],
        "ccw_stretch_before_payload": [float(longest_run(ccw[s, cs:p])) for s in seeds],
    }
    forward = arrays["action"] == ACTION_FORWARD
    for name, (lo, hi) in (("phase1", (0, cs)), ("phase2", (cs, p)), ("after_payload", (p, total))):
        per[f"forward_steps_at_wall_{name}"] = [
            mean_in(arrays["bump"][s, lo:hi][forward[s, lo:hi]], 0, int(forward[s, lo:hi].sum()))
            for s in seeds
        ]
    per["forward_peak_ratio"] = [
        _ratio(a, b)
        for a, b in zip(
            per["forward_z_peak_after_payload"], per["forward_z_peak_phase2"], strict=True
        )
    ]
    per["rotation_peak_over_phase1_peak"] = [
        _ratio(a, b)
        for a, b in zip(
            per["rotation_z_peak_after_payload"], per["rotation_z_peak_phase1"], strict=True
        )
    ]
    per["rotation_peak_over_phase1_peak_after_warmup"] = [
        _ratio(a, b)
        for a, b in zip(
            per["rotation_z_peak_after_payload"],
            per["rotation_z_peak_phase1_after_warmup"],
            strict=True,
        )
    ]
    per["rotation_peak_over_forward_peak"] = [
        _ratio(a, b)
        for a, b in zip(
            per["rotation_z_peak_after_payload"], per["forward_z_peak_after_payload"], strict=True
        )
    ]
    per["ccw_stretch_ratio"] = [
        _ratio(a, max(b, 1.0))
        for a, b in zip(
            per["ccw_stretch_after_payload"], per["ccw_stretch_before_payload"], strict=True
        )
    ]
    bounds = [segment_bounds(schedule, int(r[s])) for s in seeds]
    for segment in SEGMENTS:
        per[f"rotation_policy_fraction_{segment}"] = [
            mean_in(rotate_policy[s], *bounds[s][segment]) for s in seeds
        ]
    per["steps_to_relearn"] = [float(v) for v in r - p]
    per["steps_to_relearn_nonreactive"] = [float(v) for v in r_control - p]
    per["seconds_to_relearn"] = [float(v) for v in (r - p) * schedule.dt]
    per["censored"] = [float(v) for v in r == total]
    per["censored_nonreactive"] = [float(v) for v in r_control == total]
    per["relearn_speedup_by_z"] = [
        _ratio(b, max(a, 1.0))
        for a, b in zip(per["steps_to_relearn"], per["steps_to_relearn_nonreactive"], strict=True)
    ]
    truth_steps = {}
    for suffix in ("", "_control"):
        found = [
            truth_relearn_step(
                arrays[f"prediction{suffix}"][s], arrays[f"truth{suffix}"][s], schedule
            )
            for s in seeds
        ]
        truth_steps[suffix] = [float(step - p) for step, _ in found]
        if suffix == "":
            per["truth_error_before_payload"] = [level for _, level in found]
        name = "nonreactive" if suffix else ""
        per["steps_to_truth" + (f"_{name}" if name else "")] = truth_steps[suffix]
        per["truth_censored" + (f"_{name}" if name else "")] = [
            float(step == total) for step, _ in found
        ]
    rotated = {}
    for suffix in ("", "_control"):
        after_ccw = np.zeros_like(arrays[f"action{suffix}"], bool)
        after_ccw[:, 1:] = arrays[f"action{suffix}"][:, :-1] == ACTION_ROTATE_CCW
        found = [
            truth_relearn_step(
                arrays[f"prediction{suffix}"][s],
                arrays[f"truth{suffix}"][s],
                schedule,
                where=after_ccw[s],
            )
            for s in seeds
        ]
        rotated[suffix] = [float(step - p) for step, _ in found]
    per["steps_to_truth_on_rotation_states"] = rotated[""]
    per["steps_to_truth_on_rotation_states_nonreactive"] = rotated["_control"]
    per["relearn_speedup_by_truth_on_rotation_states"] = [
        _ratio(b, max(a, 1.0)) for a, b in zip(rotated[""], rotated["_control"], strict=True)
    ]
    per["relearn_speedup_by_truth"] = [
        _ratio(b, max(a, 1.0))
        for a, b in zip(truth_steps[""], truth_steps["_control"], strict=True)
    ]
    metrics = {name: _summary(values) for name, values in per.items()}
    need = math.ceil(REPRODUCED_SHARE * n_seeds)
    claims = {}
    for name, (metric, test, threshold, paper) in CLAIMS.items():
        values = np.asarray(per[metric], np.float64)
        with np.errstate(invalid="ignore"):
            holds = _TESTS[test](values, threshold) & ~np.isnan(values)
        claims[name] = {
            "metric": metric,
            "test": f"{test} {threshold:g}",
            "paper": paper,
            "holds_per_seed": [bool(v) for v in holds],
            "holds_on": int(holds.sum()),
            "seeds": n_seeds,
            "reproduced": bool(holds.sum() >= need),
        }
    return {"metrics": metrics, "claims": claims}


# the few numbers that show the effect: what `curio surprise` prints and the ablation tabulates
HEADLINE = (
    "rotation_z_peak_phase1",
    "rotation_z_peak_after_payload",
    "forward_z_peak_phase2",
    "forward_z_peak_after_payload",
    "forward_quiet_share_after_payload",
    "forward_steps_at_wall_after_payload",
    "ccw_stretch_before_payload",
    "ccw_stretch_after_payload",
    "steps_to_relearn",
    "steps_to_relearn_nonreactive",
    "steps_to_truth",
    "steps_to_truth_nonreactive",
)


def report(result: dict, out) -> list[str]:
    """The lines `curio surprise` prints: the claims, the few numbers that show the effect,
    and where the figures are."""
    m, lines = result["metrics"], []

    def show(name, unit=""):
        v = m[name]
        return f"{v['mean']:.3g} ± {v['sd_over_seeds']:.2g}{unit}"

    lines.append("  (mean ± sd over seeds, ddof 1)")
    for name in HEADLINE:
        lines.append(f"  {name:<36} {show(name)}")
    lines.append("  The paper's claims (reproduced: holds on ≥ 90 % of the seeds):")
    for name, c in result["claims"].items():
        verdict = "reproduced" if c["reproduced"] else "NOT reproduced"
        lines.append(f"    {name:<32} {c['holds_on']:>2}/{c['seeds']}  {verdict}: {c['paper']}")
    lines.append(
        f"Figures: {out}/figure2.png {out}/figure3.png {out}/relearning.png  "
        f"Metrics: {out}/metrics.json"
    )
    return lines


# --- Figures ---------------------------------------------------------------------------------
