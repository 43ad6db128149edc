"""The fake Create, spoken to byte for byte over its pty (no Link in between).

One fake serves the whole module (starting one imports JAX and compiles the pen world in a
child process, a few seconds); every test begins with Start, which puts its OI back in Passive.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import pathlib
import select
import time
import tty

import numpy as np
import pytest

from curio.robot import fake, oi

MODEL = oi.MODELS["create2"]
IDS = MODEL.stream_ids


class Port:
    """A raw pty client: write commands, read frames, as a real port's user would."""

    def __init__(self, path):
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.fd)
        self.parser = oi.StreamParser(IDS)

    def write(self, data: bytes) -> None:
        with contextlib.suppress(OSError):  # a pty the fake has closed
            os.write(self.fd, data)

    def read(self, seconds: float) -> bytes:
        out, end = bytearray(), time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            if select.select([self.fd], [], [], left)[0]:
                try:
                    out += os.read(self.fd, 4096)
                except OSError:
                    break  # the pty went away
        return bytes(out)

    def read_exactly(self, count: int, timeout: float = 3.0) -> bytes:
        """Wait for `count` bytes (a fixed short read misses an answer when the fake is slow)."""
        out, end = bytearray(), time.monotonic() + timeout
        while len(out) < count and (left := end - time.monotonic()) > 0:
            if select.select([self.fd], [], [], left)[0]:
                out += os.read(self.fd, count - len(out))
        return bytes(out)

    def frames(self, seconds: float) -> list[dict[int, int]]:
        return self.parser.feed(self.read(seconds))

    def frames_until(self, count: int, timeout: float = 3.0) -> list[dict[int, int]]:
        out, end = [], time.monotonic() + timeout
        while len(out) < count and time.monotonic() < end:
            out += self.frames(0.05)
        return out

    def reset(self) -> None:
        """Start (Passive), stream the default packets, drop what came before."""
        self.write(oi.start() + oi.stream(IDS))
        self.read(0.05)
        self.parser = oi.StreamParser(IDS)

    def close(self) -> None:
        os.close(self.fd)


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    record_dir = tmp_path_factory.mktemp("fake-records")
    handle = fake.spawn("create2", seed=3, record_dir=record_dir)
    yield handle
    handle.close()


@pytest.fixture
def port(robot):
    p = Port(robot.port)
    p.reset()
    yield p
    p.write(oi.drive_direct(0, 0) + oi.start())
    p.close()


def test_the_oi_listens_only_after_start_and_keeps_its_mode(robot):
    p = Port(robot.port)
    try:
        p.write(oi.stop())  # the OI closed: Stream and Sensors are ignored until Start
        p.read(0.05)
        p.write(oi.safe() + oi.stream(IDS) + oi.sensors(35))
        assert p.read(0.1) == b""
        p.write(oi.start() + oi.stream(IDS))
        frames = p.frames_until(3)
        assert len(frames) >= 3 and all(list(f) == list(IDS) for f in frames)
        assert frames[-1][35] == 1  # Passive
        for command, mode in ((oi.safe(), 2), (oi.full(), 3), (oi.start(), 1)):
            p.write(command)
            p.frames(0.05)
            assert p.frames_until(1)[-1][35] == mode
    finally:
        p.close()


def test_sensors_and_query_list_answer_with_data_bytes(port):
    port.write(oi.pause_resume_stream(False))
    port.read(0.05)
    port.write(oi.safe())
    port.write(oi.sensors(35))
    assert port.read_exactly(1) == bytes([2])
    port.write(oi.query_list([22, 23, 26, 24]))
    data = port.read_exactly(2 + 2 + 2 + 1)
    assert len(data) == 2 + 2 + 2 + 1 and port.read(0.05) == b""  # and nothing more
    voltage, current = oi.packet(22).decode(data[0:2]), oi.packet(23).decode(data[2:4])
    assert 13000 < voltage < 17000 and current < 0  # a charged pack, discharging at rest
    assert oi.packet(26).decode(data[4:6]) == 3000
    assert oi.packet(24).decode(data[6:7]) == 25
    port.write(oi.pause_resume_stream(True))
    assert port.frames_until(1)


