"""stable-baselines3 agents: SB3 VecEnvs over the batched simulation, training with exact
checkpoints, and trained models as policies of the evaluation harness (needs the ``rl`` extra)."""

from .train import TrainConfig, train
from .vec_env import CentralVecEnv, ParallelVecEnv

__all__ = ["TrainConfig", "train", "CentralVecEnv", "ParallelVecEnv"]
