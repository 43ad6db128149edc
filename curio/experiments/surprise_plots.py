"""Figures 2 and 3 of seed A's payload experiment and the relearning curve, from the time
series that `surprise_metrics` describes and scores.

- `plot_figure2`: one seed's surprise of both GVFs over the whole run, the payload and the phases,
- `plot_figure3`: the rotation GVF's surprise and the policy shares before and after relearning,
- `plot_relearning`: the rotation GVF's relearning over every seed, median and quartiles.

matplotlib is imported inside `_new_figure`, so importing this module stays light.
"""

from __future__ import annotations

import pathlib
import warnings
from collections.abc import Mapping

import numpy as np

from .surprise_metrics import (
    ACTION_ROTATE_CCW,
    GVF_FORWARD,
    GVF_ROTATION,
    POLICY_ROTATE,
    SEGMENTS,
    TRUTH_FACTOR,
    TRUTH_WINDOW,
    Schedule,
    mean_in,
    relative_error,
    relearn_steps,
    segment_bounds,
    validate_timeseries,
)

__all__ = ["plot_figure2", "plot_figure3", "plot_relearning"]

_SEGMENT_LABELS = {
    "before_payload": "before payload",
    "surprised": "surprised",
    "after_relearning": "after relearning",
}
_SEGMENT_COLOURS = {"before_payload": "C0", "surprised": "C1", "after_relearning": "C2"}
_PNG_DPI = 110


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


def _binned(values, width: int, reduce=np.nanmax):
    """`values` [..., T] reduced over consecutive bins of `width` steps → ([..., B], bin starts
    [B]); the last bin may be shorter. Down-sampling keeps a figure quick to draw."""
    values = np.asarray(values, np.float64)
    n = values.shape[-1]
    starts = np.arange(0, n, width)
    pad = starts.size * width - n
    padded = np.concatenate([values, np.full((*values.shape[:-1], pad), np.nan)], axis=-1).reshape(
        (*values.shape[:-1], starts.size, width)
    )
    with warnings.catch_warnings():  # an all-NaN bin is NaN: a gap in the line
        warnings.simplefilter("ignore", RuntimeWarning)
        return reduce(padded, axis=-1), starts


def _first_rotation(action, start: int) -> np.ndarray:
    """Each seed's first rotate-ccw step at or after `start` (−1 if none), [S]."""
    ccw = np.asarray(action)[:, start:] == ACTION_ROTATE_CCW
    first = np.argmax(ccw, axis=1) + start
    return np.where(ccw.any(axis=1), first, -1)


def _aligned(values, onsets, before: int, after: int) -> np.ndarray:
    """values [S, T] cut to [onset − before, onset + after) for each seed, NaN outside, [S, W]."""
    n_seeds, total = values.shape
    out = np.full((n_seeds, before + after), np.nan)
    for s, onset in enumerate(onsets):
        if onset < 0:
            continue
        lo, hi = onset - before, onset + after
        a, b = max(lo, 0), min(hi, total)
        out[s, a - lo : b - lo] = values[s, a:b]
    return out


def _nan_quantiles(rows, qs) -> np.ndarray:
    """`np.nanpercentile(rows, 100 · qs, axis=0)` (linear interpolation) in one sort, [Q, N]:
    NumPy's own falls back to a Python loop over the columns when any value is NaN."""
    rows = np.sort(np.asarray(rows, np.float64), axis=0)  # NaN sorts last
    count = np.sum(~np.isnan(rows), axis=0)
    out = np.full((len(qs), rows.shape[1]), np.nan)
    have = count > 0
    cols = np.flatnonzero(have)
    for i, q in enumerate(qs):
        pos = q * (count[have] - 1)
        lo = np.floor(pos).astype(int)
        hi = np.minimum(lo + 1, count[have] - 1)
        frac = pos - lo
        out[i, have] = rows[lo, cols] * (1 - frac) + rows[hi, cols] * frac
    return out


def _band(ax, x, rows, colour, label):
    """Median over the rows and the 25–75 % band, where at least one row has a value."""
    low, mid, high = _nan_quantiles(rows, (0.25, 0.5, 0.75))
    ax.fill_between(x, low, high, color=colour, alpha=0.25, lw=0)
    ax.plot(x, mid, color=colour, lw=1.2, label=f"{label}: median, 25–75 % band")


