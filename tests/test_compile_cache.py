"""The command's persistent compilation cache: where it lives, how it is switched off, and that a
second process loads what the first compiled."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

from curio import compile_cache


def test_the_cache_directory_follows_the_environment(tmp_path):
    assert compile_cache.cache_dir({"CURIO_JAX_CACHE_DIR": str(tmp_path)}) == tmp_path
    assert compile_cache.cache_dir({"XDG_CACHE_HOME": "/x"}) == pathlib.Path("/x/curio/jax")
    assert compile_cache.cache_dir({}) == pathlib.Path.home() / ".cache" / "curio" / "jax"


def test_switched_off_by_flag_or_environment_and_an_existing_choice_is_kept(tmp_path):
    env = {"CURIO_JAX_CACHE_DIR": str(tmp_path / "c")}
    assert compile_cache.enable(disabled=True, environ=env) is None
    assert compile_cache.enable(environ={**env, "CURIO_JAX_CACHE": "0"}) is None
    given = {**env, "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "given")}
    assert compile_cache.enable(environ=given) == tmp_path / "given"
    assert not (tmp_path / "c").exists()  # nothing created for a cache not used


def test_a_second_process_loads_what_the_first_compiled(tmp_path):
    code = (
        "import jax, jax.numpy as jnp\n"
        "from curio import compile_cache\n"
        "print(compile_cache.enable())\n"
        "f = jax.jit(lambda x: jnp.sin(x) * 3 + jnp.cos(x) ** 2)\n"
        "print(float(f(jnp.float32(0.5))))\n"
    )
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("JAX_COMPILATION_CACHE") and not k.startswith("JAX_PERSISTENT")
    }
    env["CURIO_JAX_CACHE_DIR"] = str(tmp_path / "cache")
    first = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    assert first.stdout.splitlines()[0] == str(tmp_path / "cache")
    entries = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert entries, "the first process wrote nothing to the cache"
    second = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert second.stdout == first.stdout
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == entries  # loaded, not added
