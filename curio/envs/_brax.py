"""brax, imported once for `curio.envs` (whose `__init__` imports this module before the
worlds, which import brax).

Two things happen here rather than at every place that imports brax: MJX's "Failed to import
warp" lines are dropped, and a missing brax is one line that says what to install.
"""

__all__ = ["brax_envs"]


def _import_mjx_warp_quietly() -> None:
    """Import `mujoco.mjx.warp` with its two "Failed to import" lines dropped.

    brax imports MuJoCo's MJX, whose `mujoco.mjx.warp` tries to import NVIDIA Warp (MJX's GPU
    backend) and, without it, `print`s "Failed to import warp: ..." and "Failed to import
    mujoco_warp: ..." to stdout on every import. curio's worlds are their own pure-JAX
    pipeline and never use MJX or Warp, so that absence is the normal case, not a fault. Any
    other line the import prints is passed on.
    """
    import contextlib
    import io

    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            import mujoco.mjx.warp  # noqa: F401
    except ImportError:
        pass  # no MuJoCo: importing brax below says what is missing
    for line in printed.getvalue().splitlines():
        if not line.startswith(("Failed to import warp:", "Failed to import mujoco_warp:")):
            print(line)


_import_mjx_warp_quietly()

try:
    from brax import envs as brax_envs
except ModuleNotFoundError as _err:
    if (_err.name or "").split(".")[0] != "brax":
        raise
    # one line that says what to install, rather than a traceback that ends in brax's name
    raise ModuleNotFoundError(
        "curio.envs (the simulated worlds) needs brax, a dependency of curio-robot: "
        "pip install curio-robot, or pip install 'brax>=0.14,<0.15'",
        name="brax",
    ) from None
