"""A fake iRobot Create that speaks the Open Interface byte for byte on a pseudo-terminal.

`spawn(model)` starts it in a child process and returns once it streams (`start(model)` returns
at once, so the caller works while the child imports JAX; its `wait()` gives the handle): the
child opens a pty (raw mode), reads OI commands
byte for byte (each opcode with its number of data bytes; unknown opcodes are ignored, as a
Create ignores them), keeps the OI's mode (off → Start → passive; Safe; Full; a wheel drop or a
cliff in Safe stops the wheels and drops to passive; Stop 173 closes the OI on a Create 2), and
streams the requested sensor packets every 15 ms on a deadline clock. Its body is seed A's pen
world (`curio.envs.Pen`, the Create's or Create 2's geometry) stepped every 15 ms under the last
Drive Direct; the sensors are what the OI reports: distance (19) and angle (20) since the previous
frame (the fractions of a mm and a degree carried over, so that their sum over frames is the
distance travelled to within one unit), the encoders (43, 44) of a Create 2, the world's bumps,
wall and battery. A fake camera renders the same world's view into shared memory.

The handle's port is a stable path, a symlink in a temporary directory: after a disconnect the
child opens a new pty and re-points the symlink, as a USB serial adapter reappears under the same
name. The child records every Drive Direct it receives, with `time.monotonic()` (system-wide on
Linux, so the parent's clock reads the same), and every fault it injects.

Example (not run as a doctest: it starts a process and compiles the world, a few seconds):

    from curio.robot import fake, link, oi
    with fake.spawn("create2", faults=fake.plan_faults("all", 20.0, seed=0)) as robot:
        port = link.Link(robot.port, oi.MODELS["create2"]).open()
        port.drive(0.2, -0.2)
        ...
        port.close()
        print(robot.drive_receipts()[-1], robot.events())

Faults (`FaultSpec(kind, at_s, duration_s, **params)`, at `at_s` seconds after the fake is
ready, or `FakeHandle.inject(kind, ...)` now):

    noise       a burst of `burst` random bytes (may hold 19s) after every frame, for duration_s
    checksum    every frame's checksum byte corrupted, for duration_s
    drop        `count` random bytes removed from every frame, for duration_s
    stall       no stream frames for duration_s (commands are still read and obeyed)
    disconnect  the pty closed and the port's symlink gone for duration_s, then a new pty
    payload     `kg` kilograms put on board (`CreateWorld.with_payload`), instantly
    cliff       the front cliff sensors (10, 11) read 1 for duration_s
    wheel_drop  both wheel drops (packet 7 bits 2, 3) read 1 for duration_s
    camera_freeze  the camera gives no new frame for duration_s (the newest one ages)
    camera_loss    the camera is gone for duration_s: no frames, and `FakeCamera.lost` is
                true; when it is back `FakeCamera.reopens` counts it
    agent_hang  the agent's process hangs in native code with the GIL held for duration_s
    agent_kill  the agent's process is killed with SIGKILL

`agent_hang` and `agent_kill` are not the child's to do: `curio robot` (its fault injector)
does them to its own process, and records them with the child's events. cliff and wheel_drop
are not in `plan_faults("all")`: they end a run in Safe mode (the OI drops to Passive and the
driver holds the wheels until the operator acknowledges), nor is agent_kill, which ends it.
"""

from __future__ import annotations

import array
import contextlib
import gc
import json
import math
import os
import shutil
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Sequence

import numpy as np

from curio.robot import child, oi, types
from curio.robot.faults import AGENT_KINDS, FAULT_KINDS, SAFETY_KINDS, FaultSpec, plan_faults

__all__ = [
    "AGENT_KINDS",
    "FAULT_KINDS",
    "SAFETY_KINDS",
    "FakeCamera",
    "FakeHandle",
    "FaultSpec",
    "Starting",
    "plan_faults",
    "spawn",
    "start",
]

PERIOD_S = oi.SLOT_S  # a stream frame, and one step of the simulated body, every 15 ms
CAMERA_FPS = 30.0  # the fake camera renders at most this often, and only while listened to
READY_TIMEOUT_S = 120.0  # the child imports JAX and compiles the world before it is ready
# Create 2 wheel encoders: 508.8 counts a revolution of a 72 mm wheel (Create 2 OI, packet 43)
MM_PER_COUNT = math.pi * 72.0 / 508.8
_HEADER_BYTES = 64  # the camera's shared memory: a header, then the image
_SLOW_S = 0.02  # a turn of the child's loop longer than this is recorded (slow_turns.jsonl)
WORLDS = ("pen", "rooms")  # the worlds the fake's body can drive in


# --- the parent's side --------------------------------------------------------------------------


