"""stable-baselines3 agents: SB3 VecEnvs over the batched simulation, training with exact
checkpoints, trained models as policies of the evaluation harness, and the ``tdoa-swarm`` command
line (the top layer). Training and models need the ``rl`` extra; its names are imported on first
use, so that ``tdoa-swarm compare`` runs on the core install."""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["TrainConfig", "train", "CentralVecEnv", "ParallelVecEnv", "ModelPolicy", "model_method"]

_WHERE = {"TrainConfig": "config", "train": "train", "CentralVecEnv": "vec_env", "ParallelVecEnv": "vec_env",
          "ModelPolicy": "policy", "model_method": "policy"}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
