"""Offline replay: rerun a horde over a recorded (or simulated) log under `lax.scan`.

A robot log (`curio.log`) holds, for every 30 ms cycle, the agent's active features by
group (`x/<group>`), its signals, the action it chose and that action's μ, and the action and μ
the step learned from (`learned_action`, `learned_mu`: the previous cycle's action as the wheels
executed it). That is all a horde needs to relearn every prediction off-line, far faster than
real time: the same GVFs the robot learned (their δ can be checked against the logged δ), or
thousands of new questions about the same experience (`horde.product_spec`).

Transition t goes from cycle t to cycle t+1 with the action the wheels executed at cycle t and
its μ, as the agent learned them: the chosen action, or, where the watchdog or the driver held
the wheels, the stop the hold sent, with μ = 1 (`curio.agents.surprise.SurpriseAgent.not_taken`
says why), so a replay learns what the live agent learned. A transition is skipped (its μ is
NaN, so nothing is learned and the traces are cut, as `Horde.update` skips a bad step) when the
two cycles are not consecutive (a chunk of the log was lost) or when the agent skipped it (a
hold while the serial port was down: what the wheels did is not known). A log written before
the executed action was logged (no `learned_action`) is read as its agent learned: every held
cycle (`stopped`) skipped.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from curio.core import behavior, horde, horde_scan
from curio.core.fast_horde import FastHorde

__all__ = [
    "ENGINES",
    "ReplayResult",
    "Transitions",
    "load_transitions",
    "replay",
    "simulate_log",
    "wide_spec",
]

# the agent's five actions, each as a target policy that always takes it
ACTION_POLICIES = ("forward", "reverse", "stop", "rotate_cw", "rotate_ccw")


@dataclasses.dataclass(frozen=True)
class Transitions:
    """A log's experience as arrays, one row per cycle (T cycles, T − 1 transitions).

    Attributes:
      x: feature group -> int32 [T, m_g] active indices.
      signals: float32 [T, S].
      action: the action the transition from each row was learned with (the executed one),
        int32 [T]; mu: its μ, float32 [T], NaN where that transition is skipped.
      delta: the δ the agent logged for the transition from each row, float32 [T, G] (NaN
        where unknown), or None; in the horde's own sign (the log's `delta_sign` undone).
      dt: seconds per cycle.
      signal_names, feature_groups ({name: (n, m)}), gvf_names: from the log's meta.
      skipped: how many transitions are skipped (gaps, holds the agent skipped).
      lost: what the log reported it lost or skipped, as lines (`curio.log.LogReport.lines`,
        without its count): gaps by cycle range, duplicate, foreign and damaged chunks.
      check_until: rows before this one may have their replayed δ checked against the logged
        δ; from the first gap on the robot had learned from cycles the log lost, so its δ is
        no longer the replay's to match (None: every row).
    """

    x: dict[str, np.ndarray]
    signals: np.ndarray
    action: np.ndarray
    mu: np.ndarray
    delta: np.ndarray | None
    dt: float
    signal_names: tuple[str, ...]
    feature_groups: dict[str, tuple[int, int]]
    gvf_names: tuple[str, ...]
    skipped: int
    lost: tuple[str, ...] = ()
    check_until: int | None = None

    def __len__(self) -> int:
        return len(self.action)


def load_transitions(log_dir) -> Transitions:
    """Read a robot log directory into `Transitions`.

    Raises:
      ValueError: not a log, or a log without the fields replay needs (features, signals,
        action, μ).
    """
    from curio import log as robot_log

    lg = robot_log.read(log_dir)
    meta, rec = lg.meta, lg.records
    if meta.get("agent") == "rooms":
        raise ValueError(
            f"{log_dir}: a log of seed B's agent (`curio robot --agent rooms`), which has no "
            "GVFs to replay; its decisions (64×64 frames, executed actions, rewards) are in the "
            "run's demo/ directory, which `curio rooms` reads as [demo] files"
        )
    groups = {k: tuple(v) for k, v in meta.get("feature_groups", {}).items()}
    need = ["signals", "action", "mu", "cycle"] + [f"x/{g}" for g in groups]
    missing = [k for k in need if k not in rec]
    if not groups or missing:
        raise ValueError(
            f"{log_dir}: the log lacks what replay needs (feature_groups in meta.json and the "
            f"fields {need}); missing: {missing or ['feature_groups']}"
        )
    if len(lg) < 2:
        raise ValueError(f"{log_dir}: the log holds {len(lg)} complete cycles; replay needs >= 2")
    cycle = rec["cycle"].astype(np.int64)
    x = {g: rec[f"x/{g}"].astype(np.int32) for g in groups}
    signals = rec["signals"].astype(np.float32)
    action = rec["action"].astype(np.int32)
    mu = rec["mu"].astype(np.float32).copy()
    bad = np.zeros(len(cycle), bool)
    bad[:-1] = np.diff(cycle) != 1  # a gap: the next record is not the next cycle
    learned = "learned_action" in rec and "learned_mu" in rec
    if not learned and "stopped" in rec:
        # an older log: its agent learned nothing from a cycle whose command was held
        bad |= rec["stopped"].astype(bool)
    delta = rec["delta"].astype(np.float32) if "delta" in rec else None
    if delta is not None and "delta_sign" in meta:
        # the agent reports a GVF's δ in its cumulant's sign (seed A's draw, −current), the
        # horde learns on the signal as logged: the replay checks the horde's own δ
        delta = delta * np.asarray(meta["delta_sign"], np.float32)
    initial = _initial(log_dir, groups)
    if initial is not None:
        # the agent's first features: the first cycle's transition starts from them
        x = {g: np.concatenate([initial["x"][g], v]) for g, v in x.items()}
        signals = np.concatenate([initial["signals"], signals])
        action = np.concatenate([initial["action"], action])
        mu = np.concatenate([initial["mu"], mu])
        bad = np.concatenate([[cycle[0] != 0], bad])
        # logged δ at cycle c is the transition into cycle c: row c → c + 1 here
        delta = None if delta is None else np.concatenate([delta, delta[-1:] * np.nan])
    elif delta is not None:
        # without the first features, transition k goes from cycle k to k + 1: δ[k + 1]
        delta = np.concatenate([delta[1:], delta[-1:] * np.nan])
    if learned:
        # what each step learned from, as it reported it: the record of cycle c holds the
        # transition into c, which starts at row c with the initial features, else at row c − 1
        shift = 0 if initial is not None else 1
        action[:-1] = rec["learned_action"].astype(np.int32)[shift:]
        mu[:-1] = rec["learned_mu"].astype(np.float32)[shift:]
    bad[-1] = False  # the last row starts no transition
    mu[bad] = np.nan
    # the first row after a gap: the robot's learners had moved on through the lost cycles
    offset = 1 if initial is not None else 0
    jumps = np.flatnonzero(np.diff(cycle) != 1)
    check_until = None
    if initial is not None and cycle[0] != 0:
        check_until = 0
    elif len(jumps):
        check_until = int(jumps[0]) + 1 + offset
    report = lg.report
    lost = tuple(report.lines()[1:]) if report is not None else ()
    return Transitions(
        x=x,
        signals=signals,
        action=action,
        mu=mu,
        delta=delta,
        dt=float(meta.get("dt", 0.03)),
        signal_names=tuple(meta.get("signal_names", ())),
        feature_groups=groups,
        gvf_names=tuple(meta.get("gvf_names", ())),
        skipped=int(np.isnan(mu[:-1]).sum()),
        lost=lost,
        check_until=check_until,
    )


def _initial(log_dir, groups):
    """The log's `initial.json` as one-row arrays, or None when it has none."""
    import json
    import pathlib

    path = pathlib.Path(log_dir) / "initial.json"
    if not path.exists():
        return None
    try:
        init = json.loads(path.read_text())
        return {
            "x": {g: np.asarray([init["x"][g]], np.int32) for g in groups},
            "signals": np.asarray([init["signals"]], np.float32),
            "action": np.asarray([init["action"]], np.int32),
            "mu": np.asarray([init["mu"]], np.float32),
        }
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: unreadable ({err}); remove it to replay without it") from err