class FakeCamera:
    """The fake's camera, with the grabber interface: `start`, `latest`, `close`, `size`.

    It reads the newest frame the child rendered into shared memory (a sequence lock keeps a
    frame from being read half-written); the child renders only between `start` and `close`.
    """

    def __init__(self, shm_name: str, shape: tuple[int, int, int]):
        from multiprocessing import shared_memory

        self._shm = shared_memory.SharedMemory(name=shm_name)
        self._shape = shape
        self.size = (shape[0], shape[1])
        self._header = np.ndarray((4,), np.float64, self._shm.buf, 0)
        self._lock = np.ndarray((1,), np.int64, self._shm.buf, 32)
        self._image = np.ndarray(shape, np.uint8, self._shm.buf, _HEADER_BYTES)
        self._last: types.Frame | None = None
        self.reopens = 0  # times the camera came back after a camera_loss
        self._lost = False

    @property
    def lost(self) -> bool:
        """Whether the camera is gone now (a camera_loss): the newest frame only ages."""
        lost = self._shm is not None and bool(self._header[2])
        if self._lost and not lost:
            self.reopens += 1
        self._lost = lost
        return lost

    def start(self) -> FakeCamera:
        """Ask the child to render (at most 30 frames a second)."""
        if self._shm is not None:
            self._header[3] = 1.0
        return self

    def latest(self) -> types.Frame | None:
        """The newest frame, or None before the first; never blocks."""
        if self._shm is None:
            return None
        for _ in range(4):
            before = int(self._lock[0])
            if before % 2:
                continue  # being written
            t, seq = float(self._header[0]), int(self._header[1])
            image = self._image.copy()
            if int(self._lock[0]) == before:
                if before == 0:
                    return None
                self._last = types.Frame(image=image, t=t, seq=seq)
                return self._last
        return self._last

    def close(self) -> None:
        """Stop the child's rendering; idempotent."""
        if self._shm is None:
            return
        self._header[3] = 0.0
        del self._header, self._lock, self._image
        self._shm.close()
        self._shm = None


class _Records:
    """The parent's reader of the child's records (JSON lines on a pipe), on its own thread."""

    def __init__(self, fd: int):
        self._file = os.fdopen(fd, "rb")
        self.lock = threading.Lock()
        # every Drive Direct, in 12 bytes each (a list of tuples took about 150: 22 MB an hour
        # of a soak's memory): time, right, left
        self.receipt_t = array.array("d")
        self.receipt_wheels = array.array("h")
        self.modes: list[tuple[float, int]] = []
        self.rooms: list[tuple[float, int]] = []  # (t, room) of each room entered, in order
        self.events: dict[int, dict] = {}
        self.ready = threading.Event()
        self.t0: float | None = None
        self.priority: str | None = None
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="curio-fake-records", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            for line in self._file:
                try:
                    record = json.loads(line)
                except ValueError:
                    continue
                kind = record[0]
                with self.lock:
                    if kind == "drive":
                        self.receipt_t.append(record[1])
                        self.receipt_wheels.extend((record[2], record[3]))
                    elif kind == "event":
                        self.events[record[1]] = record[2]
                    elif kind == "event_end" and record[1] in self.events:
                        self.events[record[1]]["t_end"] = record[2]
                    elif kind == "mode":
                        self.modes.append((record[1], record[2]))
                    elif kind == "room":
                        self.rooms.append((record[1], record[2]))
                    elif kind == "ready":
                        self.t0 = record[1]
                        self.priority = record[2] if len(record) > 2 else None
                        self.ready.set()
                    elif kind == "error":
                        self.error = record[1]
        except (OSError, ValueError):
            pass
        finally:
            self.ready.set()  # the child has ended: nobody waits for a ready that never comes
            with contextlib.suppress(OSError):
                self._file.close()

    def join(self, timeout: float) -> None:
        self._thread.join(timeout)


