"""What a child process that runs JAX (the fake Create's world, the learner process) is handed."""

from __future__ import annotations

import sys

__all__ = ["with_compile_cache"]


# the environment variable that gives a child the caller's store of whole programs
PROGRAMS_DIR = "CURIO_PROGRAMS_DIR"


def with_compile_cache(env: dict[str, str]) -> dict[str, str]:
    """`env` with the caller's persistent compilation cache, if its JAX has one (`curio robot`
    turns the command's on), so that a second start loads the child's programs instead of
    compiling them (seconds). A cache `env` already names (`JAX_COMPILATION_CACHE_DIR`) is
    kept; `env` is changed in place and returned."""
    jax = sys.modules.get("jax")  # not imported by a script that starts a child without JAX
    cache = jax.config.jax_compilation_cache_dir if jax is not None else None
    if cache and not env.get("JAX_COMPILATION_CACHE_DIR"):
        env["JAX_COMPILATION_CACHE_DIR"] = str(cache)
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"  # every program, as the caller's
    # and the store of whole programs (`curio.programs`), where the caller keeps one
    from curio import programs

    if programs.directory() is not None and not env.get(PROGRAMS_DIR):
        env[PROGRAMS_DIR] = str(programs.directory())
    return env
