"""curio's worlds in brax, whenever brax is imported, without `curio.envs` importing it.

`import curio.envs` does not import brax (4–6 s, for MuJoCo's MJX and brax's physics, none of
which the worlds use; `curio.envs.base`). Whoever uses brax imports it, before or after
`curio.envs`; `install()` makes both orders end the same:

- the worlds are registered in brax's registry, "curio_pen" and "curio_rooms"
  (`brax.envs.get_environment`), and every `CreateWorld` is a virtual subclass of
  `brax.envs.Env`, so brax's trainers that check the type (ARS, SAC) take it;
- MJX's "Failed to import warp" lines are dropped: brax imports MuJoCo's MJX, whose
  `mujoco.mjx.warp` tries to import NVIDIA Warp (MJX's GPU backend) and, without it, prints
  "Failed to import warp: ..." and "Failed to import mujoco_warp: ..." to stdout on every
  import. curio's worlds never use MJX or Warp, so that absence is the normal case, not a
  fault. Any other line the import prints is passed on.

If brax is already imported, `install()` registers at once. Otherwise it puts a finder on
`sys.meta_path` that does nothing until brax's own import asks for "brax" (it imports MJX's
Warp module quietly first) and "brax.envs" (it lets the import run, then registers), and then
takes itself off. Every other import passes it by at the cost of a string comparison.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import io
import sys

__all__ = ["install", "register"]

_WARP_LINES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _import_mjx_warp_quietly() -> None:
    """Import `mujoco.mjx.warp` with its two "Failed to import" lines dropped."""
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            import mujoco.mjx.warp  # noqa: F401
    except ImportError:
        pass  # no MuJoCo: brax's own import says what is missing
    for line in printed.getvalue().splitlines():
        if not line.startswith(_WARP_LINES):
            print(line)


def register(brax_envs) -> None:
    """Register the worlds with the module `brax.envs`: its registry and its `Env` type."""
    from curio.envs.pen import Pen
    from curio.envs.rooms import Rooms
    from curio.envs.world import CreateWorld

    brax_envs.Env.register(CreateWorld)
    brax_envs.register_environment("curio_pen", Pen)
    brax_envs.register_environment("curio_rooms", Rooms)


class _BraxFinder(importlib.abc.MetaPathFinder):
    """Quiets brax's first import and registers the worlds once `brax.envs` has run."""

    def find_spec(self, name, path=None, target=None):
        if name == "brax":
            _import_mjx_warp_quietly()
            return None  # the usual finders find brax itself
        if name != "brax.envs":
            return None
        _remove()
        spec = None
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            if find is not None and (spec := find(name, path, target)) is not None:
                break
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            register(module)

        spec.loader.exec_module = exec_then_register
        return spec


_finder = _BraxFinder()


def _remove() -> None:
    with contextlib.suppress(ValueError):
        sys.meta_path.remove(_finder)


def install() -> None:
    """Register the worlds with brax now if it is imported, else as soon as it is."""
    if sys.modules.get("brax.envs") is not None:
        register(sys.modules["brax.envs"])
    elif _finder not in sys.meta_path:
        sys.meta_path.insert(0, _finder)