def wide_spec(tr: Transitions, num_gvfs: int, *, feature_group: str | None = None, **kw):
    """About `num_gvfs` questions over a log's experience: every signal × every action's
    policy × as many time scales (horizons from 1 to 1000 steps, geometric) as it takes.

    Returns:
      (HordeSpec, pi [5, 5]): the spec and the one-hot target policies, in its policy order.
    """
    per_scale = len(tr.signal_names) * len(ACTION_POLICIES)
    scales = max(1, round(num_gvfs / per_scale))
    horizons = np.unique(np.round(np.geomspace(1, 1000, scales), 6))
    group = feature_group or max(tr.feature_groups, key=lambda g: tr.feature_groups[g][0])
    spec = horde.product_spec(
        signals=tr.signal_names,
        policies=ACTION_POLICIES,
        horizons=tuple(float(h) for h in horizons),
        features={group: tr.feature_groups[group]},
        **kw,
    )
    pi = jnp.stack([behavior.one_hot(a) for a in range(len(ACTION_POLICIES))])
    return spec, pi


@dataclasses.dataclass(frozen=True)
class ReplayResult:
    """What a replay measured.

    Attributes:
      steps: transitions replayed; seconds: wall time of the replay (compiled, warm);
      compile_seconds: the first call's compilation; real_time_factor: steps·dt / seconds.
      delta: the replayed δ, [steps, M] (None unless kept); last: the last step's HordeInfo.
      max_delta_error: max |replayed δ − logged δ| over the logged GVFs, when comparable.
      state: the horde's state after the replay.
    """

    steps: int
    seconds: float
    compile_seconds: float
    real_time_factor: float
    delta: np.ndarray | None
    last: Any
    max_delta_error: float | None
    state: Any


