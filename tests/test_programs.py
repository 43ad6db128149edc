"""Whole programs on disk (`curio.programs`): a program kept is loaded without tracing and
computes what the jitted function computes, whether it was compiled afresh or given back by
JAX's persistent cache (whose programs serialise without all their functions), and a key,
a file or a store that does not fit is never used."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from curio import compile_cache, programs


@pytest.fixture
def store(tmp_path):
    before = programs.directory()
    programs.enable(tmp_path / "programs")
    yield tmp_path / "programs"
    programs.enable(before)


@pytest.fixture
def store_off():
    before = programs.directory()
    programs.enable(None)
    yield
    programs.enable(before)


def _counting():
    """A function computing `_f`, and the list it appends to each time it is traced."""
    traced = []

    def f(x, y):
        traced.append(1)
        return _f(x, y)

    return f, traced


def _keep(name, key, lower):
    """load_or_compile, and the save it may leave to a background thread done (the session's
    persistent cache may already hold the program)."""
    program = programs.load_or_compile(name, key, lower)
    programs.wait_for_background()
    return program


def _f(x, y):
    return jnp.where(x > 0, x + y, 2 * y).sum(0), jnp.cumsum(x * y, axis=1)


def _args():
    return jnp.arange(12.0).reshape(3, 4) - 5, jnp.linspace(0, 1, 12).reshape(3, 4)


def test_a_program_kept_loads_whole_and_computes_the_same(store):
    x, y = _args()
    f, traced = _counting()
    jitted = jax.jit(f)
    first = _keep("t", "key 1", lambda: jitted.lower(x, y))
    assert len(traced) == 1 and len(list(store.glob("t-*.program"))) == 1
    again = _keep("t", "key 1", lambda: jitted.lower(x, y))
    assert len(traced) == 1  # loaded, not traced again
    for a, b, c in zip(first(x, y), again(x, y), jax.jit(_f)(x, y), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(c))
        np.testing.assert_array_equal(np.asarray(b), np.asarray(c))
    with pytest.raises(TypeError):  # JAX checks the arguments of a loaded program
        again(x[:2], y[:2])


def test_another_key_or_name_is_another_program(store):
    x, y = _args()
    lower = jax.jit(_f).lower
    _keep("t", "key 1", lambda: lower(x, y))
    assert programs.load("t", "key 2") is None
    assert programs.load("u", "key 1") is None
    assert programs.load("t", "key 1") is not None
    with pytest.raises(ValueError, match="letters, digits"):
        programs.load("a/b", "key 1")


def test_a_file_that_does_not_load_is_removed_and_the_program_compiled_again(store):
    x, y = _args()
    lower = jax.jit(_f).lower
    _keep("t", "k", lambda: lower(x, y))
    (path,) = store.glob("t-*.program")
    path.write_bytes(b"not a program")
    with pytest.warns(UserWarning, match="not loaded"):
        assert programs.load("t", "k") is None
    assert not path.exists()
    again = _keep("t", "k", lambda: lower(x, y))
    np.testing.assert_array_equal(np.asarray(again(x, y)[0]), np.asarray(jax.jit(_f)(x, y)[0]))
    assert path.exists()


def test_the_store_keeps_the_most_recently_used_programs(store, monkeypatch):
    monkeypatch.setattr(programs, "MAX_PROGRAMS", 2)
    x, y = _args()
    lower = jax.jit(_f).lower
    for time, k in enumerate(("a", "b")):
        _keep("t", k, lambda: lower(x, y))
        os.utime(programs._path("t", k), (time, time))  # used long ago, "a" before "b"
    _keep("t", "c", lambda: lower(x, y))  # a third program: the least recently used goes
    assert programs.load("t", "a") is None
    assert programs.load("t", "b") is not None and programs.load("t", "c") is not None


def test_with_the_store_off_a_program_is_compiled_and_nothing_written(store_off):
    x, y = _args()
    p = programs.load_or_compile("t", "k", lambda: jax.jit(_f).lower(x, y))
    np.testing.assert_array_equal(np.asarray(p(x, y)[1]), np.asarray(jax.jit(_f)(x, y)[1]))
    assert programs.load("t", "k") is None


def test_kept_loads_its_program_whole_on_a_second_start_and_computes_the_same(store):
    x, y = _args()
    f, traced = _counting()
    first = programs.Kept(f, "kept", "key 1")
    a = first(x, y)
    programs.wait_for_background()
    assert first.whole is False and len(traced) == 1
    assert len(list(store.glob("kept-*.program"))) == 1
    second = programs.Kept(f, "kept", "key 1")  # loading starts here, on a thread
    b = second(x, y)
    assert second.whole is True and len(traced) == 1  # loaded: not traced again
    for u, v, w in zip(a, b, jax.jit(_f)(x, y), strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(w))
        np.testing.assert_array_equal(np.asarray(v), np.asarray(w))
    # arguments of other shapes than the program's: jitted for them, as jax.jit would, from then
    # on, and said once; the program is no longer the one loaded whole
    with pytest.warns(UserWarning, match="other arguments than its program's"):
        c = second(x[:2], y[:2])
    assert len(traced) == 2 and second.whole is False
    for u, w in zip(c, jax.jit(_f)(x[:2], y[:2]), strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(w))
    for u, w in zip(second(x, y), jax.jit(_f)(x, y), strict=True):  # no warning: jitted now
        np.testing.assert_array_equal(np.asarray(u), np.asarray(w))
    # another key is another program
    third = programs.Kept(f, "kept", "key 2")
    third(x, y)
    programs.wait_for_background()
    assert third.whole is False and len(list(store.glob("kept-*.program"))) == 2
    with pytest.raises(ValueError, match="letters, digits"):
        programs.Kept(f, "a/b", "key 1")


def test_kept_with_the_store_off_is_jax_jit(store_off):
    kept = programs.Kept(_f, "kept", "key 1")
    for u, w in zip(kept(*_args()), jax.jit(_f)(*_args()), strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(w))
    assert kept.whole is False
    with pytest.raises(ValueError, match="letters, digits"):
        programs.Kept(_f, "a/b", "key 1")


def test_the_command_puts_programs_beside_its_cache_unless_told_not_to(tmp_path):
    before = programs.directory()
    try:
        env = {"CURIO_JAX_CACHE_DIR": str(tmp_path / "jax")}
        assert compile_cache.enable(disabled=True, environ=env) is None
        assert programs.directory() is None
        given = {**env, "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "given")}
        assert compile_cache.enable(environ=given) == tmp_path / "given"
        assert programs.directory() == tmp_path / "given" / "curio-programs"
        assert compile_cache.enable(environ={**given, "CURIO_PROGRAMS": "0"}) is not None
        assert programs.directory() is None
    finally:
        programs.enable(before)


_SCRIPT = textwrap.dedent(
    """
    import pathlib, shutil, sys
    import jax, jax.numpy as jnp, numpy as np
    from curio import programs
    where = pathlib.Path(sys.argv[1])
    jax.config.update("jax_compilation_cache_dir", str(where / "jax"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    programs.enable(where / "programs")
    def f(x, y):
        return jnp.where(x > 0, x + y, 2 * y).sum(0), jnp.cumsum(x * y, axis=1)
    x = jnp.arange(12.0).reshape(3, 4) - 5
    y = jnp.linspace(0, 1, 12).reshape(3, 4)
    shutil.rmtree(where / "programs", ignore_errors=True)
    programs.enable(where / "programs")
    # "inplace": compiled afresh here, not on a thread (no wait)
    background = sys.argv[2] != "inplace"
    programs.compile_and_save("f", "k", jax.jit(f).lower(x, y), background=background)
    if background:
        programs.wait_for_background()
    print(len(list((where / "programs").glob("f-*.program"))))
    if sys.argv[2] != "compile":  # the program kept, loaded from its file, run
        p = programs.load("f", "k")
        print(p is not None, [np.asarray(v).tolist() for v in p(x, y)])
        print([np.asarray(v).tolist() for v in jax.jit(f)(x, y)])
    """
)


def test_a_program_the_persistent_cache_gave_back_is_kept_whole(tmp_path):
    """The second process's compile is a hit of JAX's persistent cache, whose program would
    serialise without its functions ("Function ... not found" at its first call): the one kept
    is compiled afresh, and loaded from its file it gives the jitted function's results."""
    script = tmp_path / "script.py"
    script.write_text(_SCRIPT)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COMPILATION", "JAX_PER"))}

    def run(step):
        done = subprocess.run(
            [sys.executable, str(script), str(tmp_path), step],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 0, done.stderr[-3000:]
        return done.stdout.splitlines()

    assert run("compile") == ["1"]  # a fresh compile, kept at once
    assert any((tmp_path / "jax").iterdir())
    # the store emptied: given back by the persistent cache, kept compiled afresh, and loaded
    kept, loaded, jitted = run("load")
    assert kept == "1" and loaded == f"True {jitted}"
    kept, loaded, jitted = run("inplace")  # the same, compiled afresh in place
    assert kept == "1" and loaded == f"True {jitted}"
