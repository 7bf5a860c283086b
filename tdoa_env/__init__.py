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
from .envs import (
    TdoaMultiEmitterEnv,
    TdoaMultiEmitterParallelEnv,
    TdoaSwarmEnv,
    TdoaSwarmParallelEnv,
    TdoaSwarmVectorEnv,
    env,
    parallel_env,
    record_episode_gif,
)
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


def register_task(spec: TaskSpec) -> TaskSpec:
    """Add a task to the registry and register its id with Gymnasium (``gymnasium.make``,
    ``make_vec``) and PettingZoo (``pettingzoo.make``, 1.27 and later; the envs carry their own
    ``metadata["name"]``, :attr:`TaskSpec.pettingzoo_name`): the one step that makes a task
    appear everywhere (:data:`VARIANTS`, the benchmark's variants and the CLI's choices read
    :data:`TASKS` when they run). Every built-in id is registered by this function.

    ``ValueError`` for an id or a (name, version) pair already taken by another spec, or a spec
    whose preset, observation, selection or reward the envs refuse. Returns ``spec``."""
    import functools

    import pettingzoo

    from .core import ScenarioDistribution as _Distribution
    from .envs.interface import check_observation, check_reward, check_selection
    from .envs.multi_env import named_multi_aec_env, named_multi_parallel_env
    from .envs.parallel_env import named_aec_env, named_parallel_env

    if not isinstance(spec, TaskSpec):
        raise ValueError(f"spec must be a TaskSpec, got {type(spec).__name__}")
    same = [s for s in TASKS.values() if (s.id == spec.id or (s.name, s.version) == (spec.name, spec.version))]
    if same and same != [spec]:
        raise ValueError(f"task {spec.id} ({spec.name!r} v{spec.version}) is taken by {same[0]!r}")
    cfg = spec.scenario.space_config  # a distribution's: the spaces' and the episode length's
    check_observation(spec.observation)
    check_selection(spec.selection)
    check_reward(spec.reward)
    several = cfg.n_emitters > 1  # the several-emitter envs (docs/emitters.md)
    if several and spec.selection != "best":
        raise ValueError(f"task {spec.id}: a scenario of several emitters takes selection 'best' (the channel "
                         f"mode's joint sets), got {spec.selection!r}")
    TASKS[spec.id] = spec
    VARIANTS[spec.id] = spec.env_kwargs()
    if spec.id not in _gym.registry:
        _gym.register(id=spec.id, entry_point="tdoa_env.envs:TdoaMultiEmitterEnv" if several else
                      "tdoa_env.envs:TdoaSwarmEnv",
                      # the native vector env flies one scenario in every copy: a task on a
                      # distribution is vectorised by Gymnasium's sync mode (make_vec's default then)
                      vector_entry_point=None if several or isinstance(spec.scenario, _Distribution)
                      else "tdoa_env.envs:TdoaSwarmVectorEnv",
                      max_episode_steps=cfg.n_steps,  # duration / dt: 100 for the paper's 6000 s / 60 s
                      kwargs=spec.env_kwargs())
    kwargs = spec.env_kwargs(per_agent=True)
    par, aec = (named_multi_parallel_env, named_multi_aec_env) if several else (named_parallel_env, named_aec_env)
    if spec.id not in pettingzoo.parallel_registry:
        pettingzoo.register("parallel", spec.id, entry_point=functools.partial(par, spec.pettingzoo_name),
                            kwargs=dict(kwargs))
    if spec.id not in pettingzoo.aec_registry:
        pettingzoo.register("aec", spec.id, entry_point=functools.partial(aec, spec.pettingzoo_name),
                            kwargs=dict(kwargs))
    return spec


for _spec in list(TASKS.values()):
    register_task(_spec)

__all__ = list(_core_all) + ["ENV_ID", "VARIANTS", "TASKS", "TaskSpec", "task", "register_task", "TdoaSwarmEnv",
                             "TdoaMultiEmitterEnv", "TdoaMultiEmitterParallelEnv",
                             "TdoaSwarmVectorEnv",
                             "TdoaSwarmParallelEnv", "env", "parallel_env", "record_episode_gif"]
