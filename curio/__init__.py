"""curio: curiosity-driven, off-policy, life-long robot learning in JAX."""

import os as _os

__version__ = "0.1.0"

# XLA's CPU compiler copies a whole array that a step both reads (gathers) and updates in place
# (a dynamic-update-slice) unless its copy insertion uses region analysis. The horde's fast path
# (`curio.core.fast_horde`) rewrites 1/W of a multi-gigabyte state each step and would copy all
# of it. The flag changes no result; it is read when JAX starts its CPU backend, so it is set
# here, before any of curio touches JAX. Set CURIO_KEEP_XLA_FLAGS=1 to leave XLA_FLAGS alone.
_XLA_FLAG = "--xla_cpu_copy_insertion_use_region_analysis=true"
if not _os.environ.get("CURIO_KEEP_XLA_FLAGS") and _XLA_FLAG.split("=")[0] not in _os.environ.get(
    "XLA_FLAGS", ""
):
    _os.environ["XLA_FLAGS"] = f"{_os.environ.get('XLA_FLAGS', '')} {_XLA_FLAG}".strip()

# glibc's malloc maps and unmaps XLA's large temporary buffers afresh at every step, so a step of
# a horde of 100,000 GVFs spends half its time in page faults; CURIO_HOLD_FREED_MEMORY=1 keeps
# freed memory for reuse (`curio.memory`, off by default: the process stays at its peak memory)
if _os.environ.get("CURIO_HOLD_FREED_MEMORY", "0") not in ("", "0"):
    from curio.memory import hold_freed_memory as _hold

    _hold()
