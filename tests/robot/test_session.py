"""A robot run (`curio.robot.session`): its config, its stop latencies, and runs on the fake Create.

The end-to-end test runs the real command on the fake Create on a pseudo-terminal with every
fault kind, and checks what metrics.json and the log say happened (never how fast). The
command's arguments are tested in tests/cli/test_robot.py.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from curio.robot import session
from tests.helpers import ROOT, long_form, run_curio, shipped_codegen

CONFIG = ROOT / "configs" / "robot_create.toml"


def test_the_shipped_config_is_seed_as_agent_and_a_30_ms_robot():
    from curio.experiments import surprise

    config = session.load_config(CONFIG)
    pen = surprise.load_config(ROOT / "configs" / "surprise_pen.toml")
    assert config.agent == pen.agent  # the same agent as the simulated experiment
    r = config.robot
    assert (r.period, r.watchdog_cycles, r.overrun_limit) == (0.03, 3, 3)
    assert r.log_chunk_records * r.period <= 1.0  # at most a second lost to a power cut
    assert (r.image_height, r.image_width) == (120, 160)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[world]\nx = 1\n", r"unknown section \[world\]"),
        ("[robot]\nperiod_ms = 30\n", r"robot.period_ms is not a known key"),
        ("[robot]\nperiod = 0.0\n", r"robot.period = 0.0 is out of range \[0.005, 0.1\]"),
        # the safety limits of issue 17 (every stop within 0.5 s), which no config lifts
        ("[robot]\nperiod = 0.5\n", r"robot.period = 0.5 is out of range \[0.005, 0.1\]"),
        ("[robot]\nwatchdog_cycles = 100\n", r"robot.watchdog_cycles = 100 is out of range"),
        ("[robot]\noverrun_limit = 10000\n", r"robot.overrun_limit = 10000 is out of range"),
        ("[robot]\nperiod = 0.1\nwatchdog_cycles = 6\n", r"robot.watchdog_cycles = 6 at robot"),
        ("[robot]\nperiod = 0.1\noverrun_limit = 8\n", r"robot.overrun_limit · robot.period"),
        ("[robot]\nlatch_s = 2.0\n", r"robot.latch_s = 2.0 is out of range \[0.02, 0.5\]"),
        ("[robot]\ncamera_stale_s = 1.0\n", r"robot.camera_stale_s = 1.0 is out of range"),
        ("[robot]\nrestop_interval = 10.0\n", r"robot.restop_interval = 10.0 is out of range"),
        ("[robot]\nwatchdog_cycles = 2.5\n", r"robot.watchdog_cycles must be an integer"),
        ("[robot]\nperiod = true\n", r"robot.period must be a number"),
        (
            "[robot]\nperiod = 0.005\nwatchdog_poll = 0.008\n",
            r"watchdog_poll = 0.008 must be short",
        ),
        ("[agent]\nlam = 1.5\n", r"agent.lam = 1.5 is out of range \[0.0, 1.0\]"),
        ("[agent]\nunsigned_surprise = 1\n", r"agent.unsigned_surprise must be true or false"),
        ("[robot\n", r"cannot read the config"),
    ],
)
def test_a_bad_config_names_the_file_and_the_key(tmp_path, text, message):
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as err:
        session.load_config(path)
    assert str(path) in str(err.value)


def test_stop_latency_is_from_each_stalls_start_to_the_next_zero_drive():
    events = [
        {"kind": "noise", "t_start": 1.0, "t_end": 1.1},
        {"kind": "stall", "t_start": 2.0, "t_end": 2.3},
        {"kind": "stall", "t_start": 5.0, "t_end": 5.3},
    ]
    receipts = [(1.9, 0, 0), (2.05, 200, 200), (2.095, 0, 0), (2.2, 0, 0), (5.04, 0, 0)]
    np.testing.assert_allclose(session.stop_latencies(events, receipts), [95.0, 40.0])
    assert session.stop_latencies(events[:2], [(1.0, 0, 0)]) == [math.inf]
    assert session.stop_latencies(events[:1], receipts) == []


def test_end_to_end_on_the_fake_create_with_every_fault(tmp_path):
    out = tmp_path / "run"
    duration = float(os.environ.get("CURIO_ROBOT_E2E_S", "13"))
    command = [
        sys.executable,
        "-m",
        "curio.cli",
        "robot",
        "--port",
        "fake",
        "--camera",
        "fake",
        "--faults",
        "all",
        "--duration",
        str(duration),
        "--out",
        str(out),
    ]
    # compiled as `curio` compiles: its logged δ is checked bit for bit against a replay's below
    env = shipped_codegen()
    proc = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-4000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert tuple(metrics) == session.METRIC_KEYS
    assert set(metrics["faults_injected"]) == set(session.FAULT_KINDS)
    assert metrics["cycles"] > 0 and metrics["log_records"] == metrics["cycles"]
    assert metrics["reconnects"] >= 1 and metrics["stale_stops"] >= 1
    assert metrics["parse_errors"] >= 1  # noise, bad checksums and dropped bytes were seen
    assert isinstance(metrics["max_stop_latency_ms"], float)
    # a stop reached the fake's wheels after every fault the run met (how soon, about 30–95 ms
    # unloaded, is the bench's and the soak's to report: tests never assert on wall-clock time)
    stops = metrics["stop_latency_ms"]
    assert {"stale_sensors", "port_outage", "dead_camera", "agent_hang"} <= set(stops), stops
    for cause, s in stops.items():
        assert s["count"] >= 1 and s["never_stopped"] == 0, (cause, s)
        assert s["max"] is not None and s["max"] >= 0, (cause, s)
    # the injected disconnect (0.5 s) is among them; a write that timed out on a loaded machine
    # also drops and reopens the port, a short outage of its own
    assert max(metrics["port_outages_ms"]) >= 500
    # a reconnect's Start is no drop to Passive: nothing held the wheels for the operator
    assert metrics["safety_hold"] is None and metrics["safety_holds"] == []
    assert metrics["log_lost"]["appended"] == metrics["log_lost"]["read_back"]
    assert metrics["log_lost"]["gaps"] == [] and metrics["driver_restarts"] == 0
    for key in ("cycle_period_ms", "compute_ms"):
        assert set(metrics[key]) == {"p50", "p99", "max"}
        assert 0 < metrics[key]["p50"] <= metrics[key]["p99"] <= metrics[key]["max"]

    from curio import log

    got = log.read(out / "log")
    assert got.skipped_chunks == []
    np.testing.assert_array_equal(got.records["cycle"], np.arange(metrics["cycles"]))
    assert got.meta["model"] == "create2" and got.meta["gvf_names"] == ["rotation", "forward"]
    assert got.meta["feature_groups"] == {"trace": [16, 1], "pixels": [1600, 100]}
    assert session.parse_config(got.meta["config_text"]) == session.load_config(
        CONFIG
    )  # for replay
    assert got.records["x/pixels"].shape == (metrics["cycles"], 100)
    assert got.records["z"].shape == (metrics["cycles"], 2)
    assert got.records["stopped"].any()  # the stall and the disconnect held the wheels
    # the agent drove between the faults: commands other than (0, 0) went out
    sent = got.records["command"][~got.records["stopped"]]
    assert np.any(sent != 0)
    assert (out / "checkpoints").is_dir() and any((out / "checkpoints").iterdir())

    # the agent learned each cycle the watchdog or the driver held as the stop the wheels did
    # (μ = 1), or skipped it where the port was down and nothing reached them; a replay learns
    # the same: the replayed δ is the logged δ, every fault notwithstanding
    from curio.core import behavior
    from curio.experiments import replay

    tr = replay.load_transitions(out / "log")
    held = np.flatnonzero(got.records["stopped"][:-1])  # row c + 1 is cycle c (initial.json)
    assert len(held) > 0 and tr.skipped <= len(held)
    learned = held[np.isfinite(tr.mu[held + 1])]
    assert len(learned) > 0  # the stall and the dead camera held a connected port
    np.testing.assert_array_equal(tr.action[learned + 1], behavior.STOP)
    np.testing.assert_array_equal(tr.mu[learned + 1], 1.0)
    # `curio replay`, compiled as the robot's run was (in this process the suite's emitters
    # would round its separate program differently by an ulp)
    figures = tmp_path / "replay.json"
    command = [sys.executable, "-m", "curio.cli", "replay", str(out / "log"), "--engine", "exact"]
    command += ["--json", str(figures)]
    replayed = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, env=env)
    assert replayed.returncode == 0, replayed.stderr[-4000:]
    result = json.loads(figures.read_text())
    assert result["skipped"] == tr.skipped and result["transitions"] > 0
    assert result["max_delta_error"] == 0.0


def test_a_wheel_drop_holds_the_wheels_until_the_operator_acknowledges(tmp_path):
    out = tmp_path / "run"
    command = [sys.executable, "-m", "curio.cli", "robot", "--port", "fake", "--faults"]
    command += ["wheel_drop", "--duration", "4", "--out", str(out), "--quiet"]
    # compiled as curio compiles, as the end-to-end test's robot is: the same programs, which the
    # second of the two to run loads from the suite's cache
    env = shipped_codegen()
    proc = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    lines = []
    try:
        for line in proc.stderr:
            lines.append(line)
            if "the wheels are held after a wheel_drop" in line:
                time.sleep(0.4)  # the robot back on the floor (the fault lasts 0.2 s)
                os.kill(proc.pid, signal.SIGUSR1)  # the operator acknowledges
                break
        lines += proc.stderr.read().splitlines(keepends=True)
        proc.wait(300)
    finally:
        if proc.poll() is None:
            proc.kill()
    stderr = "".join(lines)
    assert proc.returncode == 0, stderr[-4000:]
    assert "dropped from safe to passive (wheel_drop)" in stderr
    assert "1 drops to Passive" in stderr
    assert "the operator acknowledged the wheel_drop hold; re-arming" in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert [h["cause"] for h in metrics["safety_holds"]] == ["wheel_drop"]
    assert metrics["acks"] == 1 and metrics["safety_hold"] is None
    assert metrics["faults_injected"] == {"wheel_drop": 1}
    from curio import log

    records = log.read(out / "log").records
    assert records["passive_drop"].sum() == 1
    first = np.flatnonzero(records["passive_drop"])[0]
    held = np.flatnonzero(records["safety_hold"])
    assert held[0] == first  # the drop is the cycle the driver's hold begins
    # the driver decides from the newest frame, so the agent's frame of that same cycle may be
    # an older one: the wheel drop and Passive are in the frames logged during the hold
    assert records["wheel_drop"][held].any() and (records["sensors/oi_mode"][held] == 1).any()
    codes = log.read(out / "log").meta["safety_hold_codes"]
    assert {codes[c] for c in records["safety_hold"][held]} == {"wheel_drop"}  # the cause
    # no command reached the wheels while held (the first held cycle may have sent one as the
    # hold began), and after the acknowledgement commands drove again in Safe
    assert len(held) > 1 and records["stopped"][held[1:]].all()
    after = np.arange(held[-1] + 1, len(records["cycle"]))
    assert len(after) and not records["stopped"][after].all()
    assert (records["sensors/oi_mode"][after] == 2).any()


def _rooms_run(path):
    """A `curio rooms` run directory as `curio rooms` writes it: config.toml, and checkpoints step
    0 with the pre-trained networks (small ones here, drawn, not trained)."""
    import jax

    from curio.agents.checkpoint import Checkpointer
    from curio.agents.rooms import RoomsAgent, RoomsAgentConfig
    from curio.models.learner import LearnerConfig

    path.mkdir()
    (path / "config.toml").write_text(
        "seed = 3\n[world]\nspeed_step = 0.05\nmax_speed = 0.5\n"
        '[learner]\ncode_size = 8\nmembers = 1\nreward = "error"\n'
    )
    agent = RoomsAgent(RoomsAgentConfig(), LearnerConfig(code_size=8, members=1))
    state = agent.init(jax.random.PRNGKey(3), {"image": np.zeros((64, 64, 1), np.uint8)})
    with Checkpointer(path / "checkpoints", max_to_keep=None) as ckpt:
        ckpt.save(0, {"model": state.learner.model, "q": state.learner.q})
    return agent, state


def test_seed_bs_agent_drives_the_fake_create_in_the_rooms_and_learns_beside_the_loop(tmp_path):
    agent, pretrained = _rooms_run(tmp_path / "rooms")
    config = tmp_path / "robot_rooms.toml"
    # the shipped config with a replay that fills and updates that come within a few seconds
    config.write_text(
        (ROOT / "configs" / "robot_rooms.toml")
        .read_text()
        .replace("decisions_per_update = 20", "decisions_per_update = 2")
        .replace("min_memories = 32", "min_memories = 2")
        .replace("batch = 32 ", "batch = 4 ")
    )
    out = tmp_path / "run"
    duration = os.environ.get("CURIO_ROBOT_ROOMS_E2E_S", "5")
    command = [sys.executable, "-m", "curio.cli", "robot", "--port", "fake", "--agent", "rooms"]
    command += ["--run", str(tmp_path / "rooms"), "--config", str(config)]
    command += ["--duration", duration, "--out", str(out), "--quiet"]
    proc = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=400)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "seed B's agent with the networks pre-trained in" in proc.stderr
    assert "rooms entered:" in proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert tuple(metrics)[: len(session.METRIC_KEYS)] == session.METRIC_KEYS
    assert metrics["cycles"] > 0 and metrics["log_records"] == metrics["cycles"]
    assert metrics["learner"]["error"] is None
    assert isinstance(metrics["rooms_entered"], int)
    assert metrics["rooms_entered"] == len(set(metrics["rooms"])) <= 6
    for part in ("decisions", "others"):
        assert set(metrics["act_ms"][part]) == {"p50", "p99", "max"}

    from curio import log
    from curio.experiments.rooms import load_demonstrations

    got = log.read(out / "log")
    r = got.records
    assert got.meta["agent"] == "rooms" and got.meta["run"] == str(tmp_path / "rooms")
    decision = r["decision"].astype(bool)
    assert metrics["decisions"] == decision.sum() > 0
    assert np.all(np.diff(np.flatnonzero(decision)) >= 4)  # a decision every 4 cycles
    # the commands are the agent's speeds: on the action grid, kept between decisions
    sent = r["command"][~r["stopped"]]
    np.testing.assert_allclose(sent, np.round(sent / 0.05) * 0.05, atol=1e-6)
    # every decision went to demo/: its 64×64 grey frame, the speeds before it, the action
    # chosen, and the executed action and reward of the transition that ended there
    demo = log.read(out / "demo").records
    assert metrics["learner"]["dropped"] == 0 and len(demo["decision"]) == decision.sum()
    np.testing.assert_array_equal(demo["cycle"], r["cycle"][decision])
    assert demo["image"].shape[1:] == (64, 64, 1) and demo["image"].dtype == np.uint8
    np.testing.assert_array_equal(demo["learned_action"], r["learned_action"][decision])
    np.testing.assert_array_equal(demo["reward"], r["reward"][decision])
    # the first decision chose by the pre-trained Q-network of the --run (ε-greedy's greedy
    # draw aside): its Q values are that network's on the first frame, at rest
    q = agent.learner.q_values(pretrained.learner.q, demo["image"][:1], np.zeros((1, 2)))
    np.testing.assert_allclose(r["q"][decision][0], np.asarray(q)[0], rtol=1e-4, atol=1e-5)
    # a held transition is learned as what the wheels did, or skipped; `curio rooms` reads
    # demo/ with those executed actions as [demo] files
    learned = demo["learned_action"][1:]
    if (learned >= 0).any():
        batch = load_demonstrations(out / "demo")
        np.testing.assert_array_equal(batch.action, learned[learned >= 0])
    # `curio replay` says what such a log is instead of failing on its missing GVFs
    replayed = subprocess.run(
        [sys.executable, "-m", "curio.cli", "replay", str(out / "log")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert replayed.returncode == 2 and "a log of seed B's agent" in replayed.stderr


class _Terminal:
    def __init__(self, tty):
        self.tty, self.text = tty, ""

    def isatty(self):
        return self.tty

    def write(self, text):
        self.text += text

    def flush(self):
        pass


@long_form
def test_seed_bs_step_and_hold_load_whole_on_a_second_start(tmp_path):
    """Seed B's kept programs (`curio.programs.Kept` around `RoomsAgent.cycle` and its hold):
    the first start keeps them in a store of its own, the second loads both and drives.
    tests/cli/test_robot.py holds seed A's the same way in the short suite."""
    _rooms_run(tmp_path / "rooms")
    env = {**os.environ, "CURIO_PROGRAMS": "1", "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax")}
    args = ["robot", "--port", "fake", "--agent", "rooms", "--run", tmp_path / "rooms"]
    args += ["--duration", "1", "--quiet"]
    stderr = [
        run_curio([*args, "--out", tmp_path / n], env=env, timeout=400) for n in ("first", "second")
    ]
    kept = sorted((tmp_path / "jax" / "curio-programs").glob("robot-rooms-*.program"))
    assert [p.name.split("-")[2] for p in kept] == ["hold", "step"]
    assert "loaded whole from the store of programs" not in stderr[0]
    assert "loaded whole from the store of programs" in stderr[1]
    assert json.loads((tmp_path / "second" / "metrics.json").read_text())["cycles"] > 0


