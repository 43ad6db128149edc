"""The 30 ms loop that runs the jitted agent on a robot, and the watchdog that stops its wheels.

One cycle: take the newest sensor frame and the newest camera frame (never waiting for
either), build the observation the simulated worlds give (`oi.observation` plus `image`), call
the jitted `agent.act` once, send its Drive Direct unless the watchdog holds the wheels, and
hand the cycle's record to the log writer. Cycles start on absolute deadlines t₀ + k·period
(`time.monotonic`), so the period does not drift; a cycle that ends past the next deadline is
an overrun, and the schedule is re-anchored at that moment rather than bursting through the
missed cycles to catch up.

The watchdog is a thread of its own, polling every few ms. It sends Drive Direct (0, 0) at
once, from its own thread, and holds the wheels stopped while any of these lasts:

- the newest sensor frame is older than `watchdog_cycles` periods (90 ms): the link stalled or
  dropped; it latches until fresh frames come back (each such stop counts in `stale_stops`);
- `overrun_limit` overruns in a row, or the loop not starting a cycle for that many periods
  (a loop stuck in a call);
- the newest camera frame is older than `camera_stale_s` (1 s): the camera died or was
  unplugged, and the agent would go on driving on a frozen image; released when frames come
  back;
- an exception in the loop, SIGINT or SIGTERM, and the shutdown itself.

A cycle whose command the watchdog or the driver held was not carried out: the wheels were
stopped by the hold's Drive Direct (0, 0), not driven as the agent chose. `Loop(not_taken=fn)`
tells the agent so before its next step, `fn(state, executed)`, with `executed` the [left,
right] m/s the wheels did: (0, 0), or NaN while the serial port is down (nothing reaches the
Create then, the stop included, and it goes on with the last command it got). The agent learns
from the executed action (`curio.agents.surprise.SurpriseAgent.not_taken`), and its next step
reports what it learned from, so the log holds it for `curio replay`.

The shutdown after any of them runs in a fixed order: stop the wheels, flush the log, write a
checkpoint of the agent state, close the link (Passive; a Create 2 also gets Stop).

Network training, for an agent that has any, runs beside the loop, never inside a cycle:
`Loop(trainer=fn)` starts `fn(queue)` on its own thread and puts `(cycle, obs, command, info)`
on that queue each cycle without waiting (a full queue drops the item and counts it); the
trainer hands new parameters back with `loop.post(update)`, where `update(state) -> state` is
applied between two cycles (it must keep every shape and dtype, so the step does not
recompile). Seed A's surprise agent learns only inside its step and has no trainer.
"""

from __future__ import annotations

import collections
import dataclasses
import gc
import math
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["Loop", "LoopSummary", "Percentiles", "RobotConfig", "Schedule", "Watchdog", "make_step"]


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """The `[robot]` table of a robot config: the loop, the watchdog, the log, the checkpoints.

    Attributes:
      period: the cycle, s (30 ms, seed A's).
      watchdog_cycles: sensor data older than this many periods stops the wheels (3: 90 ms).
      overrun_limit: this many overruns in a row (or no cycle started for this many periods)
        stops the wheels.
      watchdog_poll: how often the watchdog looks, s.
      restop_interval: while the watchdog holds the wheels it sends the stop again this often,
        s, in case one was lost to a disconnect.
      curious_after_s: seconds of non-reactive behaviour before the curious behaviour takes over
        (seed A: about 10 minutes).
      log_chunk_records: records per log chunk; at most this many cycles are lost to a power cut
        (32 at 30 ms: under one second).
      checkpoint_every_s: a checkpoint of the agent state this often, written beside the loop;
        0 for only the one at the end.
      checkpoint_keep: how many checkpoints to keep.
      startup_timeout_s: how long to wait for the first sensor and camera frames.
      camera_stale_s: a camera frame older than this stops the wheels, s (a webcam gives a
        frame every 33 ms: the default is two of its frame periods, so one late frame holds
        nothing and a frozen or dead camera holds the wheels within about 70 ms).
      latch_s: the driver process stops the wheels when no command has come from the agent
        within this long, s (90 ms: three cycles), whatever the agent's process is doing.
      driver_rt_priority: the driver process's SCHED_FIFO priority, 1–99 (0: none): the safety
        process must run before the agent and anything else on a loaded CPU (20: above every
        normal process, below threaded interrupt handlers, which the kernel runs at 50).
      driver_nice: the driver's nice where SCHED_FIFO is 0 or not permitted (−20–0).
      learner_process: seed B's network updates run in a process of their own
        (`curio.robot.learner`), not on a thread of the agent's: in the agent's XLA runtime an
        update's programs hold the loop's step up (p99 19.9 ms against 7.4 ms; BENCHMARKS.md).
      learner_nice: that process's nice, 0–19 (19: it gets only what the loop leaves idle).
      image_height, image_width: the camera frames handed to the agent (seed A: 120 × 160).
      seed: the run's key: the agent's pixels and its behaviours' draws.
    """

    period: float = 0.03
    watchdog_cycles: int = 3
    overrun_limit: int = 3
    watchdog_poll: float = 0.002
    restop_interval: float = 0.1
    curious_after_s: float = 600.0
    log_chunk_records: int = 32
    checkpoint_every_s: float = 300.0
    checkpoint_keep: int = 2
    startup_timeout_s: float = 20.0
    camera_stale_s: float = 0.067
    latch_s: float = 0.09
    driver_rt_priority: int = 20
    driver_nice: int = -10
    learner_process: bool = True
    learner_nice: int = 19
    image_height: int = 120
    image_width: int = 160
    seed: int = 0