def replay(
    tr: Transitions,
    h: horde.Horde | FastHorde,
    pi,
    *,
    state=None,
    chunk: int = 8192,
    keep_delta: bool = True,
    unroll: int | None = None,
    engine: str = "auto",
    progress=None,
) -> ReplayResult:
    """Rerun a horde over the transitions with one jitted `lax.scan` per chunk.

    Args:
      tr: Transitions (from `load_transitions` or `simulate_log`).
      h: the horde to learn with: its spec's signals and feature groups must be the log's.
      pi: [P, A] target policies in the spec's policy order (constant over the log).
      state: the horde's starting state (default `h.init()`: learning from scratch, as the
        robot's agent starts).
      chunk: transitions per scan call (bounds the outputs held in memory).
      keep_delta: return δ per step ([steps, M]); leave off for large hordes.
      unroll: steps per iteration of the XLA loop (`lax.scan`'s unroll); by default 4 for the
        "scan" engine (its packed vectors then alternate between two buffers instead of being
        copied each step) and 1 otherwise.
      engine: how a `Horde` is stepped (a `FastHorde` always steps with its own update):
        "exact", `Horde.update` itself under `lax.scan`, so that δ is the very number the robot
        computed (max_delta_error 0 on a robot's own log); "scan", `horde_scan.scan`, the same
        arithmetic in fewer XLA operations; "compiled", `horde_compiled`'s Numba loop, the same
        arithmetic with no per-operation cost; "auto" (the default), "compiled" where Numba is
        installed, else "scan". "scan" and "compiled" equal "exact" to floating-point rounding.
      progress: optional callable(done, total) after each chunk.

    Returns:
      ReplayResult. The replay is timed after a first, compiling call on the first chunk's
      shape; the time counts every chunk including that first one's rerun.
    """
    for name in h.spec.signals:
        if name not in tr.signal_names:
            raise ValueError(f"the horde's signal {name!r} is not in the log's {tr.signal_names}")
    for g, (n, m) in h.spec.features.items():
        if tuple(tr.feature_groups.get(g, ())) != (n, m):
            raise ValueError(
                f"the horde's feature group {g!r} = {(n, m)} does not match the log's "
                f"{tr.feature_groups}"
            )
    order = [tr.signal_names.index(s) for s in h.spec.signals]
    signals = tr.signals[:, order]
    steps = len(tr) - 1
    if steps < 1:
        raise ValueError("replay needs at least 2 cycles")
    chunk = max(1, min(chunk, steps))
    pi = jnp.asarray(pi, jnp.float32)
    engine = _engine(h, engine)
    if unroll is None:
        unroll = 4 if engine == "scan" else 1
    if engine in ("scan", "compiled"):
        for g in h.groups:  # the packed scan's scatter and the compiled loop trust their indices
            bad = (tr.x[g.name] < 0) | (tr.x[g.name] >= g.num_features)
            if bad.any():
                row = int(np.argmax(bad.any(axis=1)))
                raise ValueError(
                    f"the log's x/{g.name} row {row} holds an index outside [0, {g.num_features}):"
                    f" {tr.x[g.name][row][bad[row]][:5].tolist()}"
                )

    def rows(lo, hi, to=jnp.asarray):  # rows lo..hi: transition t goes from row t to row t + 1
        return dict(
            x={g: to(tr.x[g][lo : hi + 1]) for g in h.spec.features},
            signals=to(signals[lo : hi + 1]),
            action=to(tr.action[lo:hi]),
            mu=to(tr.mu[lo:hi]),
        )

    def inputs(lo, hi):  # the rows (the XLA and compiled scans), or the steps but the last and it
        if engine == "scan":
            return rows(lo, hi)
        if engine == "compiled":
            return rows(lo, hi, to=np.asarray)
        both = span(lo, hi)
        return jax.tree.map(lambda v: v[:-1], both), jax.tree.map(lambda v: v[-1], both)

    def span(lo, hi):
        return dict(
            x={g: jnp.asarray(tr.x[g][lo:hi]) for g in h.spec.features},
            x_next={g: jnp.asarray(tr.x[g][lo + 1 : hi + 1]) for g in h.spec.features},
            signals=jnp.asarray(signals[lo:hi]),
            signals_next=jnp.asarray(signals[lo + 1 : hi + 1]),
            action=jnp.asarray(tr.action[lo:hi]),
            mu=jnp.asarray(tr.mu[lo:hi]),
        )

    # a small horde's step is a few microseconds: XLA's concurrency-optimised scheduler only
    # adds thread hand-offs to it (measured: 7.8 → 3.9 µs per step for seed A's two GVFs)
    options = {"xla_cpu_enable_concurrency_optimized_scheduler": h.num_gvfs > 64}

    def last_step(state, xs):
        # the span's last step on its own, for its full report: the loop keeps only δ, so XLA
        # drops the rest of HordeInfo from the loop's body
        state, last = h.update(state, pi=pi, **xs)
        return state, last.delta[None], last

    @functools.partial(jax.jit, compiler_options=options)
    def run(state, xs):
        if engine == "scan":
            stream, final = _split_last(xs)
            deltas = jnp.zeros((0, h.num_gvfs))
            if stream is not None:
                state, deltas = horde_scan.scan(h, state, stream, pi, unroll=unroll)
        else:
            head, final = xs

            def step(s, i):
                s, info = h.update(s, pi=pi, **i)
                return s, info.delta if keep_delta else None

            state, deltas = jax.lax.scan(step, state, head, unroll=unroll)
        state, d_last, last = last_step(state, final)
        return state, deltas if keep_delta else None, d_last, last

    def compiled(state, xs):
        from curio.core import horde_compiled

        stream, final = _split_last(xs)
        deltas = np.zeros((0, h.num_gvfs), np.float32)
        if stream is not None:
            state, deltas = horde_compiled.run(h, state, stream, pi)
        state, d_last, last = final_step(state, final)
        return state, deltas if keep_delta else None, d_last, last

    final_step = jax.jit(last_step, compiler_options=options)
    advance = compiled if engine == "compiled" else run
    state = h.init() if state is None else state
    spans = [(lo, min(lo + chunk, steps)) for lo in range(0, steps, chunk)]
    t0 = time.perf_counter()
    # compiles the full chunk's shape (and the compiled engine's loop and its knowns' program)
    jax.block_until_ready(advance(state, inputs(*spans[0])))
    if spans[-1][1] - spans[-1][0] != spans[0][1] - spans[0][0]:
        jax.block_until_ready(advance(state, inputs(*spans[-1])))
    compile_seconds = time.perf_counter() - t0
    deltas, last = [], None
    t0 = time.perf_counter()
    for lo, hi in spans:
        state, d, d_last, last = advance(state, inputs(lo, hi))
        if keep_delta:
            deltas += [d, d_last]
        if progress is not None:
            jax.block_until_ready(state)
            progress(hi, steps)
    jax.block_until_ready((state, last))
    seconds = time.perf_counter() - t0
    delta = np.concatenate([np.asarray(d) for d in deltas]) if keep_delta else None
    error = None
    if keep_delta and tr.delta is not None and tuple(h.names) == tr.gvf_names:
        logged = tr.delta[:steps]
        ok = np.isfinite(tr.mu[:steps]) & np.all(np.isfinite(logged), axis=1)
        if tr.check_until is not None:
            ok[tr.check_until :] = False  # after a gap: not comparable (see Transitions)
        if ok.any():
            error = float(np.nanmax(np.abs(delta[ok] - logged[ok])))
    return ReplayResult(
        steps=steps,
        seconds=seconds,
        compile_seconds=compile_seconds,
        real_time_factor=steps * tr.dt / seconds if seconds > 0 else float("inf"),
        delta=delta,
        last=last,
        max_delta_error=error,
        state=state,
    )


