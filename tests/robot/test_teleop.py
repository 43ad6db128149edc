"""`curio robot --teleop`: the keyboard agent's step, its frames, the recording, and a drive of the
fake Create whose recording `curio rooms` reads as demonstrations."""

from __future__ import annotations

import json
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from curio import log
from curio.agents import keyboard
from curio.experiments import rooms
from curio.robot import session, teleop
from tests.helpers import ROOT


def test_the_keyboard_drives_with_the_rooms_worlds_numbers():
    world = rooms.load_config(ROOT / "configs" / "curious_rooms.toml").world
    t = keyboard.TeleopConfig()
    assert t.decision_cycles == world.action_repeat
    assert (t.speed_step, t.max_speed) == (world.speed_step, world.max_speed)
    with pytest.raises(ValueError, match="decision_cycles"):
        keyboard.TeleopConfig(decision_cycles=0)
    with pytest.raises(ValueError, match="speed_step"):
        keyboard.TeleopConfig(speed_step=0.6)


def test_a_key_changes_one_wheel_at_the_next_decision_only():
    step = jax.jit(keyboard.make_step(keyboard.TeleopConfig(decision_cycles=3)))
    state, obs, key = keyboard.init(), {}, jax.random.PRNGKey(0)

    def cycle(state, pending=None):
        if pending is not None:  # what the key thread posts between two cycles
            state = state._replace(pending=jnp.int32(pending))
        state, command, info = step(state, obs, key)
        return state, np.asarray(command).tolist(), jax.device_get(info)

    state, command, info = cycle(state)  # the first cycle is a decision, with no key
    assert bool(info.decision) and int(info.action) == -1 and command == [0.0, 0.0]
    state, command, info = cycle(state, pending=0)  # left up, pressed between decisions
    assert not bool(info.decision) and command == [0.0, 0.0]
    state, command, info = cycle(state)
    assert not bool(info.decision)
    state, command, info = cycle(state)  # the decision: the key is taken, once
    assert bool(info.decision) and int(info.action) == 0
    assert info.speeds.tolist() == [0.0, 0.0] and command == pytest.approx([0.05, 0.0])
    for _ in range(3):
        state, command, info = cycle(state)
    assert int(info.action) == -1 and command == pytest.approx([0.05, 0.0])  # speeds kept

    # the watchdog held the wheels: the next decision says so, and the one after does not
    state = keyboard.not_taken(state)
    for _ in range(3):
        state, command, info = cycle(state, pending=2 if _ == 0 else None)
    assert bool(info.decision) and bool(info.held) and int(info.action) == 2
    assert command == pytest.approx([0.05, 0.05])
    for _ in range(3):
        state, command, info = cycle(state, pending=keyboard.STOP if _ == 0 else None)
    assert bool(info.decision) and not bool(info.held)
    assert int(info.action) == -1 and command == [0.0, 0.0]  # space stopped both wheels


def test_frames_become_seed_bs_grey_input():
    rgb = np.zeros((120, 160, 3), np.uint8)
    rgb[..., 0] = 100  # red only: Rec. 601 weighs it 0.299
    g = teleop.grey(rgb)
    assert g.shape == (64, 64, 1) and g.dtype == np.uint8
    np.testing.assert_array_equal(g, 30)
    same = np.arange(64 * 64, dtype=np.uint8).reshape(64, 64, 1)
    assert teleop.grey(same) is same


def _write_recording(directory, rows):
    with log.Writer(directory, {"mode": "teleop"}, chunk_records=2) as w:
        for decision, speeds, action, held in rows:
            w.append(
                {
                    "decision": np.int64(decision),
                    "cycle": np.int64(4 * decision),
                    "image": np.full((64, 64, 1), decision, np.uint8),
                    "speeds": np.asarray(speeds, np.float32),
                    "action": np.int32(action),
                    "held": np.bool_(held),
                }
            )


def test_a_robot_recording_reads_as_the_transitions_a_key_made(tmp_path):
    rows = [
        (0, [0.0, 0.0], 0, False),  # → 1: left up, kept
        (1, [0.05, 0.0], -1, False),  # no key: not a demonstration
        (2, [0.05, 0.0], 2, False),  # → 3: right up, but the wheels were held before 3
        (3, [0.05, 0.05], 2, True),  # → 4: right up, kept
        (4, [0.05, 0.1], 1, False),  # → 6: a decision lost in between
        (6, [0.0, 0.1], 3, False),  # → 7: the speeds at 7 are not what right down gives (a stop)
        (7, [0.0, 0.0], 1, False),  # → 8: left down, kept
        (8, [-0.05, 0.0], 0, False),  # the last: no successor
    ]
    _write_recording(tmp_path / "demo", rows)
    batch = rooms.load_demonstrations(tmp_path / "demo")
    assert batch.action.tolist() == [0, 2, 1]
    assert batch.image[:, 0, 0, 0].tolist() == [0, 3, 7]
    assert batch.next_image[:, 0, 0, 0].tolist() == [1, 4, 8]
    np.testing.assert_allclose(batch.speeds, [[0, 0], [0.05, 0.05], [0, 0]])
    np.testing.assert_allclose(batch.next_speeds, [[0.05, 0], [0.05, 0.1], [-0.05, 0]])


