"""tdoa-swarm: a UAV swarm with TDOA receivers localising a moving radio emitter.

The numpy core (:mod:`tdoa_env.core`) is re-exported here. Importing the package registers
``tdoa_env/TdoaSwarm-v0``, ``-v1`` and the other task variants (:data:`VARIANTS`, from the task
registry :data:`TASKS`) with Gymnasium
(``gymnasium.make`` and ``gymnasium.make_vec``) and PettingZoo (``pettingzoo.make``), and
exposes the PettingZoo constructors :func:`parallel_env` and :func:`env`.
"""

import gymnasium as _gym

from .core import *  # noqa: F403
from .core import __all__ as _core_all
from .envs import TdoaSwarmEnv, TdoaSwarmParallelEnv, TdoaSwarmVectorEnv, env, parallel_env, record_episode_gif
from .tasks import TASKS, TaskSpec, task

__version__ = "0.1.0"
ENV_ID = "tdoa_env/TdoaSwarm-v0"

VARIANTS: dict[str, dict] = {i: spec.env_kwargs() for i, spec in TASKS.items()}
"""Every registered id -> the Gymnasium env arguments behind it (:meth:`TaskSpec.env_kwargs`
of :data:`TASKS`, the task registry, :mod:`tdoa_env.tasks`): a preset of
``tdoa_env/scenarios/`` and, for the 100-UAV task, the screened selection (a full ranking every
10 steps); for the partially observed task, the local observation (nothing beyond
``comm_range``) and the set chosen by the agents' bids (``selection="action"``); for every v1
id ``reward="accuracy"`` (the constraints as costs, ``info["cost"]``) and ``flat_action=True``.
Each id is registered with Gymnasium (``gymnasium.make``, ``make_vec``) and PettingZoo
(``pettingzoo.make``); its episode length is its preset's ``n_steps``. CHANGELOG.md's version
policy: any change to an id's task bumps its version. ``TdoaSwarm-v0`` is the paper's task,
unchanged; ``TdoaSwarm-v1`` the same scenario as a constrained MDP."""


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
    """Register every variant with PettingZoo's registry (1.27 and later; the dependency's
    floor): ``pettingzoo.make("parallel" | "aec", "tdoa_env/TdoaSwarm-v0")``. Each id's envs
    carry its own ``metadata["name"]`` (:attr:`TaskSpec.pettingzoo_name`)."""
    import functools

    import pettingzoo

    from .envs.parallel_env import named_aec_env, named_parallel_env

    for env_id, spec in TASKS.items():
        kwargs = spec.env_kwargs(per_agent=True)
        if env_id not in pettingzoo.parallel_registry:
            pettingzoo.register("parallel", env_id, entry_point=functools.partial(named_parallel_env,
                                spec.pettingzoo_name), kwargs=dict(kwargs))
        if env_id not in pettingzoo.aec_registry:
            pettingzoo.register("aec", env_id, entry_point=functools.partial(named_aec_env, spec.pettingzoo_name),
                                kwargs=dict(kwargs))


_register_pettingzoo()

__all__ = list(_core_all) + ["ENV_ID", "VARIANTS", "TASKS", "TaskSpec", "task", "TdoaSwarmEnv", "TdoaSwarmVectorEnv",
                             "TdoaSwarmParallelEnv", "env", "parallel_env", "record_episode_gif"]