ENGINES = ("auto", "compiled", "scan", "exact")


def _engine(h, engine: str) -> str:
    """The engine `replay` uses for this horde: "auto" resolved, the choice checked."""
    if engine not in ENGINES:
        raise ValueError(f"engine: expected one of {ENGINES}, got {engine!r}")
    if not isinstance(h, horde.Horde):
        if engine in ("compiled", "scan"):
            raise ValueError(
                f"engine {engine!r} steps a Horde; a {type(h).__name__} replays with its own "
                "update (engine 'auto' or 'exact')"
            )
        return "exact"
    if engine == "auto":
        from curio.core import horde_compiled

        return "compiled" if horde_compiled.available() else "scan"
    if engine == "compiled":
        from curio.core import horde_compiled

        if not horde_compiled.available():
            raise ValueError(
                "engine 'compiled' needs Numba (pip install 'curio-robot[replay]'); "
                "engine 'scan' needs nothing more"
            )
    return engine


def _split_last(stream):
    """A stream of rows 0..T as (the stream of its first T − 1 transitions, or None when T is 1,
    and the last transition as `Horde.update`'s keyword arguments)."""
    last = dict(
        x={g: v[-2] for g, v in stream["x"].items()},
        x_next={g: v[-1] for g, v in stream["x"].items()},
        signals=stream["signals"][-2],
        signals_next=stream["signals"][-1],
        action=stream["action"][-1],
        mu=stream["mu"][-1],
    )
    if stream["action"].shape[0] == 1:
        return None, last
    head = dict(
        x={g: v[:-1] for g, v in stream["x"].items()},
        signals=stream["signals"][:-1],
        action=stream["action"][:-1],
        mu=stream["mu"][:-1],
    )
    return head, last


