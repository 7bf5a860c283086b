"""Front-ends over the core: Gymnasium, native vector and PettingZoo environments."""

from .multi_env import TdoaMultiEmitterEnv, TdoaMultiEmitterParallelEnv, multi_env, multi_parallel_env
from .parallel_env import TdoaSwarmParallelEnv, env, parallel_env, raw_env
from .render import PLOTS_INSTALL, has_matplotlib, record_episode_gif, require_matplotlib, save_gif
from .swarm_env import TdoaSwarmEnv
from .vector_env import TdoaSwarmVectorEnv

__all__ = ["TdoaMultiEmitterEnv", "TdoaMultiEmitterParallelEnv", "multi_env", "multi_parallel_env",
           "TdoaSwarmEnv", "TdoaSwarmVectorEnv", "TdoaSwarmParallelEnv", "parallel_env", "env", "raw_env",
           "record_episode_gif", "save_gif", "PLOTS_INSTALL", "has_matplotlib", "require_matplotlib"]