def plot_figure2(ts: Mapping, schedule: Schedule, path, seed: int = 0) -> pathlib.Path:
    """Figure 2: the surprise Z of the forward (top) and rotation (bottom) GVFs.

    Left: one seed's whole run, time in s with the three phases in proportion, each line the
    largest Z in 1-s bins (so no spike is lost to down-sampling), the curious run in colour and
    its control run (non-reactive again after the payload) in grey. Right: every seed aligned
    on its first counter-clockwise rotation after the payload, the median over seeds and the
    25–75 % band, curious against control. All four panels share one Z scale; τ is dashed.

    Args:
      ts: time series with the keys of `TIMESERIES_KEYS`, [S, T, …].
      schedule: the run's `Schedule`.
      path: where to write the PNG; parent folders are created.
      seed: which seed the left panels draw, in [0, S).

    Returns:
      The path written, as a `pathlib.Path`.
    """
    arrays = validate_timeseries(ts, schedule)
    z, zc = arrays["z"], arrays["z_control"]
    n_seeds = z.shape[0]
    seed = _check_seed(seed, n_seeds)
    dt, p = schedule.dt, schedule.payload_start
    width = max(1, round(1.0 / dt))  # 1-s bins
    before, after = round(20 / dt), round(60 / dt)
    onsets = _first_rotation(arrays["action"], p)
    onsets_control = _first_rotation(arrays["action_control"], p)

    fig = _new_figure(figsize=(12, 6))  # fixed margins: a constrained layout draws twice
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.09, top=0.9, wspace=0.06, hspace=0.2)
    axes = fig.subplots(2, 2, sharey=True, width_ratios=(2.2, 1))
    finite = np.concatenate([z[np.isfinite(z)], [schedule.tau]])
    top = max(1.05 * float(np.max(finite)), 2 * schedule.tau)
    for row, (gvf, name, colour) in enumerate(
        ((GVF_FORWARD, "forward GVF", "C0"), (GVF_ROTATION, "rotation GVF", "C3"))
    ):
        left, right = axes[row]
        peaks, starts = _binned(z[seed, :, gvf], width)
        left.plot(starts * dt, peaks, color=colour, lw=0.8, label=f"curious run, seed {seed}")
        control, _ = _binned(zc[seed, p:, gvf], width)
        left.plot(
            (p + starts[: control.size]) * dt,
            control,
            color="grey",
            lw=0.8,
            label="control run (non-reactive after the payload)",
        )
        for boundary in (schedule.curious_start, p):
            left.axvline(boundary * dt, color="k", lw=0.8)
        for start, label in (
            (0, "1 non-reactive"),
            (schedule.curious_start, "2"),
            (p, "3 payload"),
        ):
            left.text(
                start * dt,
                1.0,
                f" {label}",
                transform=left.get_xaxis_transform(),
                ha="left",
                va="bottom",
                fontsize="small",
                color="dimgrey",
            )
        left.set_xlim(0, schedule.total * dt)
        left.set_ylabel(f"{name}: surprise Z\n(largest in each 1-s bin)")
        x = np.arange(-before, after) * dt
        aligned = _aligned(z[:, :, gvf], onsets, before, after)
        aligned_c = _aligned(zc[:, :, gvf], onsets_control, before, after)
        xb = _binned(x[None], 10, np.nanmean)[0][0]
        _band(right, xb, _binned(aligned_c, 10, np.nanmean)[0], "grey", "control")
        _band(right, xb, _binned(aligned, 10, np.nanmean)[0], colour, "curious")
        right.axvline(0, color="k", lw=0.8)
        right.set_xlim(x[0], x[-1])
        for ax in (left, right):
            ax.axhline(schedule.tau, color="k", ls="--", lw=1, label=f"τ = {schedule.tau:g}")
            ax.legend(loc="upper right", fontsize="x-small")
    axes[0, 0].set_ylim(min(0.0, float(np.min(finite))), top)
    axes[1, 0].set_xlabel("time (s)")
    axes[1, 1].set_xlabel("time from the first ccw rotation after the payload (s)")
    axes[0, 1].set_title(f"all {n_seeds} seeds aligned", fontsize="medium")
    fig.suptitle("Surprise of the forward and rotation GVFs (Figure 2)")
    return _save(fig, path)


