"""`curio robot`'s arguments and exit codes: checked before anything starts, a failed start or a
Ctrl-C leaves nothing behind, a used --out is refused; the command imports no heavy package; and
a second start loads the agent's programs whole."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest

from curio import cli as curio_cli
from curio.robot import session
from tests.helpers import ROOT, run_curio


def test_arguments_are_checked_before_anything_starts(tmp_path, capsys):
    parse = curio_cli.build_parser().parse_args
    args = parse(["robot", "--port", "fake", "--faults", "all"])
    assert (args.model, args.camera, args.faults, args.config, args.agent) == (
        "create2",
        None,
        "all",
        None,  # each agent's own: session.DEFAULT_CONFIGS
        "surprise",
    )
    assert session.DEFAULT_CONFIGS["surprise"] == session.DEFAULT_CONFIG
    assert parse(["robot", "--port", "fake", "--faults", "stall,drop"]).faults == ["stall", "drop"]
    assert parse(["robot", "--port", "fake", "--agent", "rooms"]).agent == "rooms"
    for bad in (
        ["--faults", "fire"],
        ["--duration", "-1"],
        ["--model", "roomba"],
        ["--agent", "seedc"],
    ):
        with pytest.raises(SystemExit):
            parse(["robot", "--port", "fake", *bad])
    assert "unknown fault kind(s) ['fire']" in capsys.readouterr().err
    out = tmp_path / "run"
    for argv, message in [
        (["--port", "/dev/null", "--faults", "stall"], "--faults needs --port fake"),
        (["--port", "/dev/null", "--camera", "fake"], "--camera fake needs --port fake"),
        (["--port", "fake", "--config", str(tmp_path / "no.toml")], "cannot read the config"),
        (["--port", "fake", "--teleop", "--agent", "rooms"], "give --teleop or --agent rooms"),
        (["--port", "fake", "--run", str(tmp_path)], "--run gives seed B's pre-trained networks"),
        (
            ["--port", "fake", "--agent", "rooms", "--run", str(tmp_path)],
            "not a `curio rooms` run directory (it needs config.toml and checkpoints/0",
        ),
    ]:
        code = curio_cli.main(["robot", *argv, "--out", str(out)])
        assert code == 2 and message in capsys.readouterr().err
    assert not (out / "log").exists()  # nothing started, nothing written


def test_the_default_and_shipped_configs_are_found_from_any_directory(tmp_path, monkeypatch):
    # a user outside the clone (or with curio installed from a wheel) has no configs/ of their
    # own: each agent's default, a shipped name and configs/NAME.toml all mean the shipped file
    monkeypatch.chdir(tmp_path)
    seen = []
    monkeypatch.setattr(session, "_prepare_out", lambda out, overwrite: seen.append(out))
    monkeypatch.setattr(session, "_run_prepared", lambda **kw: seen.append(kw["config"]) or 0)
    for config, agent in [
        (None, "surprise"),
        (None, "rooms"),
        ("robot_rooms", "rooms"),
        ("configs/robot_create.toml", "surprise"),
    ]:
        seen.clear()
        code = session.run(port="fake", out=tmp_path / "run", config_path=config, agent=agent)
        assert code == 0 and len(seen) == 2, (config, agent)
        assert seen[1] == session.load_config(ROOT / session.DEFAULT_CONFIGS[agent], agent)


def test_the_run_records_the_text_it_parsed_from_one_read(tmp_path, monkeypatch):
    # the file read twice (parsed, then copied beside the run) could record a config that was
    # not the one run, had it changed between the reads
    path = tmp_path / "mine.toml"
    path.write_text("[robot]\nperiod = 0.05\n")
    reads = []
    real = pathlib.Path.read_text

    def read_text(self, *args, **kwargs):
        reads.append(self)
        text = real(self, *args, **kwargs)
        path.write_text("[robot]\nperiod = 0.02\n")  # changed at once after each read
        return text

    seen = {}
    monkeypatch.setattr(pathlib.Path, "read_text", read_text)
    monkeypatch.setattr(session, "_prepare_out", lambda out, overwrite: None)
    monkeypatch.setattr(session, "_run_prepared", lambda **kw: seen.update(kw) or 0)
    assert session.run(port="fake", out=tmp_path / "run", config_path=path) == 0
    assert reads == [path]
    assert seen["config_text"] == "[robot]\nperiod = 0.05\n" and seen["config"].robot.period == 0.05


def test_out_on_a_file_is_a_clear_error_and_a_failed_start_leaves_nothing(tmp_path, capsys):
    (tmp_path / "file").write_text("mine")
    for out in (tmp_path / "file", tmp_path / "file" / "run"):
        code = curio_cli.main(["robot", "--port", "fake", "--out", str(out), "--duration", "1"])
        assert code == 2 and "is a file, not a directory" in capsys.readouterr().err
    assert (tmp_path / "file").read_text() == "mine"
    # no such camera: the start fails after writing config.toml; it is gone, so a retry runs
    out = tmp_path / "run"
    argv = ["robot", "--port", "/nonexistent/tty", "--camera", str(tmp_path / "no.avi")]
    for _ in range(2):
        code = curio_cli.main([*argv, "--out", str(out), "--quiet"])
        err = capsys.readouterr().err
        assert code == 1 and "cannot open camera" in err and "already holds" not in err
        assert not any(out.iterdir())


def test_ctrl_c_before_the_loop_runs_ends_with_one_line_and_leaves_nothing(
    tmp_path, capsys, monkeypatch
):
    from curio.robot import fake

    started = []
    start = fake.start

    def interrupted(self):  # Ctrl-C while the fake's child starts (or the agent compiles)
        raise KeyboardInterrupt

    def recorded(*args, **kwargs):
        started.append(start(*args, **kwargs))
        return started[-1]

    monkeypatch.setattr(fake, "start", recorded)
    monkeypatch.setattr(fake.Starting, "wait", interrupted)
    out = tmp_path / "run"
    code = curio_cli.main(["robot", "--port", "fake", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 130 and err[-1] == "curio robot: interrupted; the wheels are stopped"
    assert not any("Traceback" in line for line in err)
    assert not any(out.iterdir())  # and a retry is not blocked
    (child,) = started  # its child, started before the interrupt, is ended and its pty gone
    assert child._process.poll() is not None and not os.path.exists(child.tmpdir)


def test_a_used_out_directory_is_refused_and_kept(tmp_path, capsys):
    out = tmp_path / "run"
    (out / "log").mkdir(parents=True)
    (out / "log" / "meta.json").write_text("{}")
    (out / "notes.txt").write_text("mine")
    code = curio_cli.main(["robot", "--port", "fake", "--out", str(out), "--duration", "1"])
    assert code == 2 and "already holds a run (log)" in capsys.readouterr().err
    assert (out / "log" / "meta.json").read_text() == "{}"
    session._prepare_out(out, overwrite=True)  # --overwrite: only what curio robot writes goes
    assert not (out / "log").exists() and (out / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("module", ["curio.cli.robot", "curio.robot.session", "curio.cli"])
def test_the_robot_command_imports_only_the_standard_library_at_its_top(module):
    # the whole parser too: `curio --help` and a bad argument load no JAX, NumPy or OpenCV
    code = (
        f"import sys, {module}, curio.cli; curio.cli.build_parser(); "
        "heavy = [m for m in ('jax', 'numpy', 'cv2', 'serial') if m in sys.modules]; "
        "print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stderr


def test_a_second_start_loads_the_agents_programs_whole_and_drives(tmp_path):
    """With the store of whole programs on (`curio.programs`, as `curio robot` keeps it beside
    its cache), the first start keeps seed A's step, hold and initialisation, and the second
    loads all three (a load marks the file used) and drives as the first did."""
    env = {**os.environ, "CURIO_PROGRAMS": "1"}
    # the suite's persistent cache, so that its programs load; the whole programs then go beside
    # it (`curio.compile_cache`), a store no other test keeps programs in: any robot programs a
    # session before left there (CURIO_TEST_JAX_CACHE_DIR set by hand) are removed first
    env["JAX_COMPILATION_CACHE_DIR"] = os.environ.get("CURIO_TEST_JAX_CACHE_DIR") or str(
        tmp_path / "jax"
    )
    store = pathlib.Path(env["JAX_COMPILATION_CACHE_DIR"]) / "curio-programs"
    for stale in store.glob("robot-*.program"):
        stale.unlink()
    runs = []
    for name in ("first", "second"):
        out = tmp_path / name
        args = ["robot", "--port", "fake", "--duration", "0.5", "--out", out, "--quiet"]
        runs.append(run_curio(args, env=env))
        if name == "first":
            kept = sorted(store.glob("robot-*.program"))
            assert [p.name.split("-")[1] for p in kept] == ["hold", "init", "step"]
            for path in kept:
                os.utime(path, (0, 0))
            inodes = [p.stat().st_ino for p in kept]
        assert json.loads((out / "metrics.json").read_text())["cycles"] > 0
    assert "loaded whole from the store of programs" not in runs[0]
    assert "loaded whole from the store of programs" in runs[1]
    # loaded (a load marks the file used), not compiled and written again (a new file)
    assert all(path.stat().st_mtime > 0 for path in kept)
    assert [p.stat().st_ino for p in kept] == inodes