def simulate_log(
    out,
    *,
    steps: int,
    config_path="configs/robot_create.toml",
    seed: int = 0,
    chunk_records: int = 4096,
    holds=(),
):
    """Write a robot-format log of seed A's agent in the simulated pen, `steps` cycles long.

    The non-reactive behaviour drives (as the robot's agent does before it turns curious); the
    log has the fields and meta a robot run writes that replay reads, so `curio replay` can be
    tried and benchmarked without a robot. The simulation runs under `lax.scan`.

    `holds`, (first, end) cycle ranges (end excluded), stands in for the robot's watchdog: on
    those cycles the world gets the stop instead of the agent's command, the agent is told so
    with `not_taken`, and the log marks them `stopped`, as `curio.robot.loop.Loop` does.

    Returns:
      the log directory (`out`).
    """
    import pathlib

    from curio import envs
    from curio import log as robot_log
    from curio.agents.surprise import SIGNALS, SurpriseAgent, agent_config

    text = pathlib.Path(config_path).read_text()
    agent = SurpriseAgent(agent_config(text, config_path))
    env = envs.Pen()
    key = jax.random.key(seed)
    k_env, k_agent, k_run = jax.random.split(key, 3)
    ws = env.reset(k_env)
    astate = agent.init(k_agent, ws.obs)

    held = np.zeros(steps, bool)
    for first, end in holds:
        held[first:end] = True

    @jax.jit
    def run(carry, xs):
        def step(c, x):
            (ws, a), (k, hold) = c, x
            a, command, info = agent.act(a, ws.obs, k)
            command = jnp.where(hold, jnp.zeros_like(command), command)  # the hold's stop
            ws = env.step(ws, command)
            stopped = agent.not_taken(a, jnp.zeros(2, jnp.float32))
            a = jax.tree.map(lambda s, n: jnp.where(hold, s, n), stopped, a)
            return (ws, a), (info, command)

        return jax.lax.scan(step, carry, xs)

    _, (infos, commands) = run((ws, astate), (jax.random.split(k_run, steps), jnp.asarray(held)))
    infos = jax.tree.map(np.asarray, infos)
    commands = np.asarray(commands, np.float32)
    meta = {
        "model": "simulated pen",
        "dt": float(env.dt),
        "gvf_names": list(agent.horde.names),
        "delta_sign": np.asarray(agent.sign).tolist(),
        "signal_names": list(SIGNALS),
        "policy_names": ["rotate", "forward"],
        "feature_groups": {k: list(v) for k, v in agent.horde.spec.features.items()},
        "config_text": text,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "simulated": True,
    }
    with robot_log.Writer(out, meta, chunk_records=chunk_records) as writer:
        robot_log.write_json(
            out,
            "initial.json",
            {
                "x": {k: np.asarray(v).tolist() for k, v in astate.x.items()},
                "signals": np.asarray(astate.signals).tolist(),
                "action": int(astate.action),
                "mu": float(astate.mu),
            },
        )
        for t in range(steps):
            record = {
                "cycle": np.int64(t),
                "command": commands[t],
                "stopped": np.bool_(held[t]),
            }
            for name, value in infos._asdict().items():
                if isinstance(value, dict):
                    for k, v in value.items():
                        record[f"{name}/{k}"] = v[t]
                else:
                    record[name] = value[t]
            writer.append(record)
    return out