def plot_figure3(ts: Mapping, schedule: Schedule, path, seed: int = 0) -> pathlib.Path:
    """Figure 3: which target policy the curious behaviour follows, and its rotations.

    Top: every seed's target policy over the curious period (rotate orange, forward blue; the
    majority in each 1-s bin), time from the payload in s, each seed's relearn step
    (`relearn_step`) ticked. Bottom left: the share of steps following the rotate policy before
    the payload, while surprised and after relearning, mean over seeds with ± 1 sd error bars
    (ddof 1) and each seed as a dot. Bottom right: rotate-ccw steps over the
    curious period in bins of 4k steps as a share of the bin, mean over seeds ± 1 sd, the curious
    run against the control run (from the payload, when the two part).

    Args:
      ts: time series with the keys of `TIMESERIES_KEYS`, [S, T, …].
      schedule: the run's `Schedule`.
      path: where to write the PNG; parent folders are created.
      seed: unused by the drawing (all seeds are drawn), checked to be in [0, S).

    Returns:
      The path written, as a `pathlib.Path`.
    """
    from matplotlib.colors import ListedColormap

    arrays = validate_timeseries(ts, schedule)
    z, policy = arrays["z"], arrays["policy"]
    n_seeds = z.shape[0]
    _check_seed(seed, n_seeds)
    dt, cs, p, total, k = (
        schedule.dt,
        schedule.curious_start,
        schedule.payload_start,
        schedule.total,
        schedule.k,
    )
    r = relearn_steps(z[:, :, GVF_ROTATION], schedule)

    fig = _new_figure(figsize=(11, 7))  # fixed margins: a constrained layout draws twice
    grid = fig.add_gridspec(
        2,
        2,
        height_ratios=(1, 1.1),
        left=0.08,
        right=0.8,
        bottom=0.08,
        top=0.9,
        hspace=0.3,
        wspace=0.3,
    )
    top = fig.add_subplot(grid[0, :])
    width = max(1, round(1.0 / dt))
    rotate_share, _starts = _binned(
        (policy[:, cs:] == POLICY_ROTATE).astype(float), width, np.nanmean
    )
    extent = ((cs - p) * dt, (total - p) * dt, n_seeds - 0.5, -0.5)
    top.imshow(
        rotate_share >= 0.5,
        aspect="auto",
        interpolation="nearest",
        extent=extent,
        cmap=ListedColormap(["#9ecae1", "#fd8d3c"]),
        vmin=0,
        vmax=1,
    )
    top.scatter(
        (r - p) * dt,
        np.arange(n_seeds),
        marker="|",
        s=120,
        color="k",
        label="relearned (Z quiet for k steps)",
    )
    top.axvline(0, color="red", lw=3, alpha=0.8, label="payload added")
    top.set_yticks(np.arange(n_seeds))
    top.set_ylabel("seed")
    top.set_xlabel("time from the payload (s)   orange: rotate policy, blue: forward policy")
    top.set_title("Target policy under curious control", loc="left", fontsize="medium")
    top.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")

    bars = fig.add_subplot(grid[1, 0])
    shares = np.array(
        [
            [
                mean_in(policy[s] == POLICY_ROTATE, *segment_bounds(schedule, int(r[s]))[seg])
                for seg in SEGMENTS
            ]
            for s in range(n_seeds)
        ]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(shares, axis=0)
        sd = np.nanstd(shares, axis=0, ddof=1) if n_seeds > 1 else np.zeros(len(SEGMENTS))
    xs = np.arange(len(SEGMENTS))
    bars.bar(
        xs,
        mean,
        yerr=sd,
        capsize=4,
        color=[_SEGMENT_COLOURS[g] for g in SEGMENTS],
        alpha=0.8,
        label=f"mean ± 1 sd over {n_seeds} seeds (ddof 1)",
    )
    for j in range(len(SEGMENTS)):
        bars.scatter(
            np.full(n_seeds, xs[j]) + np.linspace(-0.2, 0.2, n_seeds),
            shares[:, j],
            s=10,
            color="k",
            zorder=3,
            label="one seed" if j == 0 else None,
        )
    bars.set_xticks(xs, [_SEGMENT_LABELS[g] for g in SEGMENTS])
    bars.set_ylim(0, 1.05)
    bars.set_ylabel("share of steps following\nthe rotate policy")
    bars.legend(loc="lower center", fontsize="x-small")

    hist = fig.add_subplot(grid[1, 1])
    span = 4 * k  # bins of 4k steps: the k-step blocks alone alternate 0 and k
    for key, colour, label, first in (
        ("action", "C1", "curious", cs),
        ("action_control", "grey", "control (non-reactive)", p),
    ):
        ccw = (arrays[key][:, first:] == ACTION_ROTATE_CCW).astype(float)
        share, starts = _binned(ccw, span, np.nanmean)
        m = share.mean(axis=0)
        spread = share.std(axis=0, ddof=1) if n_seeds > 1 else np.zeros_like(m)
        x = (first + starts - p) * dt
        hist.step(x, m, where="post", color=colour, lw=1.2, label=f"{label}: mean over seeds")
        hist.fill_between(x, m - spread, m + spread, step="post", color=colour, alpha=0.2, lw=0)
    hist.axvline(0, color="red", lw=3, alpha=0.8)
    hist.set_ylim(0, 1.05)
    hist.set_xlim((cs - p) * dt, (total - p) * dt)
    hist.set_xlabel("time from the payload (s)")
    hist.set_ylabel(f"share of steps rotating ccw\n(bins of {span} steps, ± 1 sd band)")
    hist.legend(loc="upper right", fontsize="x-small")
    fig.suptitle("Behaviour under curious control (Figure 3)")
    return _save(fig, path)


def plot_relearning(ts: Mapping, schedule: Schedule, path) -> pathlib.Path:
    """The rotation GVF's prediction error against the Monte-Carlo truth, curious and control.

    The relative error |v̂ − v| / |v| at the sampled steps, averaged over TRUTH_WINDOW samples
    a seed, time from the payload in s, the median over seeds and the 25–75 % band; left at
    every sampled state, right only at those reached by a ccw rotation (the states the rotation
    question's own policy visits). The median over seeds of TRUTH_FACTOR times the error before
    the payload (the level `truth_relearn_step` waits for) is dotted.

    Returns:
      The path written, as a `pathlib.Path`.
    """
    arrays = validate_timeseries(ts, schedule)
    p, dt = schedule.payload_start, schedule.dt
    fig = _new_figure(figsize=(12, 4))  # fixed margins: a constrained layout draws twice
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.13, top=0.85, wspace=0.05)
    axes = fig.subplots(1, 2, sharey=True)
    for ax, only_rotation, title in (
        (axes[0], False, "every sampled state"),
        (axes[1], True, "states reached by a ccw rotation"),
    ):
        levels = []
        for suffix, colour, label in (("", "C3", "curious"), ("_control", "grey", "control")):
            error = relative_error(arrays[f"prediction{suffix}"], arrays[f"truth{suffix}"])
            if only_rotation:
                after_ccw = np.zeros_like(error, bool)
                after_ccw[:, 1:] = arrays[f"action{suffix}"][:, :-1] == ACTION_ROTATE_CCW
                error = np.where(after_ccw, error, np.nan)
            sampled = np.flatnonzero(~np.all(np.isnan(arrays[f"truth{suffix}"]), axis=0))
            if sampled.size == 0:
                continue
            smooth, starts = _binned(error[:, sampled], TRUTH_WINDOW, np.nanmean)
            _band(ax, (sampled[starts] - p) * dt, smooth, colour, label)
            before = sampled[sampled < p]
            if before.size and not suffix:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    levels = TRUTH_FACTOR * np.nanmean(error[:, before], axis=1)
        if len(levels) and np.any(np.isfinite(levels)):
            ax.axhline(
                float(np.nanmedian(levels)),
                color="k",
                ls=":",
                lw=1,
                label=f"{TRUTH_FACTOR:g} × the error before the payload (median)",
            )
        ax.axvline(0, color="red", lw=3, alpha=0.8, label="payload added")
        ax.set_xlabel("time from the payload (s)")
        ax.set_title(title, fontsize="medium")
        ax.legend(loc="upper right", fontsize="x-small")
    axes[0].set_ylabel(f"rotation GVF: |v̂ − v| / |v|\n(mean of {TRUTH_WINDOW} samples)")
    axes[0].set_ylim(bottom=0)
    fig.suptitle("Relearning against the truth (Monte-Carlo roll-outs of the rotate policy)")
    return _save(fig, path)
