"""The driver process on the fake Create: the wheels stop whatever happens to the agent.

Every stop is checked where it matters, at the fake's wheels (the Drive Direct commands the
fake received, stamped with the system-wide monotonic clock), by order, not by speed (tests
never assert on wall-clock time): a stop reached the wheels after the fault, nothing drove
after it, an agent hung for 0.5 s was stopped before it came back. The latencies themselves
(about 60–95 ms) are what `metrics.json`, the bench and the soak report.
"""

from __future__ import annotations

import io
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from curio.robot import driver, fake, oi
from tests.helpers import ROOT

AGENT = ROOT / "tests" / "robot" / "driver_agent.py"
MODEL = oi.MODELS["create2"]


@pytest.fixture(scope="module")
def robot():
    with fake.spawn("create2", seed=11, camera=False) as handle:
        yield handle


def first_zero_after(robot, t0):
    for t, right, left in robot.drive_receipts():
        if t >= t0 and right == 0 and left == 0:
            return t
    return None


def moving_after(robot, t0):
    return [(t, r, l) for t, r, l in robot.drive_receipts() if t > t0 and (r or l)]


def wait_until(predicate, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def drive_for(link, seconds, speed=(0.2, -0.2)):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.drive(*speed)
        time.sleep(0.03)


def test_the_driver_loads_no_jax_and_no_opencv():
    code = (
        "import sys, curio.robot.driver; "
        "print(sorted(m for m in ('jax', 'jaxlib', 'cv2', 'flax') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stderr


def test_an_agent_that_stops_commanding_is_latched_by_the_driver(robot):
    with driver.DriverLink(robot.port, MODEL) as link:
        assert wait_until(lambda: link.latest() is not None)
        drive_for(link, 0.3)
        t_last = time.monotonic()
        link.drive(0.2, -0.2)
        assert wait_until(lambda: first_zero_after(robot, t_last) is not None)
        assert wait_until(lambda: [c for t, c in link.stops if t >= t_last])
        t_stop = first_zero_after(robot, t_last)
        # the stop is the latch's (on a loaded machine a late stream frame may stop the wheels
        # first: then the driver's stale-sensor hold has it, and the latch finds them stopped)
        latch = [t for t, c in link.stops if c == "latch" and t >= t_last]
        assert latch or any(c == "stale" and t >= t_last for t, c in link.stops)
        assert all(t - t_last >= driver.LATCH_S for t in latch)  # never before the latch time
        assert not moving_after(robot, t_stop)
        # a fresh command drives again: the latch is no hold for good
        drive_for(link, 0.15)
        assert moving_after(robot, t_stop)


def test_a_command_on_a_frozen_camera_is_held_by_the_driver(robot):
    # the agent's watchdog did not stop it (its thread did not run): the driver sees the
    # camera's newest frame time that comes with each command
    with driver.DriverLink(robot.port, MODEL, camera_stale_s=0.067) as link:
        assert wait_until(lambda: link.latest() is not None)
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            link.drive(0.2, -0.2, camera_t=time.monotonic() - 0.01)
            time.sleep(0.03)
        t_frozen = time.monotonic()
        frame_t = t_frozen - 0.01  # the last frame the camera gave
        end = t_frozen + 0.3
        while time.monotonic() < end:
            link.drive(0.2, -0.2, camera_t=frame_t)
            time.sleep(0.03)
        t_stop = first_zero_after(robot, t_frozen)
        assert t_stop is not None
        assert not moving_after(robot, t_stop)  # commands on the frozen camera drove nothing
        assert "camera" in {c for t, c in link.stops if t >= t_frozen}
        assert "camera" in link.holding and link.drive(0.2, -0.2, camera_t=frame_t) is False
        # the camera is back: a command with a fresh frame drives again
        t_back = time.monotonic()
        end = t_back + 0.2
        while time.monotonic() < end:
            link.drive(0.2, -0.2, camera_t=time.monotonic() - 0.01)
            time.sleep(0.03)
        assert moving_after(robot, t_back)


def test_the_driver_asks_for_priority_and_says_in_one_line_what_it_did_not_get(monkeypatch):
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "setpriority", refuse)
    got, notice = driver.raise_priority(20, -10)
    assert got == "normal"
    assert "SCHED_FIFO 20" in notice and "nice -10" in notice and "\n" not in notice
    niced = []
    monkeypatch.setattr(os, "setpriority", lambda which, who, value: niced.append(value))
    got, notice = driver.raise_priority(20, -10)
    assert got == "nice -10" and niced == [-10]
    assert "SCHED_FIFO 20" in notice and "nice -10 (" not in notice
    assert driver.raise_priority(0, 0) == ("normal", None)  # nothing asked, nothing said


def run_agent(robot, mode, *extra):
    return subprocess.Popen(
        [sys.executable, str(AGENT), robot.port, "create2", mode, "0.4", *extra],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def test_sigkill_of_the_agent_stops_the_wheels_and_the_driver_leaves_the_oi_in_passive(robot):
    agent = run_agent(robot, "kill")
    pid = json.loads(agent.stdout.readline())["driver_pid"]
    json.loads(agent.stdout.readline())  # driving, every 30 ms
    time.sleep(0.1)
    t_kill = time.monotonic()
    os.kill(agent.pid, signal.SIGKILL)  # an out-of-memory kill is this same signal
    agent.wait(5.0)
    assert wait_until(lambda: not os.path.exists(f"/proc/{pid}"))  # the driver exited
    t_stop = first_zero_after(robot, t_kill)
    assert t_stop is not None
    assert not moving_after(robot, t_stop)
    # left in Passive (1), not closed with Stop 173 (0): readable and charging
    later = [mode for t, mode in robot.modes() if t >= t_kill]
    assert later and later[-1] == 1 and 0 not in later


def test_an_agent_hung_with_the_gil_held_is_latched_by_the_driver(robot):
    agent = run_agent(robot, "hang", "0.5")
    out, _ = agent.communicate(timeout=60)
    lines = [json.loads(line) for line in out.splitlines()]
    hang = next(line for line in lines if "hang" in line)
    # the ticker ran before the hang (it would tick ~400 times in the hang's interior with
    # the GIL released), and did not run inside it: the GIL was held
    assert hang["ticks_before"] > 0
    assert hang["ticks_inside"] == 0
    t_stop = first_zero_after(robot, hang["hang"])
    assert t_stop is not None and t_stop < hang["back"]  # stopped while the agent was hung
    stops = next(line for line in lines if "stops" in line)["stops"]
    assert any(cause == "latch" for _, cause in stops)


def test_a_port_outage_sends_the_stop_the_moment_the_port_is_back(robot):
    with driver.DriverLink(robot.port, MODEL) as link:
        assert wait_until(lambda: link.latest() is not None)
        drive_for(link, 0.2)
        robot.inject("disconnect", duration_s=0.3)
        drive_for(link, 0.8)  # the agent goes on commanding throughout
        assert wait_until(lambda: link.outages)
        ((lost, back),) = link.outages
        assert back - lost >= 0.3  # the outage's length is reported
        t_stop = first_zero_after(robot, back)
        assert t_stop is not None
        # the stop is the first thing the wheels got once the port was back
        assert all(t >= t_stop for t, _, _ in moving_after(robot, back))
        # the stop during the outage is the port's, or the stale stream's where that came first:
        # the frames stop at once, and `stale_s` later the stream is stale, while the link sees
        # the port gone only when a read or write fails, which on a loaded machine can be later
        # (or the wheels were already stopped when the port went: the agent's commands, starved
        # on a loaded machine, had let the latch stop them, and a hold that finds the wheels
        # stopped has nothing to stop)
        before = [r for r in robot.drive_receipts() if r[0] <= lost]
        already_stopped = bool(before) and before[-1][1:] == (0, 0)
        assert already_stopped or any(
            c in ("port", "stale") and lost - 0.5 <= t <= back + 0.1 for t, c in link.stops
        ), (link.stops, before[-3:])


def test_after_a_cliff_nothing_drives_again_until_the_operator_acknowledges(robot):
    with driver.DriverLink(robot.port, MODEL) as link:
        assert wait_until(lambda: link.latest() is not None)
        drive_for(link, 0.2)
        robot.inject("cliff", duration_s=0.2)
        drive_for(link, 0.4)
        assert link.safety_hold == "cliff"
        # a reconnect (the cliff is long gone) re-arms nothing: the OI stays in Passive
        robot.inject("disconnect", duration_s=0.2)
        t_reconnect = time.monotonic()
        drive_for(link, 0.8)
        assert link.outages and link.safety_hold == "cliff"
        assert link.drive(0.2, -0.2) is False  # the loop marks such a cycle not carried out
        assert 2 not in [mode for t, mode in robot.modes() if t >= t_reconnect]
        assert not moving_after(robot, t_reconnect)
        # the operator acknowledges: Safe again, and commands reach the wheels
        t_ack = time.monotonic()
        assert link.ack() == "cliff"
        assert wait_until(lambda: link.safety_hold is None)
        drive_for(link, 0.2)
        assert 2 in [mode for t, mode in robot.modes() if t >= t_ack]
        assert moving_after(robot, t_ack)


def test_a_driver_that_dies_is_restarted_and_its_successor_stops_the_wheels_first(robot):
    with driver.DriverLink(robot.port, MODEL) as link:
        assert wait_until(lambda: link.latest() is not None)
        drive_for(link, 0.2)
        first = link.pid
        t_kill = time.monotonic()
        os.kill(first, signal.SIGKILL)
        assert wait_until(lambda: link.restarts == 1 and link.pid != first)
        assert wait_until(lambda: first_zero_after(robot, t_kill) is not None)
        drive_for(link, 0.3)
        assert moving_after(robot, first_zero_after(robot, t_kill))


def test_overruns_and_an_exception_in_the_loop_stop_the_wheels_through_the_driver(robot, tmp_path):
    import jax.numpy as jnp

    from curio import log
    from curio.robot import session
    from curio.robot.loop import Loop, RobotConfig
    from tests.robot.test_loop import _STEP, FakeCamera

    def step(state, obs, cycle):
        if 10 <= int(cycle) < 14:
            time.sleep(0.05)  # four cycles over the 30 ms period: the overrun limit is 3
        if int(cycle) == 30:
            raise RuntimeError("the agent's step failed")
        return _STEP(state, obs, cycle)

    with driver.DriverLink(robot.port, MODEL) as link:
        loop = Loop(
            step=step,
            state=jnp.int32(0),
            link=link,
            camera=FakeCamera(),
            writer=log.Writer(tmp_path / "log", {}, chunk_records=8),
            config=RobotConfig(checkpoint_every_s=0.0),
            model=MODEL,
            err=io.StringIO(),
        )
        loop.wait_ready(5.0)
        with pytest.raises(RuntimeError, match="step failed"):
            loop.run(duration=10.0, install_signals=False)
    assert wait_until(lambda: link._closed)
    holds = list(loop.watchdog.stops)
    got = session.cause_latencies([], robot.drive_receipts(), holds=holds)
    assert set(got) >= {"overrun", "exception"}, holds
    for cause in ("overrun", "exception"):  # a stop reached the wheels after each
        assert all(0 <= ms < math.inf for ms in got[cause]), (cause, got)
