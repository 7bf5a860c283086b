"""tdoa-swarm: a UAV swarm with TDOA receivers localising a moving radio emitter.

The numpy core (:mod:`tdoa_env.core`) is re-exported here. Importing the package registers
``tdoa_env/TdoaSwarm-v0`` and the other task variants (:data:`VARIANTS`) with Gymnasium
(``gymnasium.make`` and ``gymnasium.make_vec``) and PettingZoo (``pettingzoo.make``), and
exposes the PettingZoo constructors :func:`parallel_env` and :func:`env`.
"""

import gymnasium as _gym

from .core import *  # noqa: F403
from .core import __all__ as _core_all
from .envs import TdoaSwarmEnv, TdoaSwarmParallelEnv, TdoaSwarmVectorEnv, env, parallel_env, record_episode_gif

__version__ = "0.1.0"
ENV_ID = "tdoa_env/TdoaSwarm-v0"

VARIANTS: dict[str, dict] = {
    ENV_ID: {},
    "tdoa_env/TdoaSwarmSmall-v0": {"config": "swarm8"},
    "tdoa_env/TdoaSwarmLarge-v0": {"config": "swarm100", "selection": "screened"},
    "tdoa_env/TdoaSwarmManoeuvring-v0": {"config": "manoeuvring"},
    "tdoa_env/TdoaSwarmRangeNoise-v0": {"config": "range-noise"},
    "tdoa_env/TdoaSwarmNoFly-v0": {"config": "no-fly"},
    "tdoa_env/TdoaSwarmPartial-v0": {"config": "partial", "observation": "local", "selection": "action"},
}
"""The task variants, id -> the env arguments behind it (a preset of ``tdoa_env/scenarios/``
and, for the 100-UAV task, the screened selection: a full ranking every 10 steps; for the
partially observed task, the local observation, nothing beyond ``comm_range``, and the set
chosen by the agents' bids, ``selection="action"``). Each id is
registered with Gymnasium (``gymnasium.make``, ``make_vec``) and PettingZoo (``pettingzoo.make``);
its episode length is its preset's ``n_steps``. CHANGELOG.md's version policy: any change to an
id's task bumps its version. ``TdoaSwarm-v0`` is the paper's task, unchanged."""


def _steps(kwargs: dict) -> int:
    from .core import ScenarioConfig as _Config

    return _Config.from_spec(kwargs.get("config", "paper")).n_steps


for _id, _kwargs in VARIANTS.items():
    if _id not in _gym.registry:
        _gym.register(
            id=_id,
            entry_point="tdoa_env.envs:TdoaSwarmEnv",
            vector_entry_point="tdoa_env.envs:TdoaSwarmVectorEnv",
            max_episode_steps=_steps(_kwargs),  # duration / dt: 100 for the paper's 6000 s / 60 s
            kwargs=dict(_kwargs),
        )


def _register_pettingzoo() -> None:
    """Register every variant with PettingZoo's registry where the installed PettingZoo has one
    (1.27 does): ``pettingzoo.make("parallel" | "aec", "tdoa_env/TdoaSwarm-v0")``."""
    import pettingzoo

    register = getattr(pettingzoo, "register", None)
    registries = (getattr(pettingzoo, "parallel_registry", {}), getattr(pettingzoo, "aec_registry", {}))
    if not callable(register):  # pragma: no cover - older PettingZoo
        return
    for env_id, kwargs in VARIANTS.items():
        if env_id not in registries[0]:
            register("parallel", env_id, entry_point="tdoa_env.envs:parallel_env", kwargs=dict(kwargs))
        if env_id not in registries[1]:
            register("aec", env_id, entry_point="tdoa_env.envs:env", kwargs=dict(kwargs))


_register_pettingzoo()

__all__ = list(_core_all) + ["ENV_ID", "VARIANTS", "TdoaSwarmEnv", "TdoaSwarmVectorEnv", "TdoaSwarmParallelEnv", "env",
                             "parallel_env", "record_episode_gif"]
