"""curio.envs: pure-JAX 2D worlds of an iRobot Create with a webcam, with brax's `Env` API.

    from curio import envs
    env = envs.Pen()                      # seed A's pen, 120×160 colour camera
    env = envs.Rooms(fixed_start=True)    # seed B's corridor with six rooms, 64×64 grey camera
    state = env.reset(jax.random.key(0))
    state = env.step(state, jnp.array([0.2, 0.2]))   # Drive Direct [left, right] in m/s

Both are registered with brax as "curio_pen" and "curio_rooms" (`brax.envs.get_environment`),
and are `brax.envs.Env`s, once brax is imported: `import curio.envs` itself does not import
brax (4–6 s), whose physics the worlds do not use (`curio.envs.base`, `curio.envs._brax`).
"""

from curio.envs import _brax, camera, create, geometry
from curio.envs.base import Env, State
from curio.envs.camera import PEN_CAMERA, ROOMS_CAMERA, Camera, WallSet
from curio.envs.create import CREATE, CREATE2, BatteryParams, Body
from curio.envs.pen import Pen
from curio.envs.rooms import Rooms
from curio.envs.world import CreateState, CreateWorld, Layout, SensorNoise, WorldParams

__all__ = [
    "CREATE",
    "CREATE2",
    "PEN_CAMERA",
    "ROOMS_CAMERA",
    "BatteryParams",
    "Body",
    "Camera",
    "CreateState",
    "CreateWorld",
    "Env",
    "Layout",
    "Pen",
    "Rooms",
    "SensorNoise",
    "State",
    "WallSet",
    "WorldParams",
    "camera",
    "create",
    "geometry",
]

_brax.install()  # registered with brax now if it is imported, else when it is
