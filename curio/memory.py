"""Keep the memory a process frees for its next allocation (glibc's malloc), for large hordes.

Each call of a jitted step allocates XLA's temporary buffers afresh and frees them when it
returns. glibc's malloc serves an allocation above its mmap threshold (at most 32 MiB) with a
fresh `mmap` and gives it back with `munmap` when freed; on XLA's worker threads, whose arenas
cannot grow past 64 MiB, every larger buffer is mapped afresh, whatever the threshold. The next
step's buffers are then new pages, each faulted in and zeroed by the kernel. A `FastHorde` step
at 100,000 GVFs × 1,600 features has some 170 MB of temporaries: 139 ms a step, 60 ms with the
memory held, on a 2-core laptop (BENCHMARKS.md, "The ring coefficients as four arrays, and the
sweep again").

`hold_freed_memory` sets three of malloc's parameters (`mallopt`) so that freed memory stays in
the process and is reused: one arena for all threads (`M_ARENA_MAX` 1), no `mmap` for large
blocks (`M_MMAP_MAX` 0: they come from the heap), and no trimming of the heap's top
(`M_TRIM_THRESHOLD` at its largest). The process's resident memory then stays at its peak
rather than falling after a large step, and threads share one arena's lock: worth it for
steps whose temporaries are hundreds of megabytes; at 10,000 GVFs it gained nothing, and with
an earlier fast horde it slowed such steps (one arena for all of XLA's threads). So it is off
unless asked for:

- `CURIO_HOLD_FREED_MEMORY=1` in the environment: `import curio` calls it, before JAX starts;
- or call `hold_freed_memory()` before the first JAX computation (XLA's threads take their
  arena at their first allocation, when JAX starts its CPU backend: a thread started earlier
  keeps its own arena, and its large buffers are mapped afresh again).

The same three settings, from outside a process, are `GLIBC_TUNABLES=glibc.malloc.arena_max=1:
glibc.malloc.mmap_max=0:glibc.malloc.trim_threshold=2147483647`. Where the C library is not
glibc (macOS, musl) this does nothing and says so.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

__all__ = ["held", "hold_freed_memory"]

# mallopt's parameters, from glibc's <malloc.h>
_M_TRIM_THRESHOLD, _M_MMAP_MAX, _M_ARENA_MAX = -1, -4, -8
_SETTINGS = ((_M_ARENA_MAX, 1), (_M_MMAP_MAX, 0), (_M_TRIM_THRESHOLD, 2**31 - 1))
_held = False


def held() -> bool:
    """Whether `hold_freed_memory` took its settings in this process (by a call, or
    CURIO_HOLD_FREED_MEMORY=1 at `import curio`)."""
    return _held


def _jax_started() -> bool:
    """Whether JAX has started a backend in this process (its threads have their arenas)."""
    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(getattr(bridge, "_backends", None))


def hold_freed_memory() -> bool:
    """Keep freed memory in this process for the next allocation (see the module docstring).

    Returns:
      True where glibc's `mallopt` took all three settings; False where the C library has no
      `mallopt` (not glibc) or refused one.

    Raises:
      RuntimeError: JAX has already started its backend in this process, so its threads keep
        the arenas they have and the setting would not reach the buffers it is for. Call this
        before the first JAX computation, or set CURIO_HOLD_FREED_MEMORY=1 before `import curio`.
    """
    if _jax_started():
        raise RuntimeError(
            "hold_freed_memory: JAX has already started its backend, whose threads keep their "
            "own malloc arenas; call it before the first JAX computation, or set "
            "CURIO_HOLD_FREED_MEMORY=1 in the environment before `import curio`"
        )
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    if not hasattr(libc, "gnu_get_libc_version"):
        return False  # musl and others have a mallopt that ignores these parameters
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    global _held
    _held = all(mallopt(param, value) == 1 for param, value in _SETTINGS)
    return _held