# the driver's safety holds, as the log codes them (`safety_hold`: 0 none, 1 + the index here)
SAFETY_HOLDS = ("cliff", "wheel_drop", "passive_drop")

# allowed ranges of the [robot] numbers (low, high), None for no bound. The ones that decide how
# long the wheels may go on after a fault are safety limits that no config can lift: every stop
# comes within STOP_LIMIT_S (the products watchdog_cycles·period and overrun_limit·period are
# checked too, by `check_stop_limits`), and the defaults within about 100 ms.
STOP_LIMIT_S = 0.5  # the longest any fault may drive on before its stop is sent: far under 1 s
TRAINER_END_S = 60.0  # at the end, how long the loop waits for a trainer thread inside an update
ROBOT_RANGES: dict[str, tuple] = {
    "period": (0.005, 0.1),
    "watchdog_cycles": (1, 10),
    "overrun_limit": (1, 10),
    "watchdog_poll": (0.0005, 0.01),
    "restop_interval": (0.01, 0.25),
    "latch_s": (0.02, STOP_LIMIT_S),
    "curious_after_s": (0.0, None),
    "log_chunk_records": (1, 100_000),
    "checkpoint_every_s": (0.0, None),
    "checkpoint_keep": (1, 1000),
    "startup_timeout_s": (0.1, 600.0),
    "camera_stale_s": (0.02, STOP_LIMIT_S),
    "driver_rt_priority": (0, 99),
    "driver_nice": (-20, 0),
    "learner_nice": (0, 19),
    "image_height": (1, 4096),
    "image_width": (1, 4096),
    "seed": (0, 2**31 - 1),
}


def check_stop_limits(config: RobotConfig, path="<config>") -> None:
    """Refuse a [robot] table under which a fault could drive on for more than STOP_LIMIT_S.

    Raises:
      ValueError: naming the file, the keys and the limit.
    """
    for key in ("watchdog_cycles", "overrun_limit"):
        value = getattr(config, key)
        if value * config.period > STOP_LIMIT_S + 1e-9:
            raise ValueError(
                f"{path}: robot.{key} = {value} at robot.period = {config.period} lets the "
                f"wheels drive on for {value * config.period:.3f} s after a fault; "
                f"robot.{key} · robot.period must be at most {STOP_LIMIT_S} s (a safety limit)"
            )
    if config.watchdog_poll >= config.period:
        raise ValueError(
            f"{path}: robot.watchdog_poll = {config.watchdog_poll} must be shorter than "
            f"robot.period = {config.period}"
        )


class Schedule:
    """Absolute cycle deadlines t₀ + k·period, re-anchored at `now` after an overrun.

    Deadlines are computed from the anchor, not summed, so a long run does not drift by the
    rounding of many additions.

    Example:
      >>> s = Schedule(t0=10.0, period=0.5)
      >>> s.advance(now=10.25)  # cycle 0 ended in time: cycle 1 starts at t₀ + period
      (10.5, False)
      >>> s.advance(now=11.25)  # cycle 1 ended after cycle 2's deadline (11.0): start now
      (11.25, True)
      >>> s.advance(now=11.5)
      (11.75, False)

    Args:
      t0: the first cycle's start, s.
      period: s.
    """

    def __init__(self, t0: float, period: float):
        if not period > 0:
            raise ValueError(f"period must be positive, got {period!r}")
        self.period = period
        self.anchor = t0
        self.k = 0  # cycles since the anchor
        self.overruns = 0
        self.streak = 0  # overruns in a row

    @property
    def deadline(self) -> float:
        """The current cycle's start."""
        return self.anchor + self.k * self.period

    def advance(self, now: float) -> tuple[float, bool]:
        """Move to the next cycle, the current one having ended at `now`.

        Returns:
          (the next cycle's start, whether the current cycle overran it). After an overrun the
          next cycle starts at `now` and the ones after it at `now` + k·period.
        """
        self.k += 1
        deadline = self.anchor + self.k * self.period
        if now > deadline:
            self.anchor, self.k = now, 0
            self.overruns += 1
            self.streak += 1
            return now, True
        self.streak = 0
        return deadline, False


# s between the watchdog's looks at the camera: its limit is a second, and a look may copy a frame
_CAMERA_LOOK = 0.01


