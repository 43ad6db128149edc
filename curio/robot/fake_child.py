"""The fake Create's child process (`python -m curio.robot.fake_child CONFIG`): the Open
Interface on a pseudo-terminal, the simulated body and the faults, on one thread with a deadline
clock. `curio.robot.fake.start` starts it and talks to it; the behaviour is described there.
"""

from __future__ import annotations

import contextlib
import gc
import json
import math
import os
import sys
import time
import traceback

import numpy as np

from curio.robot import child, oi
from curio.robot.fake import (
    _HEADER_BYTES,
    CAMERA_FPS,
    MM_PER_COUNT,
    PERIOD_S,
)

__all__: list[str] = []  # the child's side: run as a module, nothing to import

_SLOW_S = 0.02  # a turn of the child's loop longer than this is recorded (slow_turns.jsonl)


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
    sys.exit(_child_main(json.loads(sys.argv[1])))
