"""`curio.memory.hold_freed_memory`: freed memory is reused without the kernel's page faults, and
it refuses to run where it would no longer reach JAX's threads."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import pytest

from curio import memory

_FAULTS = textwrap.dedent(
    """
    import resource, sys
    import numpy as np
    # numpy asks for huge pages for large arrays; XLA's buffers are plain malloc: count 4 KiB
    np._core.multiarray._set_madvise_hugepage(False)
    if sys.argv[1] == "hold":
        from curio.memory import hold_freed_memory
        print(hold_freed_memory())
    else:
        print(True)
    def faults():
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.ones(25_000_000, np.float32)  # 100 MB, above any mmap threshold of glibc's
    del a
    before = faults()
    for _ in range(3):
        a = np.ones(25_000_000, np.float32)
        del a
    print(faults() - before)
    """
)


def _faults(mode: str) -> tuple[str, int]:
    env = {k: v for k, v in os.environ.items() if k != "CURIO_HOLD_FREED_MEMORY"}
    done = subprocess.run(
        [sys.executable, "-c", _FAULTS, mode], env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    held, faults = done.stdout.split()
    return held, int(faults)


def test_freed_memory_is_reused_without_new_page_faults():
    held, with_hold = _faults("hold")
    if held != "True":
        pytest.skip("this C library is not glibc: hold_freed_memory does nothing here")
    _, plain = _faults("plain")
    # three 100 MB arrays are 73,000 pages of 4 KiB: each one mapped afresh, or none
    assert plain > 50_000, plain
    assert with_hold < 2_000, with_hold


def test_it_refuses_once_jax_has_started_its_threads():
    jax.devices()  # started here, as in every test process
    with pytest.raises(RuntimeError, match="before the first JAX computation"):
        memory.hold_freed_memory()
