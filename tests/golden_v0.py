"""Records (``python tests/golden_v0.py``) and replays the v0 task ids' episodes for
``tests/test_golden.py``: for each v0 id, 25 steps of seeded random actions through
``gymnasium.make`` (the team reward, a digest of every observation and the infos' figures) and
through ``pettingzoo.make("parallel", ...)`` (every agent's reward). v0 ids never change (the
CHANGELOG's version policy): the recorded file is written once and only read after."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pettingzoo

import tdoa_env

PATH = Path(__file__).parent / "data" / "golden_v0.json"
STEPS = 25


def _digest(x: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(x, dtype=np.float32).tobytes()).hexdigest()[:16]


def v0_ids() -> list[str]:
    return sorted(i for i in tdoa_env.VARIANTS if i.endswith("-v0"))


def episode(env_id: str, seed: int = 7, **env_kwargs) -> dict:
    """``env_kwargs`` (such as ``compiled=True``) go to both makes: the episode must not change."""
    env = gym.make(env_id, **env_kwargs)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out: dict = {"obs": [_digest(obs)], "reward": [], "gdop": [], "fix_error_m": []}
    for _ in range(STEPS):
        obs, r, _, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        out["obs"].append(_digest(obs))
        out["reward"].append(float(r))
        out["gdop"].append(float(info["gdop"]))
        out["fix_error_m"].append(float(info["fix_error_m"]))
    par = pettingzoo.make("parallel", env_id, **env_kwargs)
    pobs, _ = par.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out["agent_reward"] = []
    for _ in range(STEPS):
        acts = {a: rng.uniform(-1, 1, par.action_space(a).shape).astype(np.float32) for a in par.agents}
        pobs, rew, *_ = par.step(acts)
        out["agent_reward"].append([float(rew[a]) for a in par.possible_agents])
    return out


if __name__ == "__main__":
    PATH.write_text(json.dumps({i: episode(i) for i in v0_ids()}, indent=0, allow_nan=True))
    print(f"wrote {PATH}")