def test_unknown_bytes_are_ignored_and_drive_direct_is_read_whole(robot, port):
    t = time.monotonic()
    port.write(bytes([0, 5, 200, 255]) + oi.drive_direct(-123, 456) + bytes([1]))
    port.read(0.1)
    receipts = [r for r in robot.drive_receipts() if r[0] >= t]
    assert [(r, l) for _, r, l in receipts] == [(-123, 456)]
    # in Passive the wheels do not move: requested velocities stay 0
    assert port.frames_until(1)[-1][41] == 0


def test_a_rotation_reports_angle_encoders_and_requested_velocity(port):
    port.write(oi.safe() + oi.drive_direct(200, -200))
    port.read(0.1)  # frames of the start of the turn
    frames = port.frames_until(20)
    port.write(oi.drive_direct(0, 0))
    turning = [f for f in frames if (f[41], f[42]) == (200, -200)]
    assert len(turning) >= 15
    # each 15 ms step turns (0.2 + 0.2) / 0.235 · 0.015 rad; the fractions carry over
    per_frame = math.degrees(0.4 / MODEL.wheel_base * oi.SLOT_S)
    angle = sum(f[20] for f in turning)
    assert abs(angle - per_frame * len(turning)) <= 2
    assert all(abs(f[19]) <= 1 for f in turning)  # a turn on the spot goes nowhere
    # the encoders: right forward, left back, 3 mm a frame each
    counts = 3.0 / fake.MM_PER_COUNT * (len(turning) - 1)
    right = (turning[-1][44] - turning[0][44]) % 65536
    left = (turning[0][43] - turning[-1][43]) % 65536
    assert abs(right - counts) <= 2 and abs(left - counts) <= 2


def test_safe_mode_drops_to_passive_on_a_cliff_and_full_mode_does_not(robot, port):
    port.write(oi.safe() + oi.drive_direct(100, -100))
    port.frames(0.1)
    robot.inject("cliff", duration_s=0.3)
    frames = port.frames_until(8)
    cliff = [f for f in frames if f[10] and f[11]]
    assert cliff and all(f[35] == 1 and f[41] == f[42] == 0 for f in cliff)
    assert oi.safety(cliff[0]) == {"wheel_drop": False, "cliff": True, "oi_mode": "passive"}
    port.read(0.3)
    port.write(oi.full() + oi.drive_direct(100, -100))
    port.frames(0.05)
    robot.inject("wheel_drop", duration_s=0.2)
    frames = port.frames_until(6)
    dropped = [f for f in frames if f[7] & (oi.WHEEL_DROP_LEFT | oi.WHEEL_DROP_RIGHT)]
    assert dropped and all(f[35] == 3 and f[41] == 100 for f in dropped)
    port.read(0.25)  # let the fault end before the next test


def test_a_stall_sends_nothing_then_reports_the_motion_it_missed(robot, port):
    port.write(oi.safe() + oi.drive_direct(200, -200))
    port.frames(0.05)
    robot.inject("stall", duration_s=0.3)
    end = time.monotonic() + 3.0
    while not any(e["kind"] == "stall" for e in robot.events()) and time.monotonic() < end:
        time.sleep(0.005)
    port.read(0.01)  # frames sent before the stall began
    t = time.monotonic()
    data = port.read(0.15)
    assert data == b""  # nothing at all during the stall
    frames = port.frames_until(2)
    port.write(oi.drive_direct(0, 0))
    stall = next(e for e in robot.events()[::-1] if e["kind"] == "stall")
    # t_end is now + 0.3 in floats until the end is reported, which can fall an ulp short
    assert stall["t_start"] < t and stall["t_end"] - stall["t_start"] >= 0.3 - 1e-9
    # the first frame after it carries the angle turned during it (~20 steps of 1.46°)
    assert frames[0][20] >= 15


@pytest.mark.parametrize("kind", ["noise", "checksum", "drop"])
def test_corrupting_faults_cost_frames_and_the_stream_recovers(robot, port, kind):
    port.frames_until(2)
    before = port.parser.bad_frames + port.parser.skipped_bytes
    robot.inject(kind, duration_s=0.2)
    port.frames(0.3)
    assert port.parser.bad_frames + port.parser.skipped_bytes > before
    assert len(port.frames_until(3)) >= 3  # good frames again after the fault


