"""The wheel a user installs: built from this tree, installed alone into a fresh venv, and run
from another directory, with the shipped configs found inside the installed package.

Minutes (it installs jax, brax and the rest from the package index or pip's cache), so it runs
with CURIO_SLOW=1: `CURIO_SLOW=1 .venv/bin/python -m pytest -q tests/test_wheel.py`.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import zipfile

import pytest

import curio
from tests.helpers import ROOT

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not os.environ.get("CURIO_SLOW"), reason="set CURIO_SLOW=1 (minutes)"),
]

# the demo's short form: the shipped config with every phase cut to a few hundred steps
SHORT = {
    "nonreactive_minutes": 0.1,
    "curious_minutes": 0.05,
    "payload_minutes": 0.1,
    "surprise_from_minutes": 0.05,  # before the curious phase, as load_config requires
}


def _run(*args, cwd, timeout=900):
    out = subprocess.run(
        [str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )
    assert out.returncode == 0, f"{args}:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out


def test_the_wheel_installs_alone_and_runs_the_demo_from_another_directory(tmp_path):
    dist = tmp_path / "dist"
    _run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", dist, ROOT, cwd=tmp_path)
    (wheel,) = dist.glob("curio_robot-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ("surprise_pen", "curious_rooms", "robot_create"):
        assert f"curio/configs/{name}.toml" in names
    assert "curio/py.typed" in names

    venv = tmp_path / "venv"
    _run(sys.executable, "-m", "venv", venv, cwd=tmp_path)
    _run(venv / "bin" / "python", "-m", "pip", "install", wheel, cwd=tmp_path)  # no extras

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    version = _run(venv / "bin" / "curio", "--version", cwd=elsewhere).stdout
    assert version.split()[:2] == ["curio", curio.__version__]
    found = _run(
        venv / "bin" / "python",
        "-c",
        "from curio.config import find_config; print(find_config('surprise_pen'))",
        cwd=elsewhere,
    ).stdout.strip()
    shipped = pathlib.Path(found)
    assert shipped.is_file() and venv in shipped.parents  # the installed copy, not this tree

    lines = []
    for line in shipped.read_text().splitlines():
        key = line.split("=")[0].strip()
        lines.append(f"{key} = {SHORT[key]}" if key in SHORT else line)
    (elsewhere / "short.toml").write_text("\n".join(lines) + "\n")
    run = _run(
        venv / "bin" / "curio",
        "surprise",
        "--config",
        "short.toml",
        "--seeds",
        "2",
        cwd=elsewhere,
    )
    assert "steps_to_relearn" in run.stdout
    out = elsewhere / "runs" / "surprise"
    for name in ("metrics.json", "figure2.png", "figure3.png", "timeseries.npz"):
        assert (out / name).is_file(), name
