"""tdoa-swarm: a UAV swarm with TDOA receivers localising a moving radio emitter.

The numpy core (:mod:`tdoa_env.core`) is re-exported here. Importing the package registers
``tdoa_env/TdoaSwarm-v0`` with Gymnasium (``gymnasium.make`` and ``gymnasium.make_vec``) and
exposes the PettingZoo constructors :func:`parallel_env` and :func:`env`.
"""

import gymnasium as _gym

from .core import *  # noqa: F403
from .core import __all__ as _core_all
from .envs import TdoaSwarmEnv, TdoaSwarmParallelEnv, TdoaSwarmVectorEnv, env, parallel_env

__version__ = "0.1.0"
ENV_ID = "tdoa_env/TdoaSwarm-v0"

if ENV_ID not in _gym.registry:
    _gym.register(
        id=ENV_ID,
        entry_point="tdoa_env.envs:TdoaSwarmEnv",
        vector_entry_point="tdoa_env.envs:TdoaSwarmVectorEnv",
        max_episode_steps=100,  # the paper scenario: duration / dt = 6000 s / 60 s
    )


def _register_pettingzoo() -> None:
    """Register with PettingZoo's registry where the installed PettingZoo has one (1.27 does):
    ``pettingzoo.make("parallel" | "aec", "tdoa_env/TdoaSwarm-v0")``."""
    import pettingzoo

    register = getattr(pettingzoo, "register", None)
    registries = (getattr(pettingzoo, "parallel_registry", {}), getattr(pettingzoo, "aec_registry", {}))
    if not callable(register):  # pragma: no cover - older PettingZoo
        return
    if ENV_ID not in registries[0]:
        register("parallel", ENV_ID, entry_point="tdoa_env.envs:parallel_env")
    if ENV_ID not in registries[1]:
        register("aec", ENV_ID, entry_point="tdoa_env.envs:env")


_register_pettingzoo()

__all__ = list(_core_all) + ["ENV_ID", "TdoaSwarmEnv", "TdoaSwarmVectorEnv", "TdoaSwarmParallelEnv", "env",
                             "parallel_env"]
