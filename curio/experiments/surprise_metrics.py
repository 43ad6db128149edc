"""Analysis of the payload experiment of seed A: relearning time, policy shares, Figures 2 and 3.

The experiment runner records, for S seeds of T steps each, the surprise Z of the two GVFs, the
target policy the curious behaviour follows, the action taken, the payload and the bump signal,
for a curious run and for a control run that goes back to the non-reactive behaviour after the
payload. This module turns such a time series into the paper's numbers and figures:

- `relearn_step`: when the rotation GVF has relearned after the payload,
- `compute_metrics`: per-seed and across-seed summaries, JSON-ready,
- `plot_figure2`, `plot_figure3`: the paper's Figures 2 and 3 as PNGs.

Time series (a mapping of NumPy arrays; extra keys are ignored):

    z       float [S, T, 2]  surprise Z of the GVFs, axis 2: 0 = rotation GVF, 1 = forward GVF
    rupee   float [S, T, 2]  RUPEE of the GVFs, same axis 2
    policy  int   [S, T]     target policy followed: 0 = rotate, 1 = forward, −1 = non-reactive
    action  int   [S, T]     0 forward, 1 reverse, 2 stop, 3 rotate cw, 4 rotate ccw
    payload float [S, T]     load in the cargo bay, kg
    bump    bool  [S, T]     bump sensor

and the same six keys with the suffix `_control` for the control run. T must equal
`Schedule.total`.

Segments of the curious run (r is the relearn step of that seed):

    before payload      [curious_start, payload_start)
    surprised           [payload_start, r)
    after relearning    [r, total)

NumPy only: matplotlib is imported inside the plotting functions, so importing this module stays
light.

References:
  White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014, "Experiment",
  Equations 1 and 2, Figures 2 and 3 (k = 120 steps, τ = 0.2, a 30 ms cycle).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import warnings
from collections.abc import Mapping

import numpy as np

__all__ = [
    "ACTION_ROTATE_CCW",
    "GVF_FORWARD",
    "GVF_ROTATION",
    "POLICY_FORWARD",
    "POLICY_NONREACTIVE",
    "POLICY_ROTATE",
    "REQUIRED_METRICS",
    "RUN_KEYS",
    "TIMESERIES_KEYS",
    "Schedule",
    "compute_metrics",
    "plot_figure2",
    "plot_figure3",
    "relearn_step",
    "validate_timeseries",
]

GVF_ROTATION, GVF_FORWARD = 0, 1  # index of axis 2 of `z` and `rupee`
POLICY_NONREACTIVE, POLICY_ROTATE, POLICY_FORWARD = -1, 0, 1
ACTION_ROTATE_CCW = 4
NUM_ACTIONS = 5

RUN_KEYS = ("z", "rupee", "policy", "action", "payload", "bump")  # one run's series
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

_SEGMENTS = ("before_payload", "surprised", "after_relearning")
_SEGMENT_LABELS = {
    "before_payload": "before payload",
    "surprised": "surprised",
    "after_relearning": "after relearning",
}
_SEGMENT_COLOURS = {"before_payload": "C0", "surprised": "C1", "after_relearning": "C2"}
_PNG_DPI = 110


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
    return int(_relearn_steps(z[None], schedule)[0])


def _relearn_steps(z, schedule: Schedule) -> np.ndarray:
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


def _segment_bounds(schedule: Schedule, r: int) -> dict[str, tuple[int, int]]:
    return {
        "before_payload": (schedule.curious_start, schedule.payload_start),
        "surprised": (schedule.payload_start, r),
        "after_relearning": (r, schedule.total),
    }


def _share(mask_row, start: int, stop: int) -> float:
    """Mean of a boolean row over [start, stop), NaN when the segment is empty."""
    return float(np.mean(mask_row[start:stop])) if stop > start else math.nan


def _peak(z_row) -> float:
    """NaN-aware max, NaN when every value is NaN (or the row is empty)."""
    finite_or_inf = z_row[~np.isnan(z_row)]
    return float(np.max(finite_or_inf)) if finite_or_inf.size else math.nan


def _summary(per_seed) -> dict:
    """{"mean", "std", "per_seed"} with NaN-aware mean and std (ddof 0), plain Python floats."""
    values = np.asarray(per_seed, dtype=np.float64)
    present = values[~np.isnan(values)]
    mean = float(np.mean(present)) if present.size else math.nan
    std = float(np.std(present)) if present.size else math.nan
    return {"mean": mean, "std": std, "per_seed": [float(v) for v in values]}


def compute_metrics(ts: Mapping, schedule: Schedule) -> dict[str, dict]:
    """Per-seed and across-seed metrics of the payload experiment.

    With r the `relearn_step` of a seed's rotation Z (curious run) and the segments
    before payload [curious_start, payload_start), surprised [payload_start, r) and after
    relearning [r, total):

        rotation_z_peak_after_payload        max_{t ≥ payload_start} Zₜ⁽ʳᵒᵗᵃᵗⁱᵒⁿ⁾  (curious run)
        forward_z_peak_after_payload         max_{t ≥ payload_start} Zₜ⁽ᶠᵒʳʷᵃʳᵈ⁾   (curious run)
        rotation_policy_fraction_<segment>   share of the segment's steps with policy = 0 (rotate)
        rotation_action_fraction_<segment>   share of the segment's steps with action = 4 (ccw)
        steps_to_relearn                     r − payload_start                (curious run)
        steps_to_relearn_nonreactive         the same on z_control            (control run)
        seconds_to_relearn                   (r − payload_start) · dt         (curious run)
        censored                             1.0 if r = total (still surprised at the end), else 0.0
        censored_nonreactive                 the same for the control run

    The peaks skip NaN Z. A share over an empty segment (never surprised: no "surprised"
    steps; censored: no "after relearning" steps) is NaN. For a censored seed the steps to
    relearn, total − payload_start, are a lower bound.

    Args:
      ts: time series with the keys of `TIMESERIES_KEYS`, S seeds × T steps (see the module
        docstring); T = schedule.total.
      schedule: the run's `Schedule`.

    Returns:
      A dict from metric name to {"mean": float, "std": float, "per_seed": [S floats]}: mean and
      population std (ddof 0) over the seeds whose value is not NaN, NaN when all are NaN. Plain
      Python floats, so `json.dumps` takes it as is.

    Raises:
      ValueError: a key is missing or an array has the wrong shape (see `validate_timeseries`).
    """
    arrays = validate_timeseries(ts, schedule)
    z, z_control = arrays["z"], arrays["z_control"]
    rotate_policy = arrays["policy"] == POLICY_ROTATE
    rotate_action = arrays["action"] == ACTION_ROTATE_CCW
    p = schedule.payload_start
    r = _relearn_steps(z[:, :, GVF_ROTATION], schedule)
    r_control = _relearn_steps(z_control[:, :, GVF_ROTATION], schedule)
    n_seeds = z.shape[0]

    per_seed: dict[str, list[float]] = {
        "rotation_z_peak_after_payload": [_peak(z[s, p:, GVF_ROTATION]) for s in range(n_seeds)],
        "forward_z_peak_after_payload": [_peak(z[s, p:, GVF_FORWARD]) for s in range(n_seeds)],
    }
    bounds = [_segment_bounds(schedule, int(r[s])) for s in range(n_seeds)]
    for name, mask in (("policy", rotate_policy), ("action", rotate_action)):
        for segment in _SEGMENTS:
            per_seed[f"rotation_{name}_fraction_{segment}"] = [
                _share(mask[s], *bounds[s][segment]) for s in range(n_seeds)
            ]
    per_seed["steps_to_relearn"] = list(r - p)
    per_seed["steps_to_relearn_nonreactive"] = list(r_control - p)
    per_seed["seconds_to_relearn"] = list((r - p) * schedule.dt)
    per_seed["censored"] = list((r == schedule.total).astype(float))
    per_seed["censored_nonreactive"] = list((r_control == schedule.total).astype(float))
    return {name: _summary(values) for name, values in per_seed.items()}


# --- Figures ---------------------------------------------------------------------------------


def _check_seed(seed, n_seeds: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < n_seeds:
        raise ValueError(f"seed: need an integer in [0, {n_seeds}), got {seed!r}")
    return int(seed)


def _new_figure(**kwargs):
    # A bare Figure renders through Agg on savefig without pyplot: no global backend switch,
    # no figure registry to leak, safe from threads and on a headless Pi.
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def _save(fig, path) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_PNG_DPI, format="png")
    return path


def plot_figure2(ts: Mapping, schedule: Schedule, path, seed: int = 0) -> pathlib.Path:
    """Figure 2: the surprise Z of the forward (top) and rotation (bottom) GVFs over time.

    Time is t · dt seconds. Each panel shows the chosen seed's Z of the curious run, the
    across-seed 10–90 % range as a band when S > 1, the threshold τ dashed, and the three
    phases: 1 non-reactive [0, curious_start), 2 curious [curious_start, payload_start),
    3 payload [payload_start, total), with vertical lines at the two boundaries. The rotation
    panel also marks the seed's relearn step (`relearn_step`).

    Args:
      ts: time series with the keys of `TIMESERIES_KEYS` (see the module docstring), [S, T, …].
      schedule: the run's `Schedule`.
      path: where to write the PNG; parent folders are created.
      seed: which seed's curve to draw, in [0, S).

    Returns:
      The path written, as a `pathlib.Path`.
    """
    arrays = validate_timeseries(ts, schedule)
    z = arrays["z"]
    seed = _check_seed(seed, z.shape[0])
    seconds = np.arange(schedule.total) * schedule.dt
    r = int(_relearn_steps(z[seed : seed + 1, :, GVF_ROTATION], schedule)[0])

    fig = _new_figure(figsize=(10, 6), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    for ax, gvf, name, colour in (
        (top, GVF_FORWARD, "Forward GVF", "C0"),
        (bottom, GVF_ROTATION, "Rotation GVF", "C3"),
    ):
        if z.shape[0] > 1:
            with warnings.catch_warnings():  # all-NaN steps give NaN bounds: a gap in the band
                warnings.simplefilter("ignore", RuntimeWarning)
                low, high = np.nanpercentile(z[:, :, gvf], [10, 90], axis=0)
            ax.fill_between(
                seconds,
                low,
                high,
                color=colour,
                alpha=0.2,
                lw=0,
                label=f"10–90 % over {z.shape[0]} seeds",
            )
        ax.plot(seconds, z[seed, :, gvf], color=colour, lw=0.8, label=f"seed {seed}")
        ax.axhline(schedule.tau, color="k", ls="--", lw=1, label=f"τ = {schedule.tau:g}")
        for boundary in (schedule.curious_start, schedule.payload_start):
            ax.axvline(boundary * schedule.dt, color="grey", lw=1)
        ax.set_ylabel(f"{name}\nsurprise Z")
    if schedule.payload_start < r < schedule.total:
        bottom.axvline(r * schedule.dt, color="k", ls=":", lw=1, label=f"seed {seed} relearned")
    for ax in (top, bottom):
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    for start, label in (
        (0, "1 non-reactive"),
        (schedule.curious_start, "2 curious"),
        (schedule.payload_start, "3 payload"),
    ):
        for ax in (top, bottom):
            ax.text(
                start * schedule.dt,
                1.0,
                f" {label}",
                transform=ax.get_xaxis_transform(),
                ha="left",
                va="bottom",
                fontsize="small",
                color="dimgrey",
            )
    bottom.set_xlabel("time (s)")
    bottom.set_xlim(0, schedule.total * schedule.dt)
    fig.suptitle("Surprise of the forward and rotation GVFs (Figure 2)")
    return _save(fig, path)


def _rotation_histogram(action_row, bounds, schedule: Schedule):
    """Rotate-ccw counts in consecutive k-step bins from curious_start, split by segment.

    Returns the bin starts [B] and the counts [B, 3] per segment (columns in `_SEGMENTS`
    order); the last bin is shorter when total − curious_start is not a multiple of k.
    """
    rotate = action_row == ACTION_ROTATE_CCW
    starts = np.arange(schedule.curious_start, schedule.total, schedule.k)
    step = np.arange(schedule.total)
    counts = np.zeros((starts.size, len(_SEGMENTS)), np.int64)
    for j, segment in enumerate(_SEGMENTS):
        lo, hi = bounds[segment]
        in_segment = rotate & (step >= lo) & (step < hi)
        counts[:, j] = np.add.reduceat(in_segment[schedule.curious_start :], starts - starts[0])
    return starts, counts


def plot_figure3(ts: Mapping, schedule: Schedule, path, seed: int = 0) -> pathlib.Path:
    """Figure 3: the target policy followed under curious control, and a histogram of rotations.

    Over the curious period [curious_start, total), in seconds t · dt:

    - top: the target policy the curious behaviour follows (0 = rotate, 1 = forward) as a step
      plot, rotate periods shaded, the payload marked by a red bar at payload_start, and the
      relearn step r (`relearn_step`) dashed;
    - bottom: the number of steps with action = 4 (rotate ccw) in consecutive bins of k steps
      from curious_start, each bar split and coloured by segment: before payload
      [curious_start, payload_start), surprised [payload_start, r), after relearning [r, total).
      When S > 1 a black step line gives the across-seed mean count per bin.

    Args:
      ts: time series with the keys of `TIMESERIES_KEYS` (see the module docstring), [S, T, …].
      schedule: the run's `Schedule`.
      path: where to write the PNG; parent folders are created.
      seed: which seed to draw, in [0, S).

    Returns:
      The path written, as a `pathlib.Path`.
    """
    arrays = validate_timeseries(ts, schedule)
    z, policy, action = arrays["z"], arrays["policy"], arrays["action"]
    n_seeds = z.shape[0]
    seed = _check_seed(seed, n_seeds)
    dt, p, total = schedule.dt, schedule.payload_start, schedule.total
    r_all = _relearn_steps(z[:, :, GVF_ROTATION], schedule)
    r = int(r_all[seed])
    steps = np.arange(schedule.curious_start, total)
    seconds = steps * dt

    fig = _new_figure(figsize=(10, 6), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(1, 1.4))

    followed = policy[seed, schedule.curious_start :].astype(np.float64)
    followed[followed < 0] = np.nan  # the non-reactive behaviour: no target policy to show
    top.fill_between(
        seconds,
        0,
        1,
        where=followed == POLICY_ROTATE,
        step="post",
        transform=top.get_xaxis_transform(),
        color="C1",
        alpha=0.25,
        lw=0,
        label="rotate policy active",
    )
    top.step(seconds, followed, where="post", color="k", lw=1)
    top.axvline(p * dt, color="red", lw=4, alpha=0.8, label="payload added")
    if r == p:
        relearn_label = "never surprised"
    elif r == total:
        relearn_label = "still surprised at the end (censored)"
    else:
        relearn_label = f"relearned after {r - p} steps ({(r - p) * dt:.1f} s)"
    top.axvline(r * dt, color="k", ls="--", lw=1.5, label=relearn_label)
    top.set_yticks([POLICY_ROTATE, POLICY_FORWARD], ["rotate", "forward"])
    top.set_ylim(-0.3, 1.3)
    top.set_ylabel("target policy")
    top.set_title(f"Target policy under curious control (seed {seed})", loc="left")
    top.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")

    starts, counts = _rotation_histogram(action[seed], _segment_bounds(schedule, r), schedule)
    widths = (np.minimum(starts + schedule.k, total) - starts) * dt
    bottom_of_bar = np.zeros(starts.size)
    for j, segment in enumerate(_SEGMENTS):
        bottom.bar(
            starts * dt,
            counts[:, j],
            width=widths,
            bottom=bottom_of_bar,
            align="edge",
            color=_SEGMENT_COLOURS[segment],
            edgecolor="white",
            lw=0.5,
            label=_SEGMENT_LABELS[segment],
        )
        bottom_of_bar += counts[:, j]
    if n_seeds > 1:
        all_counts = np.stack(
            [
                _rotation_histogram(action[s], _segment_bounds(schedule, int(r_all[s])), schedule)[
                    1
                ].sum(axis=1)
                for s in range(n_seeds)
            ]
        )
        mean = all_counts.mean(axis=0)
        edges = np.append(starts, total) * dt
        bottom.stairs(mean, edges, color="k", lw=1, label=f"mean over {n_seeds} seeds")
    bottom.axvline(p * dt, color="red", lw=4, alpha=0.8)
    bottom.set_ylim(0, schedule.k * 1.05)
    bottom.set_ylabel(f"rotate-ccw steps per {schedule.k}-step bin")
    bottom.set_xlabel("time (s)")
    bottom.set_title("Rotation steps, by segment", loc="left")
    bottom.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    bottom.set_xlim(schedule.curious_start * dt, total * dt)
    fig.suptitle("Behaviour under curious control (Figure 3)")
    return _save(fig, path)
