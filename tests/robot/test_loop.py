"""The robot loop and its watchdog, against small in-process fakes of the link and the camera.

The schedule and the watchdog's decisions are tested with a fake clock; the loop itself runs in
real time against fakes, and the tests check what it did (cycles logged, wheels stopped, the
order of the shutdown), never how fast.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
import types
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from curio import log
from curio.robot.loop import Loop, Percentiles, RobotConfig, Schedule, Watchdog, make_step
from curio.robot.types import Frame, LinkStats, SensorFrame
from tests.helpers import ROOT

MODES = {0: "off", 1: "passive", 2: "safe", 3: "full"}
MODEL = types.SimpleNamespace(name="create2", stream_ids=(7, 23, 35))
NAMES = {7: "bumps_wheel_drops", 23: "current", 35: "oi_mode"}


def observe(values, model):
    return {
        "bump": np.array([values[7] & 2, values[7] & 1], bool),
        "current": np.float32(values[23]),
    }


def safety(values):
    return {"wheel_drop": bool(values[7] & 0b1100), "cliff": False, "oi_mode": MODES[values[35]]}


class FakeLink:
    """Streams a sensor frame every `every` s from a thread; can stall; records what it got."""

    def __init__(self, calls=None, every=0.005):
        self.values = {7: 0, 23: -300, 35: 2}
        self.calls = calls if calls is not None else []
        self.drives: list[tuple[float, float, float]] = []
        self.camera_ts: list[float | None] = []
        self.stop_times: list[float] = []
        self.stalled = threading.Event()
        self._frame = None
        self._seq = 0
        self._done = threading.Event()
        self.every = every
        self._thread = threading.Thread(target=self._stream, daemon=True)
        self._thread.start()

    def _stream(self):
        while not self._done.wait(self.every):
            if not self.stalled.is_set():
                self._frame = SensorFrame(dict(self.values), time.monotonic(), self._seq)
                self._seq += 1

    def latest(self):
        return self._frame

    def drive(self, left, right, camera_t=None):
        self.drives.append((time.monotonic(), left, right))
        self.camera_ts.append(camera_t)

    def stop_wheels(self):
        self.stop_times.append(time.monotonic())
        self.calls.append("stop")

    def stats(self):
        return LinkStats(self._seq, 0, 0, 0, 0, True)

    def close(self):
        self.calls.append("close")
        self._done.set()


class FakeCamera:
    def __init__(self):
        self.image = np.zeros((12, 16, 3), np.uint8)

    def latest(self):
        return Frame(self.image, time.monotonic(), 0)


class Info(NamedTuple):
    delta: jax.Array
    z: jax.Array
    policy: jax.Array
    action: jax.Array
    mu: jax.Array
    x: dict
    signals: jax.Array


def agent_step(state, obs, key):
    """A stand-in agent: counts its steps, drives forward, reports a z that is its count."""
    state = state + 1
    info = Info(
        delta=jnp.zeros(2),
        z=jnp.stack([state, -state]).astype(jnp.float32),
        policy=jnp.int32(-1),
        action=jnp.int32(0),
        mu=jnp.float32(1.0),
        x={"trace": jnp.zeros(1, jnp.int32), "pixels": jnp.arange(4, dtype=jnp.int32)},
        signals=jnp.stack([obs["current"], 1.0, jnp.any(obs["bump"]).astype(jnp.float32)]),
    )
    return state, jnp.array([0.1, 0.2], jnp.float32), info


_STEP = make_step(agent_step, jax.random.PRNGKey(0))


class Recorder:
    """A log writer and a checkpointer that note when they flush, close and save."""

    def __init__(self, calls, directory):
        self.calls = calls
        self.writer = log.Writer(directory, {"model": "create2"}, chunk_records=8)

    def append(self, record):
        self.writer.append(record)

    def flush(self):
        self.calls.append("flush")
        self.writer.flush()

    def close(self):
        self.calls.append("log closed")
        self.writer.close()

    def save(self, step, tree):
        self.calls.append("checkpoint")
        self.saved = (step, tree)


def make_loop(tmp_path, *, step=_STEP, period=0.02, calls=None, trainer=None, **config):
    calls = calls if calls is not None else []
    link = FakeLink(calls)
    rec = Recorder(calls, tmp_path / "log")
    loop = Loop(
        step=step,
        state=jnp.int32(0),
        link=link,
        camera=FakeCamera(),
        writer=rec,
        config=RobotConfig(period=period, **({"checkpoint_every_s": 0.0} | config)),
        model=MODEL,
        checkpointer=rec,
        observe=observe,
        safety=safety,
        packet_name=lambda i, m: NAMES[i],
        trainer=trainer,
    )
    loop.wait_ready(5.0)
    return loop, link, rec, calls


# --- the schedule ----------------------------------------------------------------------------


def test_deadlines_do_not_drift_over_many_cycles():
    period, t0 = 0.03, 12345.678
    s = Schedule(t0, period)
    rng = np.random.default_rng(0)
    for _k in range(1, 200_001):
        now = s.deadline + rng.uniform(0, 0.9 * period)  # each cycle's work ends in time
        deadline, overran = s.advance(now)
        assert not overran
    # the last deadline is t₀ + 2·10⁵·period, as computed once, not summed
    assert deadline == t0 + 200_000 * period
    assert s.overruns == 0


def test_after_an_overrun_the_schedule_re_anchors_instead_of_bursting():
    s = Schedule(0.0, 0.03)
    assert s.advance(0.01) == (0.03, False)
    # cycle 1 (0.03) takes 100 ms: cycles 2, 3 and 4's deadlines are missed; no catching up
    assert s.advance(0.13) == (0.13, True)
    starts = [s.advance(s.deadline + 0.001)[0] for _ in range(3)]
    np.testing.assert_allclose(starts, [0.16, 0.19, 0.22])
    assert s.overruns == 1 and s.streak == 0
    # overruns in a row are counted as a streak
    for n in range(1, 4):
        s.advance(s.deadline + 0.05)
        assert s.streak == n
    assert s.overruns == 4


def test_a_schedule_needs_a_positive_period():
    with pytest.raises(ValueError, match="period"):
        Schedule(0.0, 0.0)


# --- the watchdog, with a fake clock ---------------------------------------------------------


class ClockLink:
    def __init__(self):
        self.frame = SensorFrame({}, 0.0, 0)
        self.stops: list[str] = []
        self.drives = []

    def latest(self):
        return self.frame

    def stop_wheels(self):
        self.stops.append("stop")

    def drive(self, left, right, camera_t=None):
        self.drives.append((left, right))


def test_watchdog_stops_on_stale_data_latches_and_releases_on_fresh_frames():
    link = ClockLink()
    wd = Watchdog(link, period=0.03, stale_cycles=3, restop_interval=0.1)
    wd.check(0.089)  # 89 ms old: fine
    assert not wd.holding and link.stops == []
    assert wd.drive(0.1, 0.1) and link.drives == [(0.1, 0.1)]
    wd.check(0.091)  # older than 3 cycles: stop at once
    assert wd.holding and link.stops == ["stop"] and wd.stale_stops == 1
    assert not wd.drive(0.1, 0.1) and len(link.drives) == 1  # the loop's command is held back
    wd.check(0.15)  # still stale: no second stop before the re-stop interval ...
    assert link.stops == ["stop"]
    wd.check(0.192)  # ... then one again, in case the first was lost
    assert link.stops == ["stop", "stop"] and wd.stale_stops == 1
    link.frame = SensorFrame({}, 0.2, 1)  # fresh frames again
    wd.check(0.21)
    assert not wd.holding and wd.drive(0.2, 0.2)
    wd.check(0.40)  # a second stall is a second stale stop
    assert wd.stale_stops == 2 and [r for _, r in wd.stops] == ["stale", "stale"]


def test_watchdog_stops_when_the_loop_stops_beating():
    link = ClockLink()
    wd = Watchdog(link, period=0.03, overrun_limit=3)
    link.frame = SensorFrame({}, 1.0, 0)
    wd.beat(1.0)
    wd.check(1.05)
    assert not wd.holding
    link.frame = SensorFrame({}, 1.08, 1)  # the sensors stream on
    wd.check(1.091)  # no cycle started for more than 3 periods
    assert wd.reasons == {"loop"} and link.stops == ["stop"]
    wd.beat(1.1)
    link.frame = SensorFrame({}, 1.1, 1)
    wd.check(1.11)
    assert not wd.holding


def test_watchdog_holds_for_good_after_a_signal_or_an_exception():
    link = ClockLink()
    wd = Watchdog(link, period=0.03)
    link.frame = SensorFrame({}, 0.0, 0)
    wd.signalled = signal.SIGTERM
    wd.check(0.01)
    assert wd.reasons == {"signal"} and link.stops == ["stop"]
    wd.hold("exception", 0.02)  # a stop of its own even while already held
    assert link.stops == ["stop", "stop"]
    wd.check(0.03)
    assert wd.reasons == {"signal", "exception"}


# --- the loop, in real time against fakes ----------------------------------------------------


def test_every_cycle_is_logged_and_commanded(tmp_path):
    loop, link, rec, calls = make_loop(tmp_path)
    summary = loop.run(duration=0.4, install_signals=False)
    got = log.read(tmp_path / "log")
    n = summary.cycles
    assert n >= 5 and len(got) == n and summary.reason == "duration"
    np.testing.assert_array_equal(got.records["cycle"], np.arange(n))
    np.testing.assert_array_equal(got.records["z"][:, 0], np.arange(1, n + 1))  # one step a cycle
    assert len(link.drives) == int((~got.records["stopped"]).sum())
    # each command carries the newest camera frame's time, for the driver's camera check
    pairs = zip(link.drives, link.camera_ts, strict=True)
    assert all(c is not None and c <= t for (t, _, _), c in pairs)
    np.testing.assert_allclose(
        got.records["command"][~got.records["stopped"]], [[0.1, 0.2]] * len(link.drives)
    )
    want = {
        "cycle", "t", "period_ms", "compute_ms", "sensor_age_ms", "frame_age_ms", "sensor_seq",
        "frame_seq", "sensors/bumps_wheel_drops", "sensors/current", "sensors/oi_mode", "command",
        "stopped", "wheel_drop", "cliff", "passive_drop", "safety_hold", "delta", "z", "policy",
        "action", "mu", "x/trace", "x/pixels", "signals",
    }  # fmt: skip
    assert set(got.records) == want
    assert got.records["sensors/current"].dtype == np.int32
    np.testing.assert_array_equal(got.records["signals"][:, 0], -300.0)
    assert np.all(np.diff(got.records["t"]) > 0)
    assert np.isnan(got.records["period_ms"][0]) and np.all(got.records["period_ms"][1:] > 0)
    assert np.all(got.records["sensor_age_ms"] >= 0)
    # the shutdown: the wheels stopped, then the log flushed, a checkpoint, the link closed. On a
    # slow machine the watchdog may repeat its stop (every 100 ms) while the log flushes: the
    # repeats may fall anywhere after the first stop, which must come before everything else
    flush = calls.index("flush")
    assert calls[flush - 1] == "stop"
    after = [c for c in calls[flush:] if c != "stop"]
    assert after == ["flush", "checkpoint", "close", "log closed"]
    assert rec.saved[0] == n - 1
    assert int(next(iter(rec.saved[1].values()))) == n  # the state after the last cycle
    metrics = loop.metrics()
    assert metrics["cycles"] == n and set(metrics["cycle_period_ms"]) == {"p50", "p99", "max"}


def test_a_late_cycle_logs_its_frames_ages_at_the_steps_read_never_negative(tmp_path):
    """An update applied between two cycles (here 50 ms, before the first) makes the step read
    its frames well after the cycle began; the frames that arrived meanwhile are logged with
    their age at that read, ≥ 0 (counted from the cycle's start they were about −45 ms)."""
    loop, _link, _rec, _calls = make_loop(tmp_path)

    def slow(state):
        time.sleep(0.05)
        return state

    loop.post(slow)
    loop.run(duration=0.3, install_signals=False)
    records = log.read(tmp_path / "log").records
    assert np.all(records["sensor_age_ms"] >= 0) and np.all(records["frame_age_ms"] >= 0)
    assert records["sensor_age_ms"][0] < 30  # the link streams every 5 ms


def test_a_stall_stops_the_wheels_until_frames_return(tmp_path):
    loop, link, _rec, _calls = make_loop(tmp_path)

    def stall():
        time.sleep(0.3)
        link.stalled.set()
        link.stall_start = time.monotonic()
        time.sleep(0.3)
        link.stalled.clear()

    threading.Thread(target=stall, daemon=True).start()
    summary = loop.run(duration=1.2, install_signals=False)
    # (a loaded machine may starve the fake's streaming thread into more stale stops)
    assert summary.stale_stops >= 1
    assert any(r == "stale" and t >= link.stall_start for t, r in summary.stops)
    stops = [t for t in link.stop_times if t >= link.stall_start]
    assert stops, "the wheels were not stopped during the stall"
    got = log.read(tmp_path / "log")
    stopped = got.records["stopped"]
    # held during the stall, driving again after it (not necessarily on the last cycle: a loaded
    # machine may starve the fake's stream into another stale stop at the end)
    assert stopped.any() and not stopped[np.flatnonzero(stopped)[0] :].all()
    assert (got.records["sensor_age_ms"][stopped] > 0).all()
    # no Drive Direct but stops while held: none from the stall's stop to the last cycle held
    first_stop = stops[0]
    t = got.records["t"]
    held = np.flatnonzero(stopped & (t >= first_stop - 0.03))
    run_end = held[0] + np.argmax(~stopped[held[0] :])  # the first cycle driving again
    assert not [d for d, *_ in link.drives if first_stop < d < t[run_end - 1]]


def test_repeated_overruns_stop_the_wheels(tmp_path):
    def slow(state, obs, cycle):
        out = _STEP(state, obs, cycle)
        if 3 <= int(cycle) < 8:
            time.sleep(0.03)  # 1.5 periods of 20 ms
        return out

    loop, _link, _rec, _calls = make_loop(tmp_path, step=slow, overrun_limit=3)
    # 1 s: on a loaded machine a 0.5 s run logged 12 cycles, all six after the stop still
    # overrunning, and ended before the cycles came back on time
    summary = loop.run(duration=1.0, install_signals=False)
    assert summary.overruns >= 3
    assert "overrun" in [r for _, r in summary.stops]
    stopped = log.read(tmp_path / "log").records["stopped"]
    # the wheels stop, then drive again once the cycles are on time (a loaded machine may
    # overrun again later, and stop them again)
    assert stopped.any() and not stopped[int(np.argmax(stopped)) :].all()


def test_an_exception_stops_the_wheels_then_flushes_checkpoints_and_closes(tmp_path):
    def failing(state, obs, cycle):
        if int(cycle) == 5:
            raise RuntimeError("the agent broke")
        return _STEP(state, obs, cycle)

    loop, _link, _rec, calls = make_loop(tmp_path, step=failing)
    with pytest.raises(RuntimeError, match="the agent broke"):
        loop.run(duration=5.0, install_signals=False)
    assert loop.summary.reason == "exception" and "the agent broke" in loop.summary.error
    first = calls.index("stop")
    assert calls[first:].count("flush") == 1
    assert calls.index("flush", first) < calls.index("checkpoint") < calls.index("close")
    assert len(log.read(tmp_path / "log")) == 5  # cycles 0 to 4, each logged


def test_a_drop_to_passive_is_reported_and_logged(tmp_path, capsys):
    loop, link, _rec, _calls = make_loop(tmp_path)

    def drop():
        while loop.cycle < 3:  # the loop has seen Safe (by order: its start-up may take a while)
            time.sleep(0.005)
        link.values = {7: 0b0100, 23: -300, 35: 1}  # a wheel dropped: Safe fell to Passive

    threading.Thread(target=drop, daemon=True).start()
    loop.err = sys.stderr
    summary = loop.run(duration=0.4, install_signals=False)
    assert summary.passive_drops == 1
    assert "dropped from safe to passive (wheel_drop)" in capsys.readouterr().err
    records = log.read(tmp_path / "log").records
    assert records["passive_drop"].sum() == 1
    assert records["wheel_drop"][np.flatnonzero(records["passive_drop"])[0]]


def test_a_trainer_runs_beside_the_loop_and_posts_updates(tmp_path):
    seen = []

    def trainer(q):
        while (item := q.get()) is not None:
            seen.append(item[0])
            if item[0] == 3:
                loop.post(lambda state: state + 1000)

    loop, _link, _rec, _calls = make_loop(tmp_path, trainer=trainer)
    summary = loop.run(duration=0.5, install_signals=False)
    assert seen == list(range(summary.cycles))
    z = log.read(tmp_path / "log").records["z"][:, 0]
    assert z[-1] >= 1000 + summary.cycles - 1 >= z[0] + 1000  # the update reached the state


_SIGTERM_CHILD = textwrap.dedent(
    """
    import json, pathlib, sys
    sys.path.insert(0, {root!r})
    from tests.robot import test_loop as t
    out = pathlib.Path(sys.argv[1])
    loop, link, rec, calls = t.make_loop(out)
    loop.step(loop.state, loop.observation()[0], t.np.int32(0))
    import threading, time
    def ready():
        while loop.cycle < 5:
            time.sleep(0.005)
        (out / "running").write_text("yes")
    threading.Thread(target=ready, daemon=True).start()
    summary = loop.run(duration=60.0)
    (out / "result.json").write_text(json.dumps(
        {{"reason": summary.reason, "calls": calls, "cycles": summary.cycles,
          "stops": [r for _, r in summary.stops]}}))
    """
)


def test_sigterm_stops_the_wheels_then_flushes_checkpoints_and_closes(tmp_path):
    child = subprocess.Popen(
        [sys.executable, "-c", _SIGTERM_CHILD.format(root=str(ROOT)), str(tmp_path)],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "running").exists():
            assert child.poll() is None, child.stderr.read()
            assert time.monotonic() < deadline, "the child never started its loop"
            time.sleep(0.02)
        os.kill(child.pid, signal.SIGTERM)
        assert child.wait(timeout=60) == 0, child.stderr.read()
    finally:
        if child.poll() is None:
            child.kill()
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["reason"] == "signal" and "signal" in result["stops"]
    calls = result["calls"]
    assert calls[: calls.index("flush")].count("stop") >= 1
    assert calls.index("flush") < calls.index("checkpoint") < calls.index("close")
    assert len(log.read(tmp_path / "log")) == result["cycles"] >= 5


def test_a_command_that_is_not_finite_stops_the_run_and_the_wheels(tmp_path):
    def broken(state, obs, cycle):
        state, command, info = _STEP(state, obs, cycle)
        return state, jnp.where(cycle >= 3, jnp.nan, command), info

    loop, link, _rec, calls = make_loop(tmp_path, step=broken)
    with pytest.raises(ValueError, match=r"cycle 3: the agent's command \[nan, nan\] m/s"):
        loop.run(duration=5.0, install_signals=False)
    assert len(link.drives) == 3 and calls.index("stop") < calls.index("close")


def test_the_observation_has_the_simulated_worlds_keys_dtypes_and_shapes(tmp_path):
    pytest.importorskip("brax")
    from curio import envs
    from curio.robot import oi

    model = oi.MODELS["create2"]
    link = FakeLink()
    link.values = {i: 0 for i in model.stream_ids} | {35: 2, 23: -250, 22: 15000}
    camera = FakeCamera()
    camera.image = np.zeros((120, 160, 3), np.uint8)
    loop = Loop(
        step=_STEP,
        state=jnp.int32(0),
        link=link,
        camera=camera,
        writer=None,
        config=RobotConfig(),
        model=model,
    )
    loop.wait_ready(5.0)
    obs, _, _ = loop.observation()
    link.close()
    world = jax.eval_shape(envs.Pen().reset, jax.random.PRNGKey(0)).obs
    assert set(obs) == set(world)
    for key, value in obs.items():
        assert (np.asarray(value).dtype, np.shape(value)) == (world[key].dtype, world[key].shape), (
            key
        )


def test_seed_as_agent_step_compiles_once_across_cycles():
    from curio.agents.surprise import AgentConfig, SurpriseAgent
    from curio.robot import oi
    from tests.helpers import count_compiles

    model = oi.MODELS["create2"]
    values = {i: 0 for i in model.stream_ids} | {35: 2, 23: -250, 22: 15000}
    obs = oi.observation(values, model) | {"image": np.zeros((120, 160, 3), np.uint8)}
    agent = SurpriseAgent(AgentConfig())
    key = jax.random.PRNGKey(0)
    state = agent.init(key, obs)
    step = make_step(
        agent.act, key, prepare=lambda s, c: s._replace(curious_mode=c >= 2)
    )  # the curious switch is traced, not a new compile
    jax.block_until_ready(step(state, obs, np.int32(0)))  # the loop's warm-up
    with count_compiles() as count:
        for cycle in range(4):
            values[7] = cycle % 2  # a bump now and then
            obs = oi.observation(values, model) | {"image": obs["image"]}
            state, _command, info = step(state, obs, np.int32(cycle))
        jax.block_until_ready(state)
    assert count[0] == 0
    assert int(info.policy) >= 0  # cycle 3 ran the curious behaviour


def test_make_step_hands_the_view_to_the_jitted_step_and_the_whole_state_to_advance():
    seen = []

    def agent_step(state, obs, key):
        seen.append(sorted(state))  # traced once: the keys the jitted step was handed
        return {"n": state["n"] + obs}, obs, {}

    step = make_step(
        agent_step,
        jax.random.PRNGKey(0),
        advance=lambda state, change: {**state, **change},
        view=lambda state: {"n": state["n"]},
    )
    state = {"n": np.float32(1.0), "big": np.zeros(3, np.float32)}
    state, command, _ = step(state, np.float32(2.0), np.int32(0))
    assert seen == [["n"]] and sorted(state) == ["big", "n"]
    assert float(state["n"]) == 3.0 and float(command) == 2.0
    with pytest.raises(ValueError, match="view needs advance"):
        make_step(agent_step, jax.random.PRNGKey(0), view=lambda s: s)


def test_checkpoints_are_written_beside_the_loop_and_at_the_end(tmp_path):
    from curio.agents.checkpoint import Checkpointer

    calls = []
    loop, _link, _rec, _calls = make_loop(tmp_path, calls=calls, checkpoint_every_s=0.1)
    saved = []
    with Checkpointer(tmp_path / "ckpt", max_to_keep=None) as ckpt:

        class Noting:
            def save(self, step, tree):
                saved.append((step, threading.current_thread().name))
                ckpt.save(step, tree)
                if len(saved) == 3:  # three beside the loop, however slow the machine: then stop
                    loop.request_stop()

        loop.checkpointer = Noting()
        summary = loop.run(duration=30.0, install_signals=False)
        steps = [s for s, _ in saved]
        assert len(steps) >= 3 and steps == sorted(set(steps))  # increasing, none twice
        assert {name for _, name in saved[:-1]} == {"curio-checkpoint"}  # beside the loop
        # the last cycle's state is saved: at the end, or beside the loop where that save came
        # after the stop was asked for and before the loop ended (a loaded machine: the third
        # save or a fourth), and then the end's save of that same step is not written twice
        assert saved[-1][0] == summary.cycles - 1
        assert saved[-1][1] in ("MainThread", "curio-checkpoint")
        like = {"0000": jnp.int32(0)}
        assert int(ckpt.restore(ckpt.latest_step(), like)["0000"]) == summary.cycles


def test_percentiles_in_constant_memory_match_the_sorted_list():
    rng = np.random.default_rng(0)
    for data in (rng.gamma(30.0, 1.0, 20_000), rng.exponential(2.0, 500), np.array([5.0])):
        p = Percentiles()
        for v in data:
            p.append(v)
        p.append(float("nan"))  # skipped, as the first cycle's period
        assert len(p) == len(data) and p.max == data.max()
        for q in (50, 99):
            want = np.percentile(data, q, method="lower")
            assert abs(p.percentile(q) - want) <= 0.005 * want, (q, p.percentile(q), want)
    assert Percentiles().summary() == {"p50": None, "p99": None, "max": None}