def test_the_live_view_redraws_a_line_on_a_terminal_and_prints_lines_otherwise():
    from curio.robot import view as view_module
    from curio.robot.view import View

    snap = {
        "cycle": 7,
        "period_ms": {"p50": 30.0, "p99": 31.0, "max": 32.0},
        "compute_ms": {"p50": None, "p99": None, "max": None},
        "z": [0.5, 1.5],
        "policy": -1,
        "stale_stops": 2,
        "overruns": 1,
        "parse_errors": 9,
        "reconnects": 1,
        "holding": ["stale"],
    }
    term = _Terminal(True)
    view = View(lambda: snap, ["rotation", "forward"], stream=term, interval=0.01).start()
    while view.lines < 3:
        pass
    view.close()
    assert term.text.startswith("\r\x1b[K") and term.text.endswith("\n")
    assert term.text.count("\n") == 1  # one line, redrawn in place
    last = term.text.split("\r\x1b[K")[-1]
    assert last.startswith("WHEELS HELD: stale | cycle      7")
    line = view_module.format_line(snap, ["rotation", "forward"], [])
    for part in ("p99  31.0", "Z rotation 0.500 forward 1.500", "non-reactive", "parse errors 9"):
        assert part in line
    plain = _Terminal(False)
    view = View(lambda: snap, stream=plain)
    assert view.interval == 5.0
    view.draw()
    view.draw()
    assert plain.text.count("\n") == 2 and "\r" not in plain.text
