"""curio.envs: pure-JAX 2D worlds of an iRobot Create with a webcam, with brax's `Env` API.

    from curio import envs
    env = envs.Pen()                      # seed A's pen, 120×160 colour camera
    env = envs.Rooms(fixed_start=True)    # seed B's corridor with six rooms, 64×64 grey camera
    state = env.reset(jax.random.PRNGKey(0))
    state = env.step(state, jnp.array([0.2, 0.2]))   # Drive Direct [left, right] in m/s

Both are registered with brax as "curio_pen" and "curio_rooms" (`brax.envs.get_environment`).
"""

from curio.envs import camera, create, geometry

# before the worlds, which import brax: MJX's Warp lines dropped, a missing brax one clear line
from curio.envs._brax import brax_envs as _brax_envs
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
    "Layout",
    "Pen",
    "Rooms",
    "SensorNoise",
    "WallSet",
    "WorldParams",
    "camera",
    "create",
    "geometry",
]

_brax_envs.register_environment("curio_pen", Pen)
_brax_envs.register_environment("curio_rooms", Rooms)