def test_disconnect_closes_the_pty_and_a_new_one_appears_at_the_same_path(robot, port):
    old = os.path.realpath(robot.port)
    robot.inject("disconnect", duration_s=0.4)
    port.read(0.1)
    assert not os.path.lexists(robot.port)
    end = time.monotonic() + 3.0
    while not os.path.exists(robot.port) and time.monotonic() < end:
        time.sleep(0.02)
    assert os.path.realpath(robot.port) != old
    fresh = Port(robot.port)
    try:
        fresh.reset()
        assert fresh.frames_until(2)  # the same robot, streaming on the new pty
    finally:
        fresh.close()
    event = next(e for e in robot.events()[::-1] if e["kind"] == "disconnect")
    assert event["t_end"] - event["t_start"] >= 0.4


def test_a_payload_raises_the_current_of_a_rotation(robot, port):
    port.write(oi.safe() + oi.drive_direct(200, -200))
    port.frames(0.1)
    before = [f[23] for f in port.frames_until(30)]
    robot.payload(2.3)
    port.frames(0.1)
    after = [f[23] for f in port.frames_until(30)]
    robot.payload(0.0)
    port.write(oi.drive_direct(0, 0))
    # the battery model: +80.5 % on the rotate term, 180 mA at 0.2 m/s: about −145 mA more
    assert np.mean(after) < np.mean(before) - 80


def test_the_camera_renders_the_pen_only_while_listened_to(robot, port):
    cam = robot.camera()
    assert cam.size == (120, 160)
    cam.start()
    end = time.monotonic() + 3.0
    while (frame := cam.latest()) is None and time.monotonic() < end:
        time.sleep(0.01)
    assert frame.image.shape == (120, 160, 3) and frame.image.dtype == np.uint8
    assert len(np.unique(frame.image.reshape(-1, 3), axis=0)) > 10  # walls, floor, ceiling
    t0, seq0 = time.monotonic(), frame.seq
    port.write(oi.safe() + oi.drive_direct(200, -200))  # turning changes the view
    time.sleep(0.4)
    port.write(oi.drive_direct(0, 0))
    later = cam.latest()
    elapsed = time.monotonic() - t0
    assert later.seq > seq0 and not np.array_equal(later.image, frame.image)
    # at most 30 frames a second, by the frames' own times (the test's clock starts whenever
    # this process first got to look, late on a loaded machine); one more for a render's length
    assert later.seq - seq0 <= fake.CAMERA_FPS * (later.t - frame.t) + 2
    assert later.t - frame.t <= elapsed + (t0 - frame.t)
    cam.close()
    watcher = robot.camera()  # not started: reads without asking for frames
    time.sleep(0.1)
    stopped = watcher.latest().seq
    time.sleep(0.2)
    assert watcher.latest().seq == stopped
    watcher.close()


def test_records_reach_the_parent_and_the_record_dir(robot, port):
    t = time.monotonic()
    port.write(oi.drive_direct(7, -7))
    path = pathlib.Path(robot.record_dir) / "drive_receipts.jsonl"

    def arrived():
        lines = path.read_text().splitlines() if path.exists() else []
        seen = any(r[0] >= t and r[1:] == (7, -7) for r in robot.drive_receipts())
        return seen and lines and {"right": 7, "left": -7}.items() <= json.loads(lines[-1]).items()

    # the fake is another process: wait for it (a loaded machine can delay it by seconds), and
    # fail only if the command never arrives
    deadline = time.monotonic() + 10.0
    while not arrived() and time.monotonic() < deadline:
        port.read(0.05)
    assert arrived()
    robot.inject("payload", kg=0.0)  # a fault of this test's own (the fixture is the module's)

    def injected():
        return any(e["kind"] == "payload" and e["t_start"] >= t for e in robot.events())

    deadline = time.monotonic() + 10.0
    while not injected() and time.monotonic() < deadline:
        port.read(0.05)
    assert injected()
    events = robot.events()
    assert all({"kind", "t_start", "t_end"} <= set(e) for e in events)