class FakeHandle:
    """A running fake Create (see `spawn`).

    Attributes:
      port: the stable path to open, a symlink to the current pty.
      model: "create1" or "create2".
      pid: the child's process id (to measure what it costs).
      t0: `time.monotonic()` when it became ready; FaultSpec.at_s counts from here.
      priority: the scheduling the child got ("SCHED_FIFO 19", "nice -10", "normal").
    """

    def __init__(self, process, records, *, port, model, shm, shape, tmpdir, record_dir):
        self._process = process
        self._records = records
        self.port = port
        self.model = model
        self.pid = process.pid
        self.t0 = records.t0
        self.priority = records.priority
        self._shm = shm
        self._shape = shape
        self._tmpdir = tmpdir
        self.record_dir = record_dir
        self._cameras: list[FakeCamera] = []
        self._send_lock = threading.Lock()
        self._closed = False

    def __enter__(self) -> FakeHandle:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _send(self, command: dict) -> None:
        if self._closed:
            raise RuntimeError("the fake Create is closed")
        if self._process.poll() is not None:
            raise RuntimeError(
                f"the fake Create's process has ended (exit {self._process.returncode}):\n"
                f"{self._records.error or ''}"
            )
        with self._send_lock:
            self._process.stdin.write((json.dumps(command) + "\n").encode())
            self._process.stdin.flush()

    @property
    def alive(self) -> bool:
        """Whether the child is running."""
        return self._process.poll() is None

    def camera(self) -> FakeCamera:
        """A camera reading the frames the child renders from the same simulated pen."""
        cam = FakeCamera(self._shm.name, self._shape)
        self._cameras.append(cam)
        return cam

    def inject(self, kind: str, **params) -> None:
        """Start a fault now (`duration_s=` and the kind's parameters, as in FaultSpec)."""
        duration = params.pop("duration_s", None)
        spec = FaultSpec(kind, 0.0, duration, **params)
        self._send({"cmd": "fault", "fault": [spec.kind, 0.0, spec.duration_s, spec.params]})

    def payload(self, kg: float) -> None:
        """Put `kg` kilograms on board now (0 takes it off)."""
        self.inject("payload", kg=kg)

    def drive_receipts(self) -> list[tuple[float, int, int]]:
        """Every Drive Direct received so far: (t_monotonic, right_mm_s, left_mm_s)."""
        r = self._records
        with r.lock:
            t, wheels = r.receipt_t.tolist(), r.receipt_wheels.tolist()
        return list(zip(t, wheels[0::2], wheels[1::2], strict=True))

    def modes(self) -> list[tuple[float, int]]:
        """Every change of the OI's mode so far: (t_monotonic, mode), 0 off, 1 passive, 2 safe,
        3 full."""
        with self._records.lock:
            return list(self._records.modes)

    def rooms_entered(self) -> list[tuple[float, int]]:
        """Every room of the rooms world the Create entered so far, in order: (t_monotonic,
        room 0–5); none in the pen."""
        with self._records.lock:
            return list(self._records.rooms)

    def events(self) -> list[dict]:
        """Every fault injected so far: `kind`, `t_start`, `t_end` (monotonic s) and its params.

        A fault still under way has the `t_end` it is due to end at.
        """
        with self._records.lock:
            return [dict(self._records.events[k]) for k in sorted(self._records.events)]

    def close(self) -> None:
        """Stop the child, free the shared memory, remove the port's directory; idempotent."""
        if self._closed:
            return
        with contextlib.suppress(Exception):
            self._send({"cmd": "close"})
        self._closed = True
        with contextlib.suppress(Exception):
            self._process.stdin.close()  # EOF: the child ends even if the command was lost
        try:
            self._process.wait(5.0)
        except Exception:
            self._process.kill()
            self._process.wait(2.0)
        self._records.join(2.0)
        for cam in self._cameras:
            cam.close()
        with contextlib.suppress(Exception):
            self._shm.close()
            self._shm.unlink()
        shutil.rmtree(self._tmpdir, ignore_errors=True)


def spawn(model: str, **options) -> FakeHandle:
    """Start a fake Create in a child process on a pseudo-terminal; returns once it streams.

    The same as `start(model, **options).wait()`; see `start` for the options.
    """
    return start(model, **options).wait()


class Starting:
    """A fake Create whose child process is starting (`start`): `wait()` returns its handle once
    it streams; `cancel()` ends it, if it is not wanted after all."""

    def __init__(self, process, records, clean_up, handle, *, tmpdir, shm_name):
        self._process, self._records, self._clean_up = process, records, clean_up
        self.tmpdir, self.shm_name = tmpdir, shm_name  # what `cancel` removes
        self._handle = handle  # makes the FakeHandle
        self._made: FakeHandle | None = None
        self.port = None  # the pty's path, once it streams

    def wait(self) -> FakeHandle:
        """The fake's handle, once it streams (at most READY_TIMEOUT_S).

        Raises:
          RuntimeError: the child failed to start (its traceback in the message) or did not
            start in time; nothing of it is left.
          KeyboardInterrupt: Ctrl-C or SIGTERM while it starts; nothing of it is left.
        """
        if self._made is not None:
            return self._made
        records = self._records
        try:
            started = records.ready.wait(READY_TIMEOUT_S)
        except KeyboardInterrupt:
            self._clean_up()
            raise
        if not started:
            self._clean_up()
            raise RuntimeError(f"the fake Create did not start in {READY_TIMEOUT_S:.0f} s")
        if records.t0 is None:
            self._process.wait(5.0)
            code = self._process.returncode
            self._clean_up()
            raise RuntimeError(
                f"the fake Create failed to start (exit {code}):\n{records.error or ''}"
            )
        self._made = self._handle()
        self.port = self._made.port
        return self._made

    def cancel(self) -> None:
        """End the child and free what it holds, whether it has started or not; idempotent."""
        if self._made is not None:
            self._made.close()
        else:
            self._clean_up()


