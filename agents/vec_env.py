"""stable-baselines3 VecEnvs over the batched simulation (no SuperSuit).

- :class:`CentralVecEnv`: ``n_envs`` copies of the centralised env (obs ``8 M + 11``, or
  ``(M, R)`` / ``(M, L)`` with ``observation="relative"`` / ``"local"``; action ``(M, 3)``, or
  ``(M, 4)`` with ``selection="action"``) in one batched simulation.
- :class:`ParallelVecEnv`: parameter sharing over the PettingZoo env: each agent of each of
  ``n_copies`` copies is one sub-env (``num_envs = n_copies * M``), obs per agent (own features
  first, or the ``(R,)`` relative or ``(L,)`` local features), action ``(3,)`` (``(4,)`` with
  ``selection="action"``: the last entry the agent's bid for the set), reward the team term
  minus the agent's own cost (``reward="penalised"``, the default) or the team term alone
  (``reward="accuracy"``), or with ``credit="difference"`` each agent's difference reward in place
  of the team term (:func:`tdoa_env.envs.interface.difference_rewards`; the logged episode
  return stays the shared one), and the agent's own ``cost`` in its info; with ``central_critic=True``
  each agent's observation is followed by the centralised state (:func:`tdoa_env.envs.interface.observe_with_state`, for
  :class:`agents.nets.CentralCriticPolicy`).

The observations are the envs' own (:func:`tdoa_env.envs.interface.observe`, the layout named
by ``observation``: ``"slots"``, ``"relative"`` or ``"local"``); ``selection`` is the envs'
(``"best"`` by default, ``"screened"``, or ``"action"``; ``"fixed"`` too).

Both follow SB3's conventions: ``reset()`` returns observations only; ``step`` returns
``(obs, rewards, dones, infos)``; a copy whose mission ends is reset at once, every one of its
sub-envs gets ``done = True``, ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"] = True`` (missions end by time, never by failure), and the
returned observation is the reset one. ``seed(s)`` makes copy i start its next episode with seed
``s + i`` (SuperSuit's wrapper loses both the seed and the truncation flag). ``get_state`` and
``set_state`` capture everything (simulation state, generators, step counters) for exact
checkpoint and resume.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from tdoa_env.core import ScenarioConfig, check_action, held_course_gdop
from tdoa_env.envs import interface as api

__all__ = ["CentralVecEnv", "ParallelVecEnv"]


class _BatchVecEnv(VecEnv):
    """Shared machinery: a batch of episode copies, SB3 autoreset and seeding."""

    per_agent = False

    def __init__(self, n_copies: int, config: ScenarioConfig | None, num_envs: int, action_space: spaces.Space,
                 observation: str = "slots", selection: str = "best",
                 observation_space: spaces.Box | None = None, reward: str = "penalised",
                 credit: str = "shared") -> None:
        if not isinstance(n_copies, int) or n_copies < 1:
            raise ValueError(f"n_copies must be an int >= 1, got {n_copies!r}")
        self.config = api.check_config(config)
        self.selection = api.check_selection(selection)
        self.reward = api.check_reward(reward)
        self.credit = api.check_credit(credit)
        if self.credit != "shared" and not self.per_agent:
            raise ValueError(f"credit={credit!r} is a per-agent signal: the centralised env has one reward (use "
                             "ParallelVecEnv)")
        self._width = api.action_width(self.selection)
        self.observation = api.check_observation(observation)
        self._layout = api.observation_layout(self.observation, self.per_agent)
        if observation_space is None:
            observation_space = api.observation_space_of(self.config, self.observation, self.per_agent)
        self.n_copies = n_copies
        self._batch = api.EpisodeBatch(self.config, n_copies, self.selection)
        self._pending_seeds: list[int | None] = [None] * n_copies
        self._episode_return = np.zeros(n_copies)
        self._episode_length = np.zeros(n_copies, dtype=np.int64)
        self._actions: np.ndarray | None = None
        self.render_mode = None
        super().__init__(num_envs, observation_space, action_space)

    # -- seeding and reset ----------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        if seed is None:
            self._pending_seeds = [None] * self.n_copies
        else:
            self._pending_seeds = [int(seed) + i for i in range(self.n_copies)]
        return [None if s is None else s for s in self._pending_seeds]

    def _apply_seeds(self, copies: Iterable[int]) -> None:
        for i in copies:
            if self._pending_seeds[i] is not None or self._batch.state is None:
                self._batch.seed(i, self._pending_seeds[i])
                self._pending_seeds[i] = None

    def reset(self) -> np.ndarray:
        everyone = np.arange(self.n_copies)
        self._apply_seeds(everyone)
        self._batch.reset(everyone)
        self._episode_return[:] = 0.0
        self._episode_length[:] = 0
        return self._observe()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._batch.state is None:
            raise RuntimeError("call reset() before step()")
        assert self._actions is not None
        motion, scores = api.split_action(self._motion(self._actions), self.selection)
        everyone = np.arange(self.n_copies)
        before = self._batch.state
        out = self._batch.step(everyone, motion, scores)
        step_rewards = api.rewards(self.config, out, self.reward)
        logged = self._rewards(step_rewards)[0]  # the episode return logged: the shared one
        state = self._batch.state
        if self.credit == "difference":
            step_rewards = api.rewards(self.config, out, self.reward, held_course_gdop(self.config, before, state))
        rewards, step_costs = self._rewards(step_rewards)
        done_copy = state.step >= self.config.n_steps
        self._episode_return += self._copy_reward(logged)
        self._episode_length += 1
        obs = self._observe()
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        batched = api.infos(self.config, state, out)
        for i in range(self.num_envs):
            c = self._copy_of(i)
            infos[i].update(gdop=float(batched["gdop"][c]), fix_error_m=float(batched["fix_error_m"][c]),
                            cost=float(step_costs[i]))
        dones = np.repeat(done_copy, self.num_envs // self.n_copies)
        if done_copy.any():
            finished = np.flatnonzero(done_copy)
            for i in np.flatnonzero(dones):
                c = self._copy_of(i)
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = True
                infos[i]["episode"] = {"r": float(self._episode_return[c]), "l": int(self._episode_length[c])}
            self._apply_seeds(finished)
            self._batch.reset(finished)
            self._episode_return[finished] = 0.0
            self._episode_length[finished] = 0
            obs = self._observe()
        return obs, rewards.astype(np.float32), dones, infos

    # -- checkpointing ---------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue exactly (picklable)."""
        return copy.deepcopy({
            "state": self._batch.state, "last": self._batch.last,
            "rngs": [g.bit_generator.state for g in self._batch.rngs],
            "pending": self._pending_seeds, "ret": self._episode_return, "len": self._episode_length,
        })

    def set_state(self, saved: dict[str, Any]) -> None:
        saved = copy.deepcopy(saved)
        self._batch.state, self._batch.last = saved["state"], saved["last"]
        for g, s in zip(self._batch.rngs, saved["rngs"], strict=True):
            g.bit_generator.state = s
        self._pending_seeds = saved["pending"]
        self._episode_return, self._episode_length = saved["ret"], saved["len"]

    # -- the rest of SB3's VecEnv API ---------------------------------------------------------
    def close(self) -> None:
        return None

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    # -- per front-end ---------------------------------------------------------------------
    def _copy_of(self, i: int) -> int:
        raise NotImplementedError

    def _observe(self) -> np.ndarray:
        raise NotImplementedError

    def _motion(self, actions: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _rewards(self, r: api.Rewards) -> tuple[np.ndarray, np.ndarray]:
        """(rewards, costs) per sub-env."""
        raise NotImplementedError

    def _copy_reward(self, rewards: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class CentralVecEnv(_BatchVecEnv):
    """``n_envs`` centralised envs as one SB3 VecEnv; see the module doc."""

    def __init__(self, n_envs: int = 8, config: ScenarioConfig | None = None, observation: str = "slots",
                 selection: str = "best", reward: str = "penalised", credit: str = "shared") -> None:
        cfg = api.check_config(config)
        act = api.central_action_space(cfg, api.check_selection(selection), False)
        super().__init__(n_envs, cfg, n_envs, act, observation, selection, reward=reward, credit=credit)

    def _copy_of(self, i: int) -> int:
        return i

    def _observe(self) -> np.ndarray:
        return self._batch.observe(self._layout)

    def _motion(self, actions: np.ndarray) -> np.ndarray:
        return check_action(actions, (self.n_copies, self.config.n_uavs, self._width), name="actions")

    def _rewards(self, r: api.Rewards) -> tuple[np.ndarray, np.ndarray]:
        return r.team, r.cost

    def _copy_reward(self, rewards: np.ndarray) -> np.ndarray:
        return rewards


class ParallelVecEnv(_BatchVecEnv):
    """Parameter sharing: every agent of ``n_copies`` PettingZoo-env copies is one sub-env
    (index ``copy * M + agent``); see the module doc."""

    per_agent = True

    def __init__(self, n_copies: int = 2, config: ScenarioConfig | None = None, observation: str = "slots",
                 selection: str = "best", central_critic: bool = False, reward: str = "penalised",
                 credit: str = "shared") -> None:
        cfg = api.check_config(config)
        act = spaces.Box(-1.0, 1.0, (api.action_width(api.check_selection(selection)),), dtype=np.float32)
        self.n_agents = cfg.n_uavs
        if not isinstance(central_critic, bool):
            raise ValueError(f"central_critic must be a bool, got {central_critic!r}")
        self.central_critic = central_critic
        # own observation, then the centralised state (observe_with_state)
        space = api.observation_space_of(cfg, observation, True, with_state=True) if central_critic else None
        super().__init__(n_copies, cfg, n_copies * cfg.n_uavs, act, observation, selection, space, reward, credit)

    def _copy_of(self, i: int) -> int:
        return i // self.n_agents

    def _observe(self) -> np.ndarray:
        if self.central_critic:
            return api.observe_with_state(self.config, self._batch.view(), self.observation).reshape(self.num_envs, -1)
        return self._batch.observe(self._layout).reshape(self.num_envs, -1)

    def _motion(self, actions: np.ndarray) -> np.ndarray:
        a = check_action(actions, (self.num_envs, self._width), name="actions")
        return a.reshape(self.n_copies, self.n_agents, self._width)

    def _rewards(self, r: api.Rewards) -> tuple[np.ndarray, np.ndarray]:
        return r.agents.reshape(-1), r.agent_costs.reshape(-1)

    def _copy_reward(self, rewards: np.ndarray) -> np.ndarray:
        return rewards.reshape(self.n_copies, self.n_agents).mean(1)
