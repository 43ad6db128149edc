"""Finding a config file: a path, a shipped config's name, or the docs' `configs/NAME.toml`."""

from __future__ import annotations

import pathlib
import subprocess
import sys

import pytest

from curio import cli
from curio.config import SHIPPED, find_config, parse_toml, read_toml, shipped_configs
from tests.helpers import ROOT


def test_the_shipped_configs_are_in_the_package_and_configs_links_to_them():
    assert SHIPPED == ROOT / "curio" / "configs"
    assert shipped_configs() == ["curious_rooms", "robot_create", "robot_rooms", "surprise_pen"]
    assert (ROOT / "configs").resolve() == SHIPPED  # configs/NAME.toml in the repository


def test_every_reader_refuses_a_file_it_cannot_read_with_the_same_message(tmp_path):
    assert read_toml(SHIPPED / "surprise_pen.toml")["agent"]  # a shipped file reads
    assert parse_toml("[a]\nb = 1\n") == {"a": {"b": 1}}
    (tmp_path / "bad.toml").write_text("[agent\n")
    (tmp_path / "latin1.toml").write_bytes(b"# caf\xe9\n")
    for path in (
        tmp_path / "bad.toml",
        tmp_path / "missing.toml",
        tmp_path,
        tmp_path / "latin1.toml",
    ):
        with pytest.raises(ValueError, match=rf"^{path}: cannot read the config: "):
            read_toml(path)
    with pytest.raises(ValueError, match=r"^log\.meta: cannot read the config: .*line 1"):
        parse_toml("[agent\n", "log.meta")


@pytest.mark.parametrize("text", ["surprise_pen", "surprise_pen.toml", "configs/surprise_pen.toml"])
def test_a_name_finds_the_shipped_file_from_any_directory(text, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert find_config(text) == SHIPPED / "surprise_pen.toml"


def test_an_existing_file_wins_over_a_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "surprise_pen.toml").write_text("[run]\n")
    assert find_config("surprise_pen.toml") == pathlib.Path("surprise_pen.toml")
    assert find_config(tmp_path / "surprise_pen.toml") == tmp_path / "surprise_pen.toml"
    mine = tmp_path / "configs" / "surprise_pen.toml"
    mine.parent.mkdir()
    mine.write_text("[run]\n")
    assert find_config("configs/surprise_pen.toml") == pathlib.Path("configs/surprise_pen.toml")


@pytest.mark.parametrize("text", ["surprise", "other/surprise_pen.toml", "surprise_pen.json"])
def test_an_unknown_config_lists_the_shipped_ones(text, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(
        ValueError, match="shipped: curious_rooms, robot_create, robot_rooms, surprise_pen"
    ):
        find_config(text)


def test_the_command_resolves_config_names_and_says_what_is_shipped(capsys):
    assert cli.main(["surprise", "--config", "surprise"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("curio surprise: cannot read the config 'surprise'")
    assert "surprise_pen" in err and len(err.strip().splitlines()) == 1


def test_without_brax_the_worlds_step_and_join_brax_once_it_is_imported():
    # the worlds are pure JAX (curio.envs.base has brax's Env and State): brax is for brax's
    # own trainers, whose wrappers say what to install. Imported later, brax finds the worlds
    # in its registry and takes them as its Envs, and MJX's Warp lines stay unprinted
    code = (
        "import sys; sys.modules['brax'] = None\n"  # as if brax were not installed
        "import jax, jax.numpy as jnp\n"
        "from curio import envs\n"
        "env = envs.Rooms(fixed_start=True)\n"
        "state = jax.jit(env.reset)(jax.random.PRNGKey(0))\n"
        "state = jax.jit(env.step)(state, jnp.array([0.2, 0.2]))\n"
        "print('stepped', state.obs['image'].shape, float(state.obs['distance']) > 0)\n"
        "try:\n    import curio.envs.wrappers\nexcept ModuleNotFoundError as err:\n"
        "    print('wrappers:', err.name, err)\n"
        "del sys.modules['brax']\n"  # now brax is installed
        "import brax.envs\n"
        "print(type(brax.envs.get_environment('curio_rooms')).__name__,\n"
        "      isinstance(envs.Pen(), brax.envs.Env))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines() == [
        "stepped (64, 64, 1) True",
        "wrappers: brax curio.envs.wrappers (curio's worlds for brax's trainers) needs brax, "
        "a dependency of curio-robot: pip install curio-robot, or pip install 'brax>=0.14,<0.15'",
        "Rooms True",
    ]