def start(
    model: str,
    *,
    faults: Sequence[FaultSpec] = (),
    seed: int = 0,
    camera: bool = True,
    record_dir=None,
    priority: tuple[int, int] = (0, 0),
    world: str = "pen",
    fov: float | None = None,
) -> Starting:
    """Start a fake Create in a child process on a pseudo-terminal, and return at once: the
    child's start (a second or more: it imports JAX and builds its world) runs beside whatever
    the caller does next, and `Starting.wait()` gives the handle once it streams.

    The child is a fresh interpreter (`python -m curio.robot.fake`, not a fork of a process
    that may hold JAX's threads, and not `multiprocessing`'s spawn, which re-imports the
    caller's main module), so any script may call this. It ends when `close` is called or
    when the parent dies (its stdin closes).

    Args:
      model: "create1" or "create2".
      faults: FaultSpecs to inject at their times.
      seed: seeds the world's start pose and noise and the faults' random bytes.
      camera: render camera frames (while a camera is started).
      record_dir: a directory to write `drive_receipts.jsonl` and `events.jsonl` to as well.
      priority: (SCHED_FIFO priority, nice) for the child, as `driver.raise_priority`: the fake
        stands in for the Create's own processor, which no load on the computer delays, and it
        stamps every Drive Direct as it reads it; at normal priority on a loaded machine its
        stamps would measure its own scheduling, not the stop's.
      world: "pen", seed A's pen with a 120×160 colour camera, or "rooms", seed B's corridor
        with six rooms (`curio.envs.Rooms`, from its fixed start pose) with a 64×64 grey one;
        the rooms the Create enters are counted (`FakeHandle.rooms_entered`).
      fov: the rooms camera's horizontal field of view, rad (default the world's camera's).

    Raises:
      ValueError: an unknown model or a fault that is not a FaultSpec.
      RuntimeError: the child failed to start (its traceback in the message).
    """
    import subprocess
    from multiprocessing import shared_memory

    oi_model = oi.model_of(model)
    if world not in WORLDS:
        raise ValueError(f"world must be one of {WORLDS}, got {world!r}")
    faults = list(faults)
    for f in faults:
        if not isinstance(f, FaultSpec):
            raise ValueError(f"faults must be FaultSpecs, got {f!r}")
    if record_dir is not None:
        record_dir = os.fspath(record_dir)
        os.makedirs(record_dir, exist_ok=True)
    shape = (120, 160, 3) if world == "pen" else (64, 64, 1)  # the world camera's image
    shm = shared_memory.SharedMemory(create=True, size=_HEADER_BYTES + math.prod(shape))
    shm.buf[:_HEADER_BYTES] = bytes(_HEADER_BYTES)
    tmpdir = tempfile.mkdtemp(prefix="curio-fake-")
    port = os.path.join(tmpdir, f"tty{oi_model.name}")
    read_fd, write_fd = os.pipe()
    config = {
        "model": oi_model.name,
        "faults": [(f.kind, f.at_s, f.duration_s, f.params) for f in faults],
        "seed": int(seed),
        "camera": bool(camera),
        "record_dir": record_dir,
        "port": port,
        "shm": shm.name,
        "shape": shape,
        "records_fd": write_fd,
        "priority": [int(priority[0]), int(priority[1])],
        "world": world,
        "fov": None if fov is None else float(fov),
    }
    env = _child_env(os.environ)

    cleaned = []

    def clean_up():  # idempotent: `Starting.cancel` may follow a failed `wait`
        if cleaned:
            return
        cleaned.append(True)
        with contextlib.suppress(Exception):
            process.kill()
            process.wait(2.0)
        shm.close()
        with contextlib.suppress(FileNotFoundError):
            shm.unlink()
        shutil.rmtree(tmpdir, ignore_errors=True)

    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "curio.robot.fake", json.dumps(config)],
            stdin=subprocess.PIPE,
            pass_fds=(write_fd,),
            env=env,
            start_new_session=True,  # Ctrl-C is the parent's to handle; the child ends with it
        )
    finally:
        os.close(write_fd)
    records = _Records(read_fd)

    def handle():  # once it streams: the handle reads the child's start time and priority
        return FakeHandle(
            process,
            records,
            port=port,
            model=oi_model.name,
            shm=shm,
            shape=shape,
            tmpdir=tmpdir,
            record_dir=record_dir,
        )

    return Starting(process, records, clean_up, handle, tmpdir=tmpdir, shm_name=shm.name)