class Watchdog:
    """Stops the wheels from its own thread when sensor data goes stale or the loop stalls.

    `check(now)` is one look (tests call it with a fake clock); `start()` runs it every
    `poll` s on a thread. Holds have reasons; the wheels stay stopped while any is held.
    `"stale"`, `"camera"` and `"loop"` are released by the watchdog itself when fresh sensor
    frames, fresh camera frames and the loop's beats come back; `"overrun"` by the loop's next
    cycle on time; the others
    (`"exception"`, `"signal"`, `"shutdown"`) never.

    Args:
      link: has `latest() -> SensorFrame | None`, `stop_wheels()` and `drive(left, right)`.
      period: the loop's period, s.
      stale_cycles: sensor frames older than this many periods are stale.
      overrun_limit: no cycle started for this many periods is a stalled loop.
      poll: s between looks, for `start()`.
      restop_interval: s between repeated stops while held.
      clock: `time.monotonic` or a fake.
      camera: optional, has `latest() -> Frame | None`; its frames are watched too.
      camera_stale_s: camera frames older than this, s, are stale.
    """

    def __init__(
        self,
        link,
        *,
        period: float,
        camera=None,
        camera_stale_s: float = 1.0,
        stale_cycles: int = 3,
        overrun_limit: int = 3,
        poll: float = 0.002,
        restop_interval: float = 0.1,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.link = link
        self.camera = camera
        self.camera_limit = camera_stale_s
        self._camera_looked = -np.inf
        self.limit = stale_cycles * period
        self.loop_limit = overrun_limit * period
        self.poll = poll
        self.restop_interval = restop_interval
        self.clock = clock
        self.lock = threading.Lock()
        self.reasons: set[str] = set()
        self.stale_stops = 0
        self.stops: list[tuple[float, str]] = []  # (time, reason) of every hold that stopped
        self.signalled: int | None = None  # the signal received, set from a handler
        self.signal_t: float | None = None  # when it was received
        self._beat: float | None = None
        self._last_stop = -np.inf
        self._stop_thread = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def holding(self) -> bool:
        return bool(self.reasons)

    def hold(self, reason: str, now: float | None = None) -> None:
        """Stop the wheels now (if not already held) and hold them for `reason`."""
        now = self.clock() if now is None else now
        with self.lock:
            was = bool(self.reasons)
            if reason in self.reasons:
                return
            self.reasons.add(reason)
            if reason == "stale":
                self.stale_stops += 1
            self.stops.append((now, reason))
            if not was or reason in ("exception", "signal", "shutdown"):
                self._stop_wheels(now)

    def release(self, reason: str) -> None:
        with self.lock:
            self.reasons.discard(reason)

    def beat(self, now: float) -> None:
        """The loop calls this as each cycle starts."""
        self._beat = now

    def drive(self, left: float, right: float, *, camera_t: float | None = None) -> bool:
        """Send the loop's command unless the wheels are held; whether it was sent.

        `camera_t`, the newest camera frame's time, goes with it: the driver checks it too."""
        with self.lock:
            if self.reasons:
                return False
            # a link that knows its command will not reach the wheels says so (False): the
            # driver's holds, a port that is down
            return self.link.drive(left, right, camera_t=camera_t) is not False

    def check(self, now: float | None = None) -> None:
        """One look at the sensor and camera data's age, the loop's heartbeat and the signal
        flag."""
        now = self.clock() if now is None else now
        if self.signalled is not None:
            self.hold("signal", now)
        frame = self.link.latest()
        self._hold_while("stale", frame is None or now - frame.t > self.limit, now)
        if self.camera is not None and now - self._camera_looked >= _CAMERA_LOOK:
            self._camera_looked = now
            image = self.camera.latest()
            self._hold_while("camera", image is None or now - image.t > self.camera_limit, now)
        beat = self._beat
        if "shutdown" not in self.reasons:  # after it, the loop has ended: no heartbeat to watch
            self._hold_while("loop", beat is not None and now - beat > self.loop_limit, now)
        with self.lock:
            if self.reasons and now - self._last_stop >= self.restop_interval:
                self._stop_wheels(now)

    def _hold_while(self, reason: str, held: bool, now: float) -> None:
        """Hold for `reason` while `held` is true; release it once it is not."""
        if held:
            self.hold(reason, now)
        elif reason in self.reasons:
            self.release(reason)

    def _stop_wheels(self, now: float) -> None:
        self._last_stop = now
        self.link.stop_wheels()

    def start(self) -> Watchdog:
        def run():
            while not self._stop_thread.wait(self.poll):
                try:
                    self.check()
                except Exception as err:  # a watchdog must outlive what it watches
                    print(f"curio robot: watchdog error: {err!r}", file=sys.stderr)
                    try:
                        self.link.stop_wheels()
                    except Exception:
                        pass

        self._thread = threading.Thread(target=run, name="curio-watchdog", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop_thread.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


def make_step(
    agent_step: Callable,
    key,
    *,
    prepare: Callable | None = None,
    advance: Callable | None = None,
    view: Callable | None = None,
    jit: Callable | None = None,
) -> Callable:
    """The loop's step: `(state, obs, cycle) -> (state, command, info)`, jitted.

    Args:
      agent_step: `(state, obs, key) -> (state, command [left, right] m/s, info)`; with
        `advance`, `(state, obs, key) -> (change, command, info)`.
      key: the run's PRNG key; cycle k's key is `jax.random.fold_in(key, k)`.
      prepare: optional `(state, cycle) -> state` applied first, inside the same jitted call
        (e.g. switching the surprise agent to its curious behaviour after some cycles).
      advance: optional `(state, change) -> state`, called on the result outside the jitted
        call: an agent whose step only reads most of its state (seed B's networks,
        `curio.agents.rooms.RoomsAgent.cycle`) returns only what changed, since a jitted
        call copies every array it returns.
      view: optional `(state) -> state`, with `advance` only: the part of the state the step
        reads (`RoomsAgent.acting`), taken outside the jitted call and handed to it in the
        state's place, since a jitted call pays for every array it is handed as well;
        `advance` gets the whole state.
      jit: what jits the step (default `jax.jit`); `curio robot` passes one that keeps the
        program whole (`curio.programs.Kept`), so that a second start neither traces nor
        lowers it.

    Returns:
      The jitted function (with `advance`, a function around it).
    """
    import jax

    if prepare is not None and advance is not None:
        raise ValueError("make_step takes prepare or advance, not both: advance drops prepare's")
    if view is not None and advance is None:
        raise ValueError("make_step's view needs advance: without it the step returns the state")

    def step(state, obs, cycle):
        if prepare is not None:
            state = prepare(state, cycle)
        return agent_step(state, obs, jax.random.fold_in(key, cycle))

    jitted = (jax.jit if jit is None else jit)(step)
    if advance is None:
        return jitted

    def advanced(state, obs, cycle):
        change, command, info = jitted(state if view is None else view(state), obs, cycle)
        return advance(state, change), command, info

    advanced.jitted = jitted  # the jitted call inside
    return advanced


class Percentiles:
    """p50, p99 and max of a stream of non-negative numbers, in constant memory.

    A robot runs for days: a list of every cycle's period would grow by 66 numbers a second
    (about 8 MB an hour). This keeps counts in log-spaced bins instead, each 1 % wide
    (edges 10^(k/240)), from 1e-3 to 1e6, and the exact minimum and maximum: a percentile is the
    geometric middle of the bin it falls in, within 0.5 % of the value the sorted list gives
    (`np.percentile(..., method="lower")`), and the maximum is exact.

    Example:
      >>> p = Percentiles()
      >>> for v in (30.0, 31.0, 29.5, 120.0):
      ...     p.append(v)
      >>> p.count, p.max
      (4, 120.0)
    """

    PER_DECADE = 240
    LOW, HIGH = 1e-3, 1e6

    def __init__(self):
        self._bins = round(math.log10(self.HIGH / self.LOW) * self.PER_DECADE) + 1
        self._counts = np.zeros(self._bins, np.int64)
        self.count = 0
        self.min = np.inf
        self.max = -np.inf

    def __len__(self) -> int:
        return self.count

    def append(self, value: float) -> None:
        """Count one value (NaN is skipped)."""
        if value != value:
            return
        value = float(value)
        k = math.log10(max(value, self.LOW) / self.LOW) * self.PER_DECADE
        self._counts[min(int(k), self._bins - 1)] += 1
        self.count += 1
        self.min = min(self.min, value)
        self.max = max(self.max, value)

    def percentile(self, q: float) -> float | None:
        """The q-th percentile (0–100), None before the first value."""
        if not self.count:
            return None
        rank = int(np.floor(q / 100.0 * (self.count - 1)))  # 0-based, as method="lower"
        k = int(np.searchsorted(np.cumsum(self._counts), rank, side="right"))
        middle = self.LOW * 10 ** ((k + 0.5) / self.PER_DECADE)
        return float(min(max(middle, self.min), self.max))

    def summary(self) -> dict[str, float | None]:
        """{"p50", "p99", "max"}, as `metrics.json` has them."""
        return {
            "p50": self.percentile(50),
            "p99": self.percentile(99),
            "max": None if not self.count else float(self.max),
        }


@dataclasses.dataclass
class LoopSummary:
    """What a run of the loop did.

    Attributes:
      cycles: cycles run (each logged).
      period_ms, compute_ms: every cycle's period (start to start; the first cycle has none)
        and its agent step's time (the jitted call and reading its result back), as
        `Percentiles` (constant memory however long the run).
      overruns: cycles that ended after the next deadline.
      stale_stops: times stale sensor data stopped the wheels.
      stops: (time, reason) of every watchdog hold.
      passive_drops: cycles where the OI was seen falling from Safe or Full to Passive.
      trainer_dropped: items the trainer's full queue did not take.
      reason: why the loop ended: "duration", "signal", "stop" or "exception".
      error: the exception's text, when it ended by one.
    """

    cycles: int = 0
    period_ms: Percentiles = dataclasses.field(default_factory=Percentiles)
    compute_ms: Percentiles = dataclasses.field(default_factory=Percentiles)
    overruns: int = 0
    stale_stops: int = 0
    stops: list[tuple[float, str]] = dataclasses.field(default_factory=list)
    passive_drops: int = 0
    trainer_dropped: int = 0
    reason: str = ""
    error: str | None = None


def _mm_s(v: float) -> int:
    from curio.robot.oi import mps_to_mm_s

    return mps_to_mm_s(v)


def _percentiles(values) -> dict[str, float | None]:
    if not len(values):
        return {"p50": None, "p99": None, "max": None}
    a = np.asarray(values, np.float64)
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


class Loop:
    """Runs the jitted agent step on a robot every period, with a watchdog and a log.

    Args:
      step: `(state, obs, cycle) -> (state, command, info)`, jitted (`make_step`); `command`
        is [left, right] m/s; `info` a NamedTuple of arrays (dicts of arrays become
        `name/key` log fields).
      state: the agent state before the first cycle.
      link: `latest()`, `drive(left, right)`, `stop_wheels()`, `stats()`, `close()`
        (`curio.robot.link.Link`).
      camera: `latest() -> Frame | None` (`curio.robot.camera.Camera` or the fake's).
      writer: `append(record)`, `flush()`, `close()` (`curio.log.Writer`).
      config: RobotConfig.
      model: the `oi.Model` (for the observation and the packet names).
      stream_ids: the packet ids the link streams (default the model's).
      checkpointer: optional `save(step, tree)` and `close()`
        (`curio.agents.checkpoint.Checkpointer`); the state is saved as a dict of its
        non-empty leaves by position.
      trainer: optional `fn(queue)` run on its own thread (see the module docstring).
      not_taken: optional `(state, executed) -> state`, applied after a cycle whose command
        the watchdog or the driver held, with `executed` the [left, right] m/s the wheels did
        instead (float32 [2]: (0, 0), or NaN while the port is down), so the next step learns
        from the executed action (it must keep every shape and dtype, and is best jitted: `warm`
        compiles it; `SurpriseAgent.not_taken`).
      observe: `(values, model) -> dict` of sensor observations, default `oi.observation`.
      safety: `(values) -> dict(wheel_drop, cliff, oi_mode)`, default `oi.safety`.
      packet_name: `(id, model) -> str`, default `oi.packet(id, model).name`.
      clock, sleep: `time.monotonic` and `time.sleep`, or fakes.
      err: where reports go (stderr).
    """

    def __init__(
        self,
        *,
        step: Callable,
        state: Any,
        link,
        camera,
        writer,
        config: RobotConfig,
        model,
        stream_ids=None,
        checkpointer=None,
        trainer: Callable | None = None,
        trainer_queue: int = 64,
        not_taken: Callable | None = None,
        observe: Callable | None = None,
        safety: Callable | None = None,
        packet_name: Callable | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        err=None,
    ):
        if observe is None or safety is None or packet_name is None:
            from curio.robot import oi

            observe = observe or oi.observation
            safety = safety or oi.safety
            packet_name = packet_name or (lambda i, m: oi.packet(i, m).name)
        self.step, self.state = step, state
        self.link, self.camera, self.writer = link, camera, writer
        self.config, self.model = config, model
        self.stream_ids = tuple(stream_ids if stream_ids is not None else model.stream_ids)
        self.sensor_fields = [(i, f"sensors/{packet_name(i, model)}") for i in self.stream_ids]
        self.checkpointer = checkpointer
        self.observe, self.safety = observe, safety
        self.clock, self.sleep = clock, sleep
        self.err = err if err is not None else sys.stderr
        self.not_taken = not_taken
        self.watchdog = Watchdog(
            link,
            period=config.period,
            camera=camera,
            camera_stale_s=config.camera_stale_s,
            stale_cycles=config.watchdog_cycles,
            overrun_limit=config.overrun_limit,
            poll=config.watchdog_poll,
            restop_interval=config.restop_interval,
            clock=clock,
        )
        self.summary = LoopSummary()
        self.cycle = 0
        self.last_info: Any = None
        self.recent_period: collections.deque = collections.deque(maxlen=256)
        self.recent_compute: collections.deque = collections.deque(maxlen=256)
        self._stop = threading.Event()
        self._posted: queue.SimpleQueue = queue.SimpleQueue()
        self._trainer = trainer
        self._trainer_queue: queue.Queue | None = queue.Queue(trainer_queue) if trainer else None
        self._trainer_thread: threading.Thread | None = None
        self._ckpt_thread: threading.Thread | None = None
        self._ckpt_last = -1
        self._mode: str | None = None
        self._warm = False
        self._safety: str | None = None
        self.safety_holds: list[dict] = []  # {cause, cycle, t} of each safety hold the driver began

    # --- what other threads may call -----------------------------------------------------

    def request_stop(self) -> None:
        """End the loop after the current cycle (thread-safe)."""
        self._stop.set()

    def post(self, update: Callable[[Any], Any]) -> None:
        """Apply `update(state) -> state` between two cycles (from a trainer's thread)."""
        self._posted.put(update)

    def snapshot(self) -> dict[str, Any]:
        """Numbers for the live view (thread-safe enough: copies of small deques)."""
        info = self.last_info
        stats = self.link.stats()
        return {
            "cycle": self.cycle,
            "period_ms": _percentiles(list(self.recent_period)),
            "compute_ms": _percentiles(list(self.recent_compute)),
            "z": None if info is None else np.asarray(getattr(info, "z", [])).tolist(),
            "policy": None if not hasattr(info, "policy") else int(info.policy),  # seed A's
            "stale_stops": self.watchdog.stale_stops,
            "overruns": self.summary.overruns,
            "parse_errors": stats.parse_errors,
            "reconnects": stats.reconnects,
            "holding": sorted(
                set(self.watchdog.reasons)
                | {f"driver:{h}" for h in getattr(self.link, "holding", ()) if h != "latch"}
            ),
            "safety_hold": getattr(self.link, "safety_hold", None),
        }

    # --- the cycle ----------------------------------------------------------------------

    def observation(self) -> tuple[dict[str, np.ndarray], Any, Any]:
        """The observation from the newest sensor and camera frames, and those frames."""
        # `take` (curio.robot.link.Link) sums distance and angle over the frames since the
        # previous cycle, as a simulated world's step reports them; `latest` is the newest frame
        take = getattr(self.link, "take", None)
        sensors = take() if take is not None else self.link.latest()
        frame = self.camera.latest()
        if sensors is None or frame is None:
            raise RuntimeError("no sensor frame or no camera frame yet: wait for them first")
        obs = dict(self.observe(sensors.values, self.model))
        obs["image"] = frame.image
        return obs, sensors, frame

    def executed_when_held(self) -> np.ndarray:
        """What the wheels did on a cycle whose command was held: the hold's stop (0, 0), or
        NaN where the port is down (the link is not connected, or the driver holds for `port`):
        then not even the stop reached the Create."""
        down = "port" in getattr(self.link, "holding", ())
        if not down and hasattr(self.link, "stats"):
            down = not self.link.stats().connected
        return np.full(2, np.nan if down else 0.0, np.float32)

    def wait_ready(self, timeout: float) -> None:
        """Wait (start-up only) until the link and the camera have each given a frame."""
        deadline = time.monotonic() + timeout
        while self.link.latest() is None or self.camera.latest() is None:
            if time.monotonic() > deadline:
                missing = [
                    name
                    for name, src in (("sensor", self.link), ("camera", self.camera))
                    if src.latest() is None
                ]
                raise RuntimeError(
                    f"no {' and no '.join(missing)} frame within {timeout} s of starting"
                )
            time.sleep(0.005)

    def warm(self) -> None:
        """Compile the step and run it once on a real observation; its result is dropped."""
        import jax

        obs, _, _ = self.observation()
        jax.block_until_ready(self.step(self.state, obs, np.int32(0)))
        if self.not_taken is not None:  # a jitted one compiles now, not in the first hold
            jax.block_until_ready(self.not_taken(self.state, np.zeros(2, np.float32)))
        self._warm = True

    def run(self, duration: float | None = None, *, install_signals: bool = True) -> LoopSummary:
        """Run cycles until `duration` s have passed, `request_stop()`, a signal or an error.

        Then, whatever ended it: the wheels are stopped, the log flushed, a checkpoint
        written and the link closed, in that order. An exception is re-raised after that.

        Args:
          duration: s of cycles; None runs until stopped.
          install_signals: handle SIGINT and SIGTERM (only from the main thread).

        Returns:
          LoopSummary.
        """
        import jax

        if not self._warm:
            self.warm()
        # the heap the imports and the compile built (some 200,000 objects with JAX) is frozen:
        # a full collection of it takes ~0.1 s with the GIL held, and stops the watchdog thread
        # with the loop; after this the collector looks only at what the cycles make
        gc.collect()
        gc.freeze()
        summary = self.summary
        previous = {}
        if install_signals and threading.current_thread() is threading.main_thread():

            def on_signal(signum, frame):
                # only flags here: the watchdog thread stops the wheels within a poll, and
                # this handler can never wait on a lock the interrupted code holds
                self.watchdog.signal_t = self.clock()
                self.watchdog.signalled = signum
                self._stop.set()

            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, on_signal)
        if self._trainer is not None:
            self._trainer_thread = threading.Thread(
                target=self._trainer, args=(self._trainer_queue,), name="curio-trainer", daemon=True
            )
            self._trainer_thread.start()
        error: BaseException | None = None
        try:
            self.watchdog.start()
            t0 = self.clock()
            end = None if duration is None else t0 + duration
            schedule = Schedule(t0, self.config.period)
            start, last_start = t0, None
            next_ckpt = t0 + self.config.checkpoint_every_s
            while True:
                if self._stop.is_set():
                    summary.reason = "signal" if self.watchdog.signalled else "stop"
                    break
                if end is not None and start >= end:
                    summary.reason = "duration"
                    break
                self.watchdog.beat(start)
                while True:
                    try:
                        self.state = self._posted.get_nowait()(self.state)
                    except queue.Empty:
                        break
                period_ms = np.nan if last_start is None else (start - last_start) * 1e3
                self._cycle(start, period_ms, jax)
                if self.config.checkpoint_every_s and start >= next_ckpt:
                    self._checkpoint_async(self.cycle - 1)
                    next_ckpt = start + self.config.checkpoint_every_s
                now = self.clock()
                deadline, overran = schedule.advance(now)
                summary.overruns = schedule.overruns
                if overran and schedule.streak >= self.config.overrun_limit:
                    self.watchdog.hold("overrun", now)
                elif not overran and "overrun" in self.watchdog.reasons:
                    self.watchdog.release("overrun")
                delay = deadline - self.clock()
                if delay > 0:
                    self.sleep(delay)
                last_start, start = start, self.clock()
        except BaseException as err:  # KeyboardInterrupt included: the wheels stop first
            error = err
            summary.reason = "exception"
            summary.error = f"{type(err).__name__}: {err}"
            self.watchdog.hold("exception")
        finally:
            self._shutdown()
            gc.unfreeze()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        summary.stale_stops = self.watchdog.stale_stops
        summary.stops = list(self.watchdog.stops)
        if error is not None:
            raise error
        return summary

    def _cycle(self, start: float, period_ms: float, jax) -> None:
        summary = self.summary
        obs, sensors, frame = self.observation()
        t_compute = self.clock()
        self.state, command, info = self.step(self.state, obs, np.int32(self.cycle))
        command, info = jax.device_get((command, info))
        compute_ms = (self.clock() - t_compute) * 1e3
        left, right = (float(v) for v in np.asarray(command, np.float64).reshape(2))
        if not (np.isfinite(left) and np.isfinite(right)):
            raise ValueError(
                f"cycle {self.cycle}: the agent's command [{left}, {right}] m/s is not finite"
            )
        # the newest frame now, not the one the step saw: the driver holds a command whose
        # camera has given nothing for camera_stale_s, and the step's own time is no camera's
        newest = self.camera.latest()
        sent = self.watchdog.drive(left, right, camera_t=(newest or frame).t)
        if not sent and self.not_taken is not None:
            self.state = self.not_taken(self.state, self.executed_when_held())
        safety = self.safety(sensors.values)
        mode = safety["oi_mode"]
        hold = getattr(self.link, "safety_hold", None)
        if hasattr(self.link, "safety_hold"):
            # the driver decides (it knows the Passive of its own handshake after a reconnect
            # is no drop): a drop is the cycle its safety hold begins
            dropped = hold is not None and hold != self._safety
            causes = [hold] if hold in ("wheel_drop", "cliff") else ["no wheel drop or cliff"]
        else:
            dropped = self._mode in ("safe", "full") and mode == "passive"
            causes = [n for n in ("wheel_drop", "cliff") if safety[n]] or ["no wheel drop or cliff"]
        if dropped:
            was = self._mode if self._mode in ("safe", "full") else "safe"
            summary.passive_drops += 1
            print(
                f"curio robot: cycle {self.cycle}: the OI dropped from {was} to passive "
                f"({', '.join(causes)}); it ignores Drive Direct until put back in Safe",
                file=self.err,
            )
        self._mode = mode
        if hold is not None and hold != self._safety:
            self.safety_holds.append({"cause": hold, "cycle": self.cycle, "t": start})
            print(
                f"\ncurio robot: cycle {self.cycle}: the wheels are held after a {hold}; nothing "
                "drives until the operator acknowledges (the key r in the live view, or "
                f"kill -USR1 {os.getpid()})",
                file=self.err,
            )
        elif hold is None and self._safety is not None:
            print(
                f"\ncurio robot: cycle {self.cycle}: the {self._safety} hold ended", file=self.err
            )
        self._safety = hold
        record: dict[str, Any] = {
            "cycle": np.int64(self.cycle),
            "t": np.float64(start),
            "period_ms": np.float32(period_ms),
            "compute_ms": np.float32(compute_ms),
            # at the step's read of them, not the cycle's start: a frame that arrives between the
            # two (a late cycle on a loaded machine) would be of negative age
            "sensor_age_ms": np.float32((t_compute - sensors.t) * 1e3),
            "frame_age_ms": np.float32((t_compute - frame.t) * 1e3),
            "sensor_seq": np.int64(sensors.seq),
            "frame_seq": np.int64(frame.seq),
        }
        values = sensors.values
        for pid, name in self.sensor_fields:
            record[name] = np.int32(values.get(pid, 0))
        # as sent: clipped to ±0.5 m/s and rounded to Drive Direct's mm/s, or 0 when held
        sent_mm = [_mm_s(left), _mm_s(right)] if sent else [0, 0]
        record["command"] = np.array(sent_mm, np.float32) / np.float32(1000.0)
        record["stopped"] = np.bool_(not sent)
        record["wheel_drop"] = np.bool_(safety["wheel_drop"])
        record["cliff"] = np.bool_(safety["cliff"])
        record["passive_drop"] = np.bool_(dropped)
        # 0 none, else 1 + its index in SAFETY_HOLDS (the cause, also in meta.json)
        record["safety_hold"] = np.int8(SAFETY_HOLDS.index(hold) + 1 if hold in SAFETY_HOLDS else 0)
        for name, value in info._asdict().items():
            if isinstance(value, dict):
                for k, v in value.items():
                    record[f"{name}/{k}"] = np.asarray(v)
            else:
                record[name] = np.asarray(value)
        self.writer.append(record)
        # a log that cannot be written (a full disk): nothing the robot does would be recorded
        failing = bool(getattr(self.writer, "failing", False))
        if failing and "log" not in self.watchdog.reasons:
            self.watchdog.hold("log")
            print(
                f"\ncurio robot: cycle {self.cycle}: the log cannot be written (a full disk?); "
                "the wheels are held until a chunk is written again",
                file=self.err,
            )
        elif not failing and "log" in self.watchdog.reasons:
            self.watchdog.release("log")
        if self._trainer_queue is not None:
            try:
                self._trainer_queue.put_nowait((self.cycle, obs, command, info))
            except queue.Full:
                summary.trainer_dropped += 1
        self.last_info = info
        if not np.isnan(period_ms):
            summary.period_ms.append(period_ms)
            self.recent_period.append(period_ms)
        summary.compute_ms.append(compute_ms)
        self.recent_compute.append(compute_ms)
        self.cycle += 1
        summary.cycles = self.cycle

    # --- checkpoints and the end --------------------------------------------------------

    def _packed(self) -> dict[str, Any]:
        import jax

        leaves = jax.tree.leaves(self.state)
        return {f"{i:04d}": leaf for i, leaf in enumerate(leaves) if np.size(leaf)}

    def _save(self, step: int, packed) -> None:
        if self.checkpointer is not None and step > self._ckpt_last:
            self.checkpointer.save(step, packed)
            self._ckpt_last = step

    def _checkpoint_async(self, step: int) -> None:
        if self.checkpointer is None:
            return
        if self._ckpt_thread is not None and self._ckpt_thread.is_alive():
            return  # the last one is still being written: skip this one
        packed = self._packed()  # arrays are immutable: the loop may go on

        def save():
            try:
                self._save(step, packed)
            except Exception as err:
                print(f"curio robot: checkpoint {step} failed: {err}", file=self.err)

        self._ckpt_thread = threading.Thread(target=save, name="curio-checkpoint", daemon=True)
        self._ckpt_thread.start()

    def _shutdown(self) -> None:
        """Stop the wheels, flush the log, checkpoint, close the link: each step runs even if
        one before it fails."""
        self.watchdog.hold("shutdown")
        steps = [
            ("flush the log", self.writer.flush),
            ("write the checkpoint", self._final_checkpoint),
            ("close the link", self.link.close),
            ("close the log", self.writer.close),
        ]
        for what, fn in steps:
            try:
                fn()
            except Exception as err:
                print(f"curio robot: could not {what}: {err!r}", file=self.err)
        self.watchdog.close()
        if self._trainer_thread is not None and self._trainer_thread.is_alive():
            # The wheels are stopped by now. The trainer may be inside an update (hundreds of ms,
            # seconds on a loaded machine) with the queue full: wait for it to take the items
            # and the end, since a thread still running XLA when the interpreter exits aborts
            # the process (SIGABRT, "FATAL: exception not rethrown").
            deadline = time.monotonic() + TRAINER_END_S
            try:
                self._trainer_queue.put(None, timeout=TRAINER_END_S)
            except queue.Full:
                pass
            self._trainer_thread.join(timeout=max(deadline - time.monotonic(), 0.0))
            if self._trainer_thread.is_alive():
                print(
                    f"curio robot: the learner thread did not end within {TRAINER_END_S:.0f} s "
                    "of the stop; exiting without it",
                    file=self.err,
                )

    def _final_checkpoint(self) -> None:
        if self.checkpointer is None:
            return
        if self._ckpt_thread is not None:
            self._ckpt_thread.join()
        self._save(max(self.cycle - 1, 0), self._packed())

    def metrics(self) -> dict[str, Any]:
        """The loop's part of `metrics.json`."""
        s = self.summary
        return {
            "cycles": s.cycles,
            "cycle_period_ms": s.period_ms.summary(),
            "compute_ms": s.compute_ms.summary(),
            "overruns": s.overruns,
            "stale_stops": self.watchdog.stale_stops,
        }
