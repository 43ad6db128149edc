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
import json
import math
import os
import shutil
import sys
import tempfile
import threading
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
WORLDS = ("pen", "rooms")  # the worlds the fake's body can drive in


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

    The child is a fresh interpreter (`python -m curio.robot.fake_child`, not a fork of a process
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
            [sys.executable, "-m", "curio.robot.fake_child", json.dumps(config)],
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
