"""Compiled programs kept whole on disk, so that a warm start neither traces nor lowers them.

JAX's persistent compilation cache (`curio.compile_cache`) skips XLA's compile, but a process
still traces every program and lowers it to StableHLO before it can look the compile up: for
`make demo`'s chunk program that is 1.3 s of a warm start, and 0.6 s more for its
initialisation, on a 2-core laptop (BENCHMARKS.md). This module keeps the compiled executable
itself (`jax.experimental.serialize_executable`), found again by a key that stands for
everything the program was built from:

- the caller's `key`: the text of whatever its Python function closes over or branches on (a
  config's repr, the number of seeds, a static length);
- the code: a digest of every `.py` file of the `curio` package, so any change to curio
  recompiles;
- the platform: jax's and jaxlib's versions (and flax's, optax's, numpy's and ml_dtypes'),
  the backend, its devices, the CPU's model and
  instruction-set flags (XLA compiles for the host's), Python's version, every JAX setting
  and the `XLA_FLAGS`, `JAX_*` and `CURIO_*` environment variables.

A program loaded from here is called with the same arguments as the one compiled (JAX checks
their shapes and types at each call). The store is off until the `curio` command turns it on
(`enable`, from `curio.compile_cache.enable`, in `<cache>/../programs`): a library call of
`load_or_compile` with the store off lowers and compiles as `jax.jit` would.

Two details of XLA's CPU executables decide how a program is saved:
- only a program XLA has just compiled is saved, before it first runs: one that JAX's
  persistent cache gave back serialises without all of its compiled functions (it loads, then
  fails at its first call), and one that has run may not serialise at all;
- so where the persistent cache gave the program back, it is compiled again under a
  persistent-cache key of its own (JAX's `cache_key.custom_hook`, answered on that thread
  only), on a background thread or, with `background=False`, at once, and that program is
  saved: the next start loads it from here. The persistent cache keeps that second entry too
  (one per program a start had to save again).

`Kept(fn, name, key)` is `jax.jit(fn)` with its program from here: it starts loading the
program on a thread when it is made (a robot's start goes on meanwhile), and compiles and keeps
it at its first call if none was kept.

A key that leaves out something the function depends on would give back a program built for
something else: callers put into it everything their traced function reads besides curio's
code (curio's own callers: `make demo`'s experiment, keyed by its config and seeds, and the
fake Create's child, by its model, world, field of view and frame period; the child finds the
store through `CURIO_PROGRAMS_DIR`, which `curio.robot.child.with_compile_cache` sets; and
`curio robot`'s agent step, hold and initialisation, by the agent's config, the seed, the model
and the camera's size, with `Kept`).

Files are `NAME-DIGEST.program` (a pickle, written whole or not at all); at most
`MAX_PROGRAMS` are kept, the least recently used removed first. A file that does not load is
removed and the program compiled again. Loading runs code from the file, as JAX's own cache
does: the store is in the user's own cache directory.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import pathlib
import pickle
import platform
import sys
import threading
import time
import uuid
import warnings
from collections.abc import Callable
from typing import Any

__all__ = [
    "HIT_EVENT",
    "LOAD_EVENT",
    "MAX_PROGRAMS",
    "Kept",
    "compile_and_save",
    "directory",
    "enable",
    "fingerprint",
    "load",
    "load_or_compile",
    "wait_for_background",
]

# what this module reports through jax.monitoring (the progress bar counts a load as compiling)
HIT_EVENT = "/curio/programs/hits"
LOAD_EVENT = "/curio/programs/load_duration"
# the persistent cache's count of programs it gave back (jax.monitoring)
_JAX_CACHE_HIT = "/jax/compilation_cache/cache_hits"

MAX_PROGRAMS = 64
_FORMAT = 1
_SUFFIX = ".program"

_log = logging.getLogger(__name__)
_directory: pathlib.Path | None = None
_lock = threading.Lock()
_fingerprint: str | None = None
_hooked: bool | None = None  # None until `_listen` first runs
_local = threading.local()  # persistent-cache hits seen on this thread
_background: list[threading.Thread] = []


def enable(path: str | os.PathLike | None) -> pathlib.Path | None:
    """Keep programs in `path` from now on (created if need be); None turns the store off.

    Returns the directory in use, or None (off, or a directory that cannot be created).
    """
    global _directory
    if path is None:
        _directory = None
        return None
    path = pathlib.Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        _directory = None
        return None
    _directory = path
    return path


def directory() -> pathlib.Path | None:
    """Where programs are kept, or None when the store is off."""
    return _directory


def _code_digest() -> str:
    root = pathlib.Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            lines = f.read().splitlines()
    except OSError:
        return platform.processor() or platform.machine()
    wanted = ("model name", "flags", "Features", "CPU part")
    return "\n".join(line for line in lines if line.split(":")[0].strip() in wanted)[:100_000]


# the libraries besides jax whose code curio's traced functions run (flax's nnx in seed B's
# networks, optax's updates) or whose types they carry (numpy, ml_dtypes)
_TRACED_LIBRARIES = ("flax", "optax", "numpy", "ml_dtypes")


def _version(name: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def fingerprint() -> str:
    """A digest of the code and the platform a program is compiled for (once per process)."""
    global _fingerprint
    if _fingerprint is None:
        import jax
        import jaxlib

        devices = jax.devices()
        settings = {
            k: v
            for k, v in sorted(jax.config.values.items())
            if isinstance(v, str | int | float | bool | type(None))
        }
        environment = {
            k: v
            for k, v in sorted(os.environ.items())
            if k == "XLA_FLAGS" or k.startswith(("JAX_", "CURIO_"))
        }
        parts = {
            "format": _FORMAT,
            "code": _code_digest(),
            "jax": jax.__version__,
            "jaxlib": jaxlib.__version__,
            # the libraries whose Python code a curio program traces besides jax's own
            "libraries": {name: _version(name) for name in _TRACED_LIBRARIES},
            "python": sys.version,
            "machine": platform.machine(),
            "cpu": hashlib.sha256(_cpu().encode()).hexdigest(),
            "backend": devices[0].client.platform_version,
            "devices": [(d.platform, getattr(d, "device_kind", ""), d.id) for d in devices],
            "settings": settings,
            "environment": environment,
        }
        _fingerprint = hashlib.sha256(json.dumps(parts, default=repr).encode()).hexdigest()
    return _fingerprint


def _check_name(name: str) -> None:
    if not name or not all(c.isalnum() or c in "-_." for c in name):
        raise ValueError(f"program name: letters, digits, '-', '_' and '.' only, got {name!r}")


def _path(name: str, key: str) -> pathlib.Path | None:
    if _directory is None:
        return None
    _check_name(name)
    digest = hashlib.sha256(f"{fingerprint()}\0{name}\0{key}".encode()).hexdigest()[:32]
    return _directory / f"{name}-{digest}{_SUFFIX}"


def load(name: str, key: str):
    """The program saved under `name` and `key`, loaded (`jax.stages.Compiled`), or None where
    the store is off or holds none. A file that does not load is removed (and a warning says
    so), so the caller compiles the program afresh."""
    path = _path(name, key)
    if path is None or not path.exists():
        _log.debug("%s: no program kept (%s)", name, path)
        return None
    import jax
    from jax.experimental import serialize_executable

    began = time.perf_counter()
    try:
        saved = pickle.loads(path.read_bytes())
        if saved.get("format") != _FORMAT or saved.get("key") != key:
            raise ValueError("written for another key or format")
        program = serialize_executable.deserialize_and_load(
            saved["executable"], saved["in_tree"], saved["out_tree"]
        )
    except Exception as err:
        warnings.warn(
            f"{path}: not loaded ({type(err).__name__}: {err}); compiling it again", stacklevel=2
        )
        path.unlink(missing_ok=True)
        return None
    os.utime(path)  # recently used
    took = time.perf_counter() - began
    _log.debug("%s: loaded whole from %s in %.2f s", name, path, took)
    jax.monitoring.record_event(HIT_EVENT)
    jax.monitoring.record_event_duration_secs(LOAD_EVENT, took)
    return program


def _listen() -> bool:
    """Count the persistent cache's hits per thread, and give a thread's compiles a key of
    their own while `_local.tag` is set. False where this JAX has no key hook to answer."""
    global _hooked
    with _lock:
        if _hooked is not None:
            return _hooked
        import jax

        def count(event: str, **kwargs) -> None:
            if event == _JAX_CACHE_HIT:
                _local.hits = getattr(_local, "hits", 0) + 1

        jax.monitoring.register_event_listener(count)
        _hooked = False
        try:
            from jax._src import cache_key
        except ImportError:
            return False
        previous = getattr(cache_key, "custom_hook", None)
        if previous is None:
            return False

        def hook() -> str:
            tag = getattr(_local, "tag", None)
            return previous() if tag is None else f"{previous()}curio-program:{tag}"

        cache_key.custom_hook = hook
        _hooked = True
        return True


def _compile_fresh(lowered):
    """(`lowered` compiled, whether XLA compiled it here rather than JAX's persistent cache
    giving it back). Never a program JAX compiled earlier in this process: one that has run
    does not serialise whole either, so the compile carries an option that only names what
    XLA would dump (nothing: there is no dump directory), new at each call, which JAX's
    in-memory cache of compiled programs keys on and its persistent cache does not."""
    _listen()
    before = getattr(_local, "hits", 0)
    tag = getattr(_local, "tag", None) or uuid.uuid4().hex
    program = lowered.compile(compiler_options={"xla_dump_hlo_module_re": f"curio-{tag}"})
    return program, getattr(_local, "hits", 0) == before


def _save(path: pathlib.Path, key: str, program) -> bool:
    from jax.experimental import serialize_executable

    try:
        executable, in_tree, out_tree = serialize_executable.serialize(program)
        blob = pickle.dumps(
            {
                "format": _FORMAT,
                "key": key,
                "executable": executable,
                "in_tree": in_tree,
                "out_tree": out_tree,
            }
        )
    except Exception as err:  # a program that cannot be serialised is not kept
        _log.debug("%s: not kept (%s: %s)", path, type(err).__name__, err)
        return False
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}")
    try:
        tmp.write_bytes(blob)
        os.replace(tmp, path)  # whole, or not there
    except OSError:
        tmp.unlink(missing_ok=True)
        return False
    _log.debug("saved %s", path)
    _prune(path.parent)
    return True


def _prune(where: pathlib.Path) -> None:
    with _lock:
        try:
            files = sorted(where.glob(f"*{_SUFFIX}"), key=lambda p: p.stat().st_mtime)
        except OSError:
            return
        for old in files[: max(0, len(files) - MAX_PROGRAMS)]:
            old.unlink(missing_ok=True)


def compile_and_save(name: str, key: str, lowered, *, background: bool = True):
    """Compile `lowered` (a `jax.stages.Lowered`) and keep the program under `name` and `key`
    where the store is on. Returns the compiled program.

    Where JAX's persistent cache gave the program back (see the module docstring), it is
    compiled afresh and that is saved: on a thread (`wait_for_background` joins such threads),
    or here with `background=False`, for a process that must not compile beside its work once
    it has started (the fake Create's child, at real-time priority)."""
    path = _path(name, key)
    if path is None:
        return lowered.compile()
    program, fresh = _compile_fresh(lowered)
    if fresh:
        _save(path, key, program)  # before it runs (see _compile_fresh)
        return program
    if not _listen():
        return program  # no way to compile it afresh past the persistent cache: not kept

    def again():
        # this thread's compiles: a persistent-cache key of their own, new at each try (the
        # persistent cache may hold an earlier try's, which would serialise no better)
        _local.tag = f"{path.name}:{uuid.uuid4().hex}"
        rebuilt, fresh = _compile_fresh(lowered)
        if fresh:
            _save(path, key, rebuilt)

    if not background:
        again()
        return program
    thread = threading.Thread(target=again, name=f"curio-program-{name}", daemon=True)
    _background.append(thread)
    thread.start()
    return program


def wait_for_background(timeout: float | None = None) -> None:
    """Join the threads that compile programs afresh for the store (tests; an orderly exit)."""
    for thread in list(_background):
        thread.join(timeout)
        if not thread.is_alive():
            _background.remove(thread)


def load_or_compile(name: str, key: str, lower: Callable[[], Any], *, background: bool = True):
    """The program kept under `name` and `key`, else `lower()` (a `jax.stages.Lowered`, called
    only when needed) compiled and kept. With the store off: `lower().compile()`.

    Args:
      name: a short name for the file (letters, digits, '-', '_', '.').
      key: text that stands for everything the traced function depends on besides curio's code
        and the platform (a config's repr, shapes, static arguments): two programs that may
        differ must not share a key.
      lower: makes the `Lowered` program, e.g. `lambda: jax.jit(f).lower(x)`.
      background: as `compile_and_save`'s.
    """
    program = load(name, key)
    if program is not None:
        return program
    return compile_and_save(name, key, lower(), background=background)


class Kept:
    """`jax.jit(fn)` whose program comes whole from the store (`load`), loaded on a thread from
    the moment it is made; without one, the first call lowers `fn` for its arguments and
    compiles and keeps it (`compile_and_save`). With the store off it is `jax.jit(fn)`.

    The program is one compile for the first call's shapes and types: a call with others (which
    a program refuses, with a TypeError, before it runs) turns it into `jax.jit(fn)` from then
    on, which compiles for them as it would have anyway, with a warning (`whole` is then False).

    Args:
      fn: the function to jit.
      name, key: as `load_or_compile`'s: `key` must stand for everything `fn` closes over or
        branches on besides curio's code.
      background: as `compile_and_save`'s. False for a process that must not compile beside
        its work once that has started (a robot's loop): a start whose program the persistent
        cache gave back then compiles it once more before it returns.

    Attributes:
      whole: after the first call, whether the program came whole from the store.
    """

    def __init__(self, fn: Callable, name: str, key: str, *, background: bool = True):
        import jax

        _check_name(name)  # here, store or not, and not on the loading thread
        self.name, self.key, self.background = name, key, background
        self.jitted = jax.jit(fn)
        self.whole: bool | None = None
        self._program = None
        self._loaded: list = []
        self._loading: threading.Thread | None = None
        if _directory is not None:
            fingerprint()  # once, on the caller's thread (it reads JAX's settings)
            self._loading = threading.Thread(
                target=lambda: self._loaded.append(load(name, key)),
                name=f"curio-load-{name}",
                daemon=True,
            )
            self._loading.start()

    def compiled(self, *args):
        """The program for `args`: the one kept, else `fn` lowered for them and compiled."""
        if self._program is None:
            if self._loading is not None:
                self._loading.join()
                self._loading = None
            program = self._loaded[0] if self._loaded else None
            self.whole = program is not None
            if program is None:
                lowered = self.jitted.lower(*args)
                program = compile_and_save(self.name, self.key, lowered, background=self.background)
            self._program = program
        return self._program

    def __call__(self, *args):
        program = self.compiled(*args)
        if program is self.jitted:
            return program(*args)
        try:
            return program(*args)
        except TypeError as err:  # other shapes or types than the program's: checked before it runs
            # from now on as jax.jit (which compiles for them, and raises what is not a mismatch
            # again), and said once: such a program is neither kept nor loaded whole
            warnings.warn(
                f"{self.name}: called with other arguments than its program's ({err}); "
                "compiled for them, not kept",
                stacklevel=2,
            )
            self._program, self.whole = self.jitted, False
            return self.jitted(*args)