def _child_env(environ) -> dict[str, str]:
    """The child's environment: `environ`, JAX on the CPU with one thread for XLA's own work,
    and the caller's persistent compilation cache, if its JAX has one (`curio robot` turns the
    command's on), so that a second start loads the world's programs instead of compiling them
    (seconds). A cache the environment already names (`JAX_COMPILATION_CACHE_DIR`) is kept."""
    env = dict(environ)
    env["XLA_FLAGS"] = (
        f"{env.get('XLA_FLAGS', '')} --xla_cpu_multi_thread_eigen=false "
        "intra_op_parallelism_threads=1"
    ).strip()
    env.setdefault("JAX_PLATFORMS", "cpu")
    return child.with_compile_cache(env)


# --- the child's side ---------------------------------------------------------------------------


def _child_main(config: dict) -> int:
    """The child process: build the world, serve the pty until told to stop or orphaned."""
    out = os.fdopen(config["records_fd"], "w", buffering=1)
    # before JAX starts its threads (they inherit it); refused quietly: the driver says so
    from curio.robot.driver import raise_priority

    config["priority"], _ = raise_priority(*config.get("priority", (0, 0)))

    def emit(*record) -> None:
        with contextlib.suppress(OSError, ValueError):
            out.write(json.dumps(record) + "\n")

    try:
        fake = _Fake(config, emit)
    except Exception:
        emit("error", traceback.format_exc())
        return 1
    # JAX's and brax's heap frozen: a full collection of it stops this loop for ~0.1 s, and the
    # Drive Direct it would have read is stamped that much late
    gc.collect()
    gc.freeze()
    try:
        fake.run()
    except Exception:
        emit("error", traceback.format_exc())
        return 1
    finally:
        fake.shutdown()
        with contextlib.suppress(OSError):
            out.close()
    return 0


