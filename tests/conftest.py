"""Test-wide JAX settings.

Implicit rank promotion is a bug, so it raises.

Every run of an experiment builds new jitted closures, so the suite compiles the same XLA
programs many times over. A persistent compilation cache in a fresh directory for this session
(removed at exit, so no run sees another's entries) loads an identical program instead of
compiling it again; the environment passes it on to the processes the tests start (`curio
robot` and its fake Create). Set CURIO_TEST_JAX_CACHE=0 to compile everything afresh.

A program loaded from the cache still counts as a compilation for tests.helpers.count_compiles
(JAX reports the same backend-compile event for a load), so "compiles once" tests are as strict.
"""

import atexit
import os
import shutil
import tempfile

import jax

from tests import helpers

jax.config.update("jax_numpy_rank_promotion", "raise")

if os.environ.get("CURIO_TEST_OPTIMIZE", "0") != "1":
    # the suite is bound by XLA's compiles, and most programs run a few steps: XLA's backend
    # optimisation (LLVM's costly passes) takes 14 % of the CPU time of a compile-heavy module
    # and buys nothing there. The programs compute the same (to floating-point rounding, which
    # the tests' tolerances allow); CURIO_TEST_OPTIMIZE=1 compiles as `curio` does
    jax.config.update("jax_disable_most_optimizations", True)
    os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "1"  # for the processes the tests start
    # and XLA's older elemental emitters in place of its MLIR fusion emitters: they compile the
    # worlds' and the networks' programs in about two thirds of the CPU time (tests/envs/
    # test_worlds.py with tests/models/test_models.py: 217 s of CPU against 136 s,
    # BENCHMARKS.md), to the same results up to rounding (seed A's 2-seed metrics agree to
    # 1e-6). Not bit for bit across programs: a test of a bit-exact claim between two programs
    # (the robot's logged δ and its replay) runs them with `tests.helpers.shipped_codegen()`.
    # Read when JAX starts its CPU backend, which nothing has done yet here; the processes the
    # tests start inherit it
    if helpers.TEST_EMITTERS.split("=")[0] not in os.environ.get("XLA_FLAGS", ""):
        flags = f"{os.environ.get('XLA_FLAGS', '')} {helpers.TEST_EMITTERS}"
        os.environ["XLA_FLAGS"] = flags.strip()

if os.environ.get("CURIO_TEST_JAX_CACHE", "1") != "0":
    # one directory for the whole session: pytest-xdist's worker processes inherit it from the
    # controlling process, which made it first and removes it at exit, so a program one worker
    # compiled is loaded by the other (and by the processes either starts). Two processes may
    # write the same entry at once; a half-written entry fails to decompress, and JAX then warns
    # and compiles the program itself
    _cache_dir = os.environ.get("CURIO_TEST_JAX_CACHE_DIR", "")
    if not _cache_dir:
        _cache_dir = tempfile.mkdtemp(prefix="curio-test-jax-cache-")
        os.environ["CURIO_TEST_JAX_CACHE_DIR"] = _cache_dir
        atexit.register(shutil.rmtree, _cache_dir, ignore_errors=True)
    _settings = {
        "jax_compilation_cache_dir": _cache_dir,
        "jax_persistent_cache_min_compile_time_secs": 0.0,  # every program, however quick
        "jax_persistent_cache_min_entry_size_bytes": 0,
    }
    for _name, _value in _settings.items():
        jax.config.update(_name, _value)
        os.environ[_name.upper()] = str(_value)  # for child processes' JAX

# the `curio` commands the tests start keep no whole programs (`curio.programs`): a command
# whose program the session's persistent cache already holds would compile it once more in the
# background to keep it, CPU that no test needs. tests/test_programs.py turns them on itself
os.environ["CURIO_PROGRAMS"] = "0"