def test_a_log_that_is_not_a_recording_or_holds_no_transition_is_refused(tmp_path):
    with log.Writer(tmp_path / "agent", {"model": "create2"}) as w:
        w.append({"cycle": np.int64(0), "z": np.zeros(2, np.float32)})
    with pytest.raises(ValueError, match=r"not a tele-operation recording \(no decision, image"):
        rooms.load_demonstrations(tmp_path / "agent")
    _write_recording(tmp_path / "idle", [(0, [0, 0], -1, False), (1, [0, 0], -1, False)])
    with pytest.raises(ValueError, match="no transition in 2 decisions"):
        rooms.load_demonstrations(tmp_path / "idle")


def test_driving_the_fake_create_records_demonstrations_for_the_rooms(tmp_path):
    presses = "qeqeqe" + " " + "qqee" + "a"

    def keys():  # a person pressing a key every 0.2 s, slower than a decision (0.12 s)
        for ch in presses:
            time.sleep(0.2)
            yield ch

    out = tmp_path / "drive"
    code = session.run(
        port="fake", camera="fake", duration=4.0, out=out, teleop=True, keys=keys(), view=False
    )
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["cycles"] > 0 and metrics["log_records"] == metrics["cycles"]
    recorded = log.read(out / "demo")
    assert recorded.meta["mode"] == "teleop" and recorded.skipped_chunks == []
    r = recorded.records
    # a decision every 4 cycles, from the first
    np.testing.assert_array_equal(r["cycle"], 4 * np.arange(len(r["cycle"])))
    assert metrics["demo_decisions"] == len(r["cycle"]) == -(-metrics["cycles"] // 4)
    pressed = [keyboard.KEYS[c] for c in presses if c in keyboard.KEYS]
    taken = r["action"][r["action"] >= 0].tolist()
    assert metrics["demo_key_decisions"] == len(taken) >= len(pressed) // 2
    it = iter(pressed)  # in order; under load a key can be overtaken by the next
    assert all(any(a == b for b in it) for a in taken)
    # the main log holds the commands the wheels were sent: the recorded speeds
    main = log.read(out / "log").records
    at = r["cycle"][1:]
    sent = main["command"][at - 1][~main["stopped"][at - 1]]
    np.testing.assert_allclose(sent, r["speeds"][1:][~main["stopped"][at - 1]], atol=1e-3)
    # the robot turned, so what the camera saw changed; and `curio rooms` can learn from it
    assert len({frame.tobytes() for frame in r["image"]}) > 1
    batch = rooms.load_demonstrations(out / "demo")
    assert len(batch.action) >= 1 and batch.image.shape[1:] == (64, 64, 1)


def test_keys_come_raw_from_a_terminal_and_its_echo_is_back_when_the_process_ends():
    import os
    import pty
    import subprocess
    import sys
    import termios

    master, slave = pty.openpty()
    # as in a run: the key thread is still blocked reading the terminal when the process ends
    code = (
        "import time\n"
        "from curio.robot import teleop\n"
        "class Loop:\n"
        "    posted = []\n"
        "    def post(self, update): self.posted.append(update)\n"
        "    def request_stop(self): pass\n"
        "loop = Loop()\n"
        "teleop.start_keys(loop)\n"
        "while len(loop.posted) < 2: time.sleep(0.01)\n"
        "print(len(loop.posted), flush=True)\n"
    )
    child = subprocess.Popen(
        [sys.executable, "-c", code], stdin=slave, stdout=subprocess.PIPE, cwd=ROOT
    )
    try:
        deadline = time.monotonic() + 60
        while termios.tcgetattr(slave)[3] & termios.ICANON:  # until the child reads raw
            assert child.poll() is None and time.monotonic() < deadline
            time.sleep(0.01)
        os.write(master, b"zQe")
        out, _ = child.communicate(timeout=60)
    finally:
        child.kill()
    assert out.decode().strip() == "2"  # Q and e, without Enter; "z" is no key
    assert termios.tcgetattr(slave)[3] & termios.ECHO  # echo restored at exit
    assert termios.tcgetattr(slave)[3] & termios.ICANON
    os.close(master)
    os.close(slave)


def test_teleop_without_a_terminal_is_refused_before_anything_starts(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "drive"
    command = [sys.executable, "-m", "curio.cli", "robot", "--port", "fake", "--teleop"]
    proc = subprocess.run(
        [*command, "--out", str(out)], stdin=subprocess.DEVNULL, capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert "--teleop reads keys from a terminal, and stdin is not one" in proc.stderr
    assert not out.exists()