class _Fake:
    """The OI, the body and the faults, in the child. One thread; a deadline clock."""

    def __init__(self, config, emit):
        from multiprocessing import shared_memory

        import jax
        import jax.numpy as jnp

        from curio import envs
        from curio.envs import camera as cam

        State = envs.world.State  # brax's `State`, as the worlds use it

        self.model = oi.MODELS[config["model"]]
        self.emit = emit
        self.stdin = bytearray()
        os.set_blocking(0, False)
        self.port = config["port"]
        self.record_dir = config["record_dir"]
        self.rng = np.random.default_rng(config["seed"])
        self.camera_on = config["camera"]
        body = envs.CREATE if self.model.name == "create1" else envs.CREATE2
        if config.get("world", "pen") == "rooms":  # seed B's corridor, from its start pose
            fov = config.get("fov") or cam.ROOMS_CAMERA.fov
            camera = cam.Camera(height=64, width=64, channels=1, fov=fov)
            env = envs.Rooms(camera=camera, body=body, dt=PERIOD_S, fixed_start=True)
        else:
            env = envs.Pen(body=body, dt=PERIOD_S)
        self.env = env
        self.entered = np.zeros(len(env.layout.rooms), bool)
        self._State = State
        self._jnp = jnp

        def physics(ps, action):
            zero = jnp.zeros((), jnp.float32)
            state = State(pipeline_state=ps, obs={}, reward=zero, done=zero, metrics={}, info={})
            state = env.step(state, action)
            obs = {k: v for k, v in state.obs.items() if k != "image"}  # XLA drops the render
            return state.pipeline_state, obs

        walls = jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), env.layout.walls)

        def render(pose):
            return cam.render(env.camera, pose, walls)

        key = jax.random.key(config["seed"])
        where = os.environ.get(child.PROGRAMS_DIR)
        if where:  # the caller keeps whole programs: a second start neither traces nor lowers
            from curio import programs

            programs.enable(where)
            # what the three programs are built from besides curio's code (the seed is an input);
            # any compile for the store is done here, before the child streams: once it does, it
            # runs at real-time priority, beside the agent
            text = repr((config["model"], config.get("world"), config.get("fov"), PERIOD_S))

            def kept(name, lower):
                return programs.load_or_compile(name, text, lower, background=False)

            self.ps = kept("fake-reset", lambda: jax.jit(env.reset).lower(key))(key).pipeline_state
            zeros = jnp.zeros(2, jnp.float32)
            self._physics = kept("fake-physics", lambda: jax.jit(physics).lower(self.ps, zeros))
            self._render = kept("fake-render", lambda: jax.jit(render).lower(self.ps.pose))
        else:
            self._physics = jax.jit(physics)
            self._render = jax.jit(render)
            self.ps = jax.jit(env.reset)(key).pipeline_state
        # compile both before the first frame
        jax.block_until_ready(self._physics(self.ps, jnp.zeros(2, jnp.float32)))
        jax.block_until_ready(self._render(self.ps.pose))
        self._device_get = jax.device_get

        self.shm = shared_memory.SharedMemory(name=config["shm"])
        # the parent owns the block: keep this interpreter's resource tracker from unlinking it
        # when the child ends (Python < 3.13 registers every attach)
        with contextlib.suppress(Exception):
            from multiprocessing import resource_tracker

            resource_tracker.unregister(self.shm._name, "shared_memory")
        self.shape = tuple(config["shape"])
        self.header = np.ndarray((4,), np.float64, self.shm.buf, 0)
        self.lock = np.ndarray((1,), np.int64, self.shm.buf, 32)
        self.image = np.ndarray(self.shape, np.uint8, self.shm.buf, _HEADER_BYTES)
        self.camera_seq = 0
        self.listening = False
        self.next_render = 0.0

        # the OI's state
        self.mode = 0  # off until Start
        self.streaming = False
        self.stream_ids: tuple[int, ...] = ()
        self.wheels_mm_s = (0, 0)  # (left, right) being executed
        self.inbox = bytearray()
        # the sensors between frames
        self.distance_mm = 0.0
        self.angle_deg = 0.0
        self.encoders = [0.0, 0.0]  # left, right, counts (unwrapped)
        self.obs = self._device_get(self._physics(self.ps, jnp.zeros(2, jnp.float32))[1])
        # faults
        self.active: dict[str, tuple[float, int, dict]] = {}  # kind -> (t_end, event id, params)
        self.pending = sorted(config["faults"], key=lambda f: f[1])
        self.next_event = 0
        self.master = self.slave = None
        self._files = {}
        self.open_pty()
        self.t0 = time.monotonic()
        self.emit("ready", self.t0, config.get("priority", "normal"))

    # --- the pty ---

    def open_pty(self) -> None:
        import tty

        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line discipline: bytes as they are
        os.set_blocking(master, False)
        self.master, self.slave = master, slave
        tmp = f"{self.port}.new"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.port)  # atomically re-pointed

    def close_pty(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.port)
        for fd in (self.master, self.slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = None
        self.inbox.clear()

    def send(self, data: bytes) -> None:
        if self.master is None or not data:
            return
        with contextlib.suppress(BlockingIOError, OSError):
            os.write(self.master, data)  # a full buffer (nobody reading) drops the bytes

    # --- records ---

    def record(self, name: str, row: dict) -> None:
        if self.record_dir is None:
            return
        f = self._files.get(name)
        if f is None:
            f = self._files[name] = open(os.path.join(self.record_dir, name), "a")
        f.write(json.dumps(row) + "\n")
        f.flush()

    # --- faults ---

    def start_fault(self, kind: str, duration: float, params: dict, now: float) -> None:
        event_id = self.next_event
        self.next_event += 1
        t_end = now + duration
        event = {"kind": kind, "t_start": now, "t_end": t_end, **params}
        self.emit("event", event_id, event)
        if kind == "payload":
            state = self._State(
                pipeline_state=self.ps, obs={}, reward=0.0, done=0.0, metrics={}, info={}
            )
            self.ps = self.env.with_payload(state, float(params["kg"])).pipeline_state
            self.record("events.jsonl", event)
            return
        if kind in self.active:  # the same kind again: the two windows merge
            t_end = max(t_end, self.active[kind][0])
        self.active[kind] = (t_end, event_id, {**params, "event": event})
        if kind == "disconnect":
            self.close_pty()

    def end_faults(self, now: float) -> None:
        for kind, (t_end, event_id, params) in list(self.active.items()):
            if now >= t_end:
                del self.active[kind]
                self.emit("event_end", event_id, now)
                self.record("events.jsonl", {**params["event"], "t_end": now})
                if kind == "disconnect":
                    self.open_pty()

    # --- the OI ---

    def read_commands(self, now: float) -> None:
        if self.master is None:
            return
        try:
            data = os.read(self.master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return  # EIO: no one has the slave open right now
        self.inbox += data
        while self.inbox:
            length = oi.command_length(self.model, self.inbox)
            if length == 0:
                del self.inbox[0]  # not an opcode: the OI ignores the byte
                continue
            if length is None or len(self.inbox) < length:
                break
            command = bytes(self.inbox[:length])
            del self.inbox[:length]
            self.obey(command, now)

    def obey(self, command: bytes, now: float) -> None:
        before = self.mode
        self._obey(command, now)
        if self.mode != before:
            self.emit("mode", now, self.mode)

    def _obey(self, command: bytes, now: float) -> None:
        op, data = command[0], command[1:]
        if op == oi.DRIVE_DIRECT:
            right = int.from_bytes(data[0:2], "big", signed=True)
            left = int.from_bytes(data[2:4], "big", signed=True)
            self.emit("drive", now, right, left)
            self.record("drive_receipts.jsonl", {"t": now, "right": right, "left": left})
        if op == oi.START:
            self.mode = 1
            self.wheels_mm_s = (0, 0)
            return
        if self.mode == 0:
            return  # before Start the OI listens for nothing else
        if op in (oi.SAFE, oi.CONTROL):
            self.mode = 2
        elif op == oi.FULL:
            self.mode = 3
        elif op == oi.STOP or (op == 7 and self.model.name == "create2"):
            self.mode, self.streaming, self.wheels_mm_s = 0, False, (0, 0)
        elif op == oi.DRIVE_DIRECT and self.mode >= 2:
            right = int.from_bytes(data[0:2], "big", signed=True)
            left = int.from_bytes(data[2:4], "big", signed=True)
            self.wheels_mm_s = (_clip(left, 500), _clip(right, 500))
        elif op == 137 and self.mode >= 2:  # Drive: velocity and radius
            self.wheels_mm_s = _drive_to_wheels(
                int.from_bytes(data[0:2], "big", signed=True),
                int.from_bytes(data[2:4], "big", signed=True),
                self.model.wheel_base * 1000,
            )
        elif op == oi.STREAM:
            ids = tuple(data[1:])
            if not ids:
                self.streaming = False
            elif all(i in self.model.packets for i in ids) and len(set(ids)) == len(ids):
                self.stream_ids, self.streaming = ids, True
        elif op == oi.PAUSE_RESUME_STREAM:
            self.streaming = bool(data[0]) and bool(self.stream_ids)
        elif op == oi.SENSORS and data[0] in self.model.packets:
            self.send(self.encode_values([data[0]]))
        elif op == oi.QUERY_LIST and all(i in self.model.packets for i in data[1:]):
            self.send(self.encode_values(list(data[1:])))

    def values(self, ids) -> dict[int, int]:
        obs = self.obs
        bump_left, bump_right = bool(obs["bump"][0]), bool(obs["bump"][1])
        bits = (oi.BUMP_LEFT if bump_left else 0) | (oi.BUMP_RIGHT if bump_right else 0)
        if "wheel_drop" in self.active:
            bits |= oi.WHEEL_DROP_LEFT | oi.WHEEL_DROP_RIGHT
        cliff = int("cliff" in self.active)
        left, right = self.wheels_mm_s
        out = {}
        for i in ids:
            if i == 7:
                v = bits
            elif i == 8:
                v = int(bool(obs["wall"]))
            elif i in (10, 11):
                v = cliff
            elif i == 19:
                v = int(self.distance_mm)  # toward zero; the rest is carried to the next frame
                self.distance_mm -= v
            elif i == 20:
                v = int(self.angle_deg)
                self.angle_deg -= v
            elif i == 22:
                v = round(float(obs["voltage"]))
            elif i == 23:
                v = round(float(obs["current"]))
            elif i == 24:
                v = 25
            elif i == 25:
                v = round(float(obs["charge"]))
            elif i == 26:
                v = round(self.env.battery.capacity_mah)
            elif i == 35:
                v = self.mode
            elif i == 38:
                v = len(self.stream_ids)
            elif i == 41:
                v = right
            elif i == 42:
                v = left
            elif i in (43, 44):
                v = math.floor(self.encoders[i - 43])
                v = (v + 32768) % 65536 - 32768  # the counts roll over
            else:
                v = 0
            p = oi.packet(i)
            out[i] = min(max(v, p.low), p.high)
        return out

    def encode_values(self, ids) -> bytes:
        values = self.values(ids)
        return b"".join(oi.packet(i).encode(values[i]) for i in ids)

    # --- the body and the stream ---

    def step(self) -> None:
        jnp = self._jnp
        left, right = self.wheels_mm_s
        action = jnp.asarray([left / 1000.0, right / 1000.0], jnp.float32)
        self.ps, obs = self._physics(self.ps, action)
        self.obs = obs = self._device_get(obs)
        if len(self.entered):
            entered = np.asarray(self._device_get(self.ps.rooms_entered), bool)
            for room in np.flatnonzero(entered & ~self.entered):
                self.emit("room", time.monotonic(), int(room))
            self.entered = entered
        distance_mm = float(obs["distance"]) * 1000.0
        angle = float(obs["angle"])
        self.distance_mm += distance_mm
        self.angle_deg += math.degrees(angle)
        half = angle * self.model.wheel_base * 1000.0 / 2
        self.encoders[0] += (distance_mm - half) / MM_PER_COUNT
        self.encoders[1] += (distance_mm + half) / MM_PER_COUNT
        if self.mode == 2 and ("cliff" in self.active or "wheel_drop" in self.active):
            self.mode, self.wheels_mm_s = 1, (0, 0)  # Safe mode's reaction: stop, Passive
            self.emit("mode", time.monotonic(), self.mode)

    def stream_frame(self) -> None:
        if not self.streaming or self.mode == 0 or self.master is None:
            return
        if "stall" in self.active:
            return  # the OI still counts distance and angle: the next frame reports them
        frame = bytearray(oi.encode_frame(self.values(self.stream_ids), self.stream_ids))
        if "checksum" in self.active:
            frame[-1] ^= int(self.rng.integers(1, 256))
        if "drop" in self.active:
            count = min(self.active["drop"][2]["count"], len(frame) - 1)
            for k in sorted(self.rng.choice(len(frame), count, replace=False), reverse=True):
                del frame[k]
        if "noise" in self.active:
            frame += (
                self.rng.integers(0, 256, self.active["noise"][2]["burst"])
                .astype(np.uint8)
                .tobytes()
            )
        self.send(bytes(frame))

    def render(self, now: float) -> None:
        listening = bool(self.header[3])
        if listening and not self.listening:
            self.camera_seq = 0
        self.listening = listening
        if not (self.camera_on and listening) or now < self.next_render:
            return
        # a deadline clock (after falling behind, re-anchored at now): at most CAMERA_FPS
        late = now - self.next_render
        self.next_render = (
            self.next_render + 1.0 / CAMERA_FPS
            if late < 1.0 / CAMERA_FPS
            else now + 1.0 / CAMERA_FPS
        )
        self.header[2] = float("camera_loss" in self.active)
        if "camera_freeze" in self.active or "camera_loss" in self.active:
            return  # no new frame: the newest one ages
        image = np.asarray(self._device_get(self._render(self.ps.pose)))
        self.lock[0] += 1  # odd: being written
        self.image[...] = image
        self.header[0] = time.monotonic()
        self.header[1] = self.camera_seq
        self.lock[0] += 1
        self.camera_seq += 1

    def read_parent(self, now: float) -> bool:
        """Commands from the parent (JSON lines on stdin); False when it is gone or says close."""
        try:
            data = os.read(0, 65536)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError:
            return False
        if not data:
            return False  # EOF: the parent closed the pipe or died
        self.stdin += data
        while b"\n" in self.stdin:
            line, _, rest = bytes(self.stdin).partition(b"\n")
            self.stdin = bytearray(rest)
            try:
                command = json.loads(line)
            except ValueError:
                continue
            if command.get("cmd") == "close":
                return False
            if command.get("cmd") == "fault":
                kind, _, duration, params = command["fault"]
                self.start_fault(kind, duration, params, now)
        return True

    def run(self) -> None:
        import select

        next_frame = time.monotonic() + PERIOD_S
        while True:
            now = t_start = time.monotonic()
            while self.pending and now >= self.t0 + self.pending[0][1]:
                kind, _, duration, params = self.pending.pop(0)
                self.start_fault(kind, duration, params, now)
            self.end_faults(now)
            wait = max(0.0, next_frame - time.monotonic())
            fds = [0] if self.master is None else [0, self.master]
            t_select = time.monotonic()
            readable, _, _ = select.select(fds, [], [], wait)
            t_woke = time.monotonic()
            if 0 in readable and not self.read_parent(time.monotonic()):
                return
            if self.master is not None and self.master in readable:
                self.read_commands(time.monotonic())
            now = t_read = time.monotonic()
            if now >= next_frame:
                self.step()
                self.stream_frame()
                # a deadline clock: after falling more than a period behind, re-anchor
                late = now - next_frame
                next_frame = next_frame + PERIOD_S if late < PERIOD_S else now + PERIOD_S
            t_step = time.monotonic()
            self.render(now)
            t_end = time.monotonic()
            # a turn of this loop that kept the fake from reading its port: where the time went
            overslept = t_woke - t_select - wait
            if t_end - t_start - (t_woke - t_select) > _SLOW_S or overslept > _SLOW_S:
                ms = {
                    "faults": t_select - t_start,
                    "overslept": overslept,
                    "read": t_read - t_woke,
                    "step": t_step - t_read,
                    "render": t_end - t_step,
                }
                self.record(
                    "slow_turns.jsonl",
                    {"t": t_start, **{k: round(v * 1e3, 1) for k, v in ms.items()}},
                )

    def shutdown(self) -> None:
        self.close_pty()
        for f in self._files.values():
            f.close()
        for name in ("header", "lock", "image"):
            if hasattr(self, name):
                delattr(self, name)
        with contextlib.suppress(Exception):
            self.shm.close()


def _clip(v: int, limit: int) -> int:
    return max(-limit, min(limit, v))


def _drive_to_wheels(velocity: int, radius: int, wheel_base_mm: float) -> tuple[int, int]:
    """Drive (137)'s velocity and radius as (left, right) wheel speeds, mm/s (Create OI, Drive)."""
    velocity = _clip(velocity, 500)
    if radius in (32767, -32768):  # straight
        return velocity, velocity
    if radius == 1:  # turn in place counter-clockwise
        return -velocity, velocity
    if radius == -1:  # clockwise
        return velocity, -velocity
    radius = _clip(radius, 2000)
    half = wheel_base_mm / 2
    return round(velocity * (radius - half) / radius), round(velocity * (radius + half) / radius)


if __name__ == "__main__":
    import sys

    sys.exit(_child_main(json.loads(sys.argv[1])))