def test_fault_specs_and_plans():
    plan = fake.plan_faults("all", 30.0, seed=1)
    assert [f.kind for f in plan] == list(fake.FAULT_KINDS)  # payload last
    starts = [f.at_s for f in plan]
    assert starts == sorted(starts) and 0 < starts[0] and starts[-1] < 30.0
    for a, b in itertools.pairwise(plan):
        assert a.at_s + a.duration_s < b.at_s  # never two at once
    stall = next(f for f in plan if f.kind == "stall")
    assert stall.duration_s >= 0.09 + 0.2  # longer than a 3-cycle watchdog
    assert fake.plan_faults("stall,noise", 10.0)[0].kind == "stall"
    assert fake.FaultSpec("noise", 1.0, burst=5).params == {"burst": 5}
    assert fake.FaultSpec("payload", 2.0).params == {"kg": 2.3}
    with pytest.raises(ValueError, match="unknown fault kind 'fire'"):
        fake.plan_faults(["fire"], 10.0)
    with pytest.raises(ValueError, match="too short"):
        fake.plan_faults("all", 2.0)
    with pytest.raises(ValueError, match="takes parameters"):
        fake.FaultSpec("stall", 1.0, burst=3)
    with pytest.raises(ValueError, match="at_s must be a number"):
        fake.FaultSpec("stall", -1.0)
    with pytest.raises(ValueError, match="unknown Create model"):
        fake.spawn("roomba")


def test_the_child_compiles_into_the_callers_cache_and_keeps_one_it_was_given(tmp_path):
    import jax

    given = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path / "callers"))
        env = fake._child_env({"XLA_FLAGS": "--a=1"})
        assert env["JAX_COMPILATION_CACHE_DIR"] == str(tmp_path / "callers")
        assert env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] == "0"
        assert env["XLA_FLAGS"].startswith("--a=1 ") and env["JAX_PLATFORMS"] == "cpu"
        kept = fake._child_env({"JAX_COMPILATION_CACHE_DIR": "/elsewhere"})
        assert kept["JAX_COMPILATION_CACHE_DIR"] == "/elsewhere"
        jax.config.update("jax_compilation_cache_dir", None)
        assert "JAX_COMPILATION_CACHE_DIR" not in fake._child_env({})
    finally:
        jax.config.update("jax_compilation_cache_dir", given)


def test_start_returns_before_the_child_streams_and_cancel_leaves_nothing(tmp_path):
    """`start` returns while the child imports JAX (the caller works beside it); `wait` gives
    the handle once it streams, the same one each time; `cancel` of a start that is not
    wanted ends the child and removes its port directory and shared memory."""
    from multiprocessing import shared_memory

    starting = fake.start("create2", seed=1, camera=False)
    assert starting.port is None and not starting._records.ready.is_set()  # still importing
    handle = starting.wait()
    try:
        assert handle is starting.wait() and starting.port == handle.port
        assert os.path.exists(handle.port)
    finally:
        starting.cancel()  # after it streamed: closes the handle
    assert not os.path.exists(handle.port)

    unwanted = fake.start("create2", seed=2, camera=False)
    assert os.path.isdir(unwanted.tmpdir)
    unwanted.cancel()
    unwanted.cancel()  # idempotent
    assert unwanted._process.poll() is not None  # ended
    assert not os.path.exists(unwanted.tmpdir)
    with pytest.raises(FileNotFoundError):
        shared_memory.SharedMemory(name=unwanted.shm_name)


def test_the_child_keeps_its_world_programs_whole_where_the_caller_keeps_them(
    tmp_path, monkeypatch
):
    """With the caller's store of whole programs (`curio.programs`, passed as
    CURIO_PROGRAMS_DIR), the first child keeps its reset, physics and render programs and the
    next loads them (a load marks the file used) and streams as the first did."""
    from curio.robot import child

    store = tmp_path / "programs"
    monkeypatch.setenv(child.PROGRAMS_DIR, str(store))
    # a persistent cache of their own: a program the session's cache gave back would be kept
    # only by a background compile that a child closed at once may not finish
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax"))
    with fake.spawn("create2", seed=4, camera=False) as first:
        assert os.path.exists(first.port)
    kept = sorted(store.glob("fake-*.program"))
    assert [p.name.split("-")[1] for p in kept] == ["physics", "render", "reset"]
    for path in kept:
        os.utime(path, (0, 0))
    with fake.spawn("create2", seed=5, camera=False) as second:
        p = Port(second.port)
        try:
            p.reset()
            assert len(p.frames_until(3)) >= 3  # it streams
        finally:
            p.close()
    assert all(path.stat().st_mtime > 0 for path in kept)  # loaded, not compiled again
