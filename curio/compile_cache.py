"""JAX's persistent compilation cache for the `curio` command, on by default.

A run compiles its jitted steps once per process; without a cache every `curio surprise` or
`curio robot` start pays that again (45–70 s for the surprise experiment on a 2-core laptop, and
a robot that should be driving seconds after power-on). The command therefore keeps compiled
programs in a user cache directory, so a second start loads them instead of compiling.

- Where: `$CURIO_JAX_CACHE_DIR`, else `$XDG_CACHE_HOME/curio/jax`, else `~/.cache/curio/jax`.
- Off: `CURIO_JAX_CACHE=0` in the environment, or `curio --no-compile-cache ...`.
- A cache directory JAX was already given (`JAX_COMPILATION_CACHE_DIR`, as the test suite sets
  for the processes it starts) is left as it is.
- Whole programs (`curio.programs`, which a warm start loads without tracing them) go beside
  it: `<cache>/../programs`, or `curio-programs` inside a directory JAX was given.
  `CURIO_PROGRAMS=0` keeps the persistent cache and turns only these off.

This is the command line's business, not the library's: `import curio.core` sets nothing, and a
script that calls curio's functions decides on its own cache.
"""

from __future__ import annotations

import os
import pathlib

__all__ = ["cache_dir", "enable"]


def cache_dir(environ: dict[str, str] | None = None) -> pathlib.Path:
    """The directory the command's compilation cache lives in (see the module docstring)."""
    env = os.environ if environ is None else environ
    if env.get("CURIO_JAX_CACHE_DIR"):
        return pathlib.Path(env["CURIO_JAX_CACHE_DIR"]).expanduser()
    base = env.get("XDG_CACHE_HOME") or str(pathlib.Path.home() / ".cache")
    return pathlib.Path(base).expanduser() / "curio" / "jax"


def enable(*, disabled: bool = False, environ: dict[str, str] | None = None) -> pathlib.Path | None:
    """Turn JAX's persistent compilation cache on for this process, unless it is switched off.

    Args:
      disabled: the command's `--no-compile-cache`.
      environ: the environment to read (default `os.environ`).

    Returns:
      the cache directory in use, or None when the cache is off. A directory that cannot be
      created turns the cache off rather than failing the run.
    """
    from curio import programs

    env = os.environ if environ is None else environ
    if disabled or env.get("CURIO_JAX_CACHE", "1") == "0":
        programs.enable(None)
        return None
    import jax

    whole = env.get("CURIO_PROGRAMS", "1") != "0"
    given = env.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir
    if given:
        programs.enable(pathlib.Path(given) / "curio-programs" if whole else None)
        return pathlib.Path(given)
    path = cache_dir(env)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        programs.enable(None)
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    # every program the command compiles takes seconds on a small CPU: keep them all
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    programs.enable(path.parent / "programs" if whole else None)
    return path
