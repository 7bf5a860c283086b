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
(``"best"`` by default, ``"screened"``, or ``"action"``; ``"fixed"`` too). ``compiled=True``
steps with the compiled simulation step where it covers the scenario (the envs' ``compiled``).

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
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from tdoa_env.core import ScenarioDistribution, check_action
from tdoa_env.envs import interface as api

__all__ = ["CentralVecEnv", "ParallelVecEnv", "SB3VecEnvPlumbing"]


class SB3VecEnvPlumbing:
    """The parts of SB3's ``VecEnv`` API a batched env of ``n_copies`` episode copies answers the
    same way for every sub-env (one object behind them all): reset (its ``_reset_copies`` of every
    copy, then ``_observe``), the action handed to ``step_wait``, attributes, methods, wrappers,
    close."""

    num_envs: int
    n_copies: int
    _actions: np.ndarray | None

    def _reset_copies(self, copies: np.ndarray) -> None:
        raise NotImplementedError

    def _observe(self) -> np.ndarray:
        raise NotImplementedError

    def reset(self) -> np.ndarray:
        self._reset_copies(np.arange(self.n_copies))
        return self._observe()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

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


class _BatchVecEnv(SB3VecEnvPlumbing, VecEnv):
    """Shared machinery: a batch of episode copies, SB3 autoreset and seeding.

    The copies run in parts (:class:`~tdoa_env.envs.interface.EpisodeBatch` each): one part of
    every copy for one scenario; one part per copy for a scenario distribution, each copy
    drawing its own scenario at its resets."""

    per_agent = False

    def __init__(self, n_copies: int, config: Any, num_envs: int, action_space: spaces.Space,
                 observation: str = "slots", selection: str = "best",
                 observation_space: spaces.Box | None = None, reward: str = "penalised",
                 credit: str = "shared", compiled: bool = False) -> None:
        if not isinstance(n_copies, int) or n_copies < 1:
            raise ValueError(f"n_copies must be an int >= 1, got {n_copies!r}")
        self.scenario = api.check_scenario(config, sizes=True)
        self.config = self.scenario.space_config  # the spaces' (a distribution's largest swarm)
        self.selection = api.check_selection(selection)
        self.reward = api.check_reward(reward)
        self.credit = api.check_credit(credit, self.selection, self.scenario)
        if self.credit != "shared" and not self.per_agent:
            raise ValueError(f"credit={credit!r} is a per-agent signal: the centralised env has one reward (use "
                             "ParallelVecEnv)")
        self._width = api.action_width(self.selection)
        self.observation = api.check_observation(observation)
        self._layout = api.observation_layout(self.observation, self.per_agent)
        if observation_space is None:
            observation_space = api.observation_space_of(self.config, self.observation, self.per_agent)
        self.n_copies = n_copies
        if self.distribution:
            self._parts = [(api.EpisodeBatch(self.scenario, 1, self.selection, compiled), np.array([i]))
                           for i in range(n_copies)]
        else:
            self._parts = [(api.EpisodeBatch(self.config, n_copies, self.selection, compiled), np.arange(n_copies))]
        self._pending_seeds: list[int | None] = [None] * n_copies
        self._episode_return = np.zeros(n_copies)
        self._episode_length = np.zeros(n_copies, dtype=np.int64)
        self._actions: np.ndarray | None = None
        self.render_mode = None
        super().__init__(num_envs, observation_space, action_space)

    @property
    def distribution(self) -> bool:
        """Whether the copies draw their scenarios from a distribution."""
        return isinstance(self.scenario, ScenarioDistribution)

    @property
    def started(self) -> bool:
        return all(batch.state is not None for batch, _ in self._parts)

    # -- seeding and reset ----------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        if seed is None:
            self._pending_seeds = [None] * self.n_copies
        else:
            self._pending_seeds = [int(seed) + i for i in range(self.n_copies)]
        return [None if s is None else s for s in self._pending_seeds]

    def _reset_copies(self, copies: np.ndarray) -> None:
        """Reseed (where a seed is pending or the copy never ran) and reset ``copies``."""
        for batch, members in self._parts:
            rows = np.flatnonzero(np.isin(members, copies))
            if not len(rows):
                continue
            for r in rows:
                c = int(members[r])
                if self._pending_seeds[c] is not None or batch.state is None:
                    batch.seed(int(r), self._pending_seeds[c])
                    self._pending_seeds[c] = None
            batch.reset(rows)
        self._episode_return[copies] = 0.0
        self._episode_length[copies] = 0

    def step_wait(self):
        if not self.started:
            raise RuntimeError("call reset() before step()")
        assert self._actions is not None
        motion, scores = api.split_action(self._motion(self._actions), self.selection)
        rewards = np.zeros(self.num_envs)
        costs = np.zeros(self.num_envs)
        logged = np.zeros(self.n_copies)
        done_copy = np.zeros(self.n_copies, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for batch, members in self._parts:
            cfg, m = batch.cfg, batch.cfg.n_uavs
            rows = np.arange(len(members))
            before = batch.state
            out = batch.step(rows, motion[members][:, :m], None if scores is None else scores[members][:, :m])
            step_rewards = api.rewards(cfg, out, self.reward, compiled=batch.compiled)
            logged[members] = self._copy_reward(self._rewards(step_rewards)[0], m)  # the shared one
            state = batch.state
            if self.credit != "shared":
                step_rewards = api.credited_rewards(cfg, out, self.reward, self.credit, before, state,
                                                    None if scores is None else scores[members][:, :m],
                                                    batch.compiled)
            part_rewards, part_costs = self._rewards(step_rewards)
            subs = self._subs(members, m)
            rewards[subs], costs[subs] = part_rewards, part_costs
            done_copy[members] = state.step >= cfg.n_steps
            batched = api.infos(cfg, state, out)
            for r, c in enumerate(members):
                for i in self._subs(np.array([c])):
                    infos[i].update(gdop=float(batched["gdop"][r]), fix_error_m=float(batched["fix_error_m"][r]),
                                    cost=float(costs[i]))
        self._episode_return += logged
        self._episode_length += 1
        obs = self._observe()
        dones = np.repeat(done_copy, self.num_envs // self.n_copies)
        if done_copy.any():
            finished = np.flatnonzero(done_copy)
            real = np.zeros(self.num_envs, dtype=bool)
            for batch, members in self._parts:
                real[self._subs(members, batch.cfg.n_uavs)] = True
            for i in np.flatnonzero(dones):
                c = self._copy_of(i)
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = True
                if real[i]:  # a padded sub-env logs no episode: each copy weighs by its swarm's agents
                    infos[i]["episode"] = {"r": float(self._episode_return[c]), "l": int(self._episode_length[c])}
            self._reset_copies(finished)
            obs = self._observe()
        return obs, rewards.astype(np.float32), dones, infos

    # -- checkpointing ---------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue exactly (picklable): each part's state, its episodes'
        scenarios and their generators whole (a generator's pickle keeps its seed sequence's
        spawn count, which the drawn scenarios and the support draws follow)."""
        return copy.deepcopy({
            "parts": [{"state": b.state, "last": b.last, "cfg": b.cfg, "rngs": b.rngs} for b, _ in self._parts],
            "pending": self._pending_seeds, "ret": self._episode_return, "len": self._episode_length,
        })

    def set_state(self, saved: dict[str, Any]) -> None:
        saved = copy.deepcopy(saved)
        if "parts" not in saved:  # a checkpoint of before the parts: one batch, the generators' bit states set
            batch = self._parts[0][0]  # into this env's own (their seed sequences as the old code kept them)
            for g, st in zip(batch.rngs, saved["rngs"], strict=True):
                g.bit_generator.state = st
            saved["parts"] = [{"state": saved["state"], "last": saved["last"], "cfg": batch.cfg,
                               "rngs": batch.rngs}]
        for (batch, _), part in zip(self._parts, saved["parts"], strict=True):
            batch.state, batch.last, batch.cfg = part["state"], part["last"], part["cfg"]
            batch.rngs = list(part["rngs"])
        self._pending_seeds = saved["pending"]
        self._episode_return, self._episode_length = saved["ret"], saved["len"]

    # -- per front-end ---------------------------------------------------------------------
    def _copy_of(self, i: int) -> int:
        raise NotImplementedError

    def _subs(self, copies: np.ndarray, m: int | None = None) -> np.ndarray:
        """The sub-env indices of ``copies`` (of their first ``m`` agents; all with None)."""
        raise NotImplementedError

    def _motion(self, actions: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _rewards(self, r: api.Rewards) -> tuple[np.ndarray, np.ndarray]:
        """(rewards, costs) per sub-env of a part."""
        raise NotImplementedError

    def _copy_reward(self, rewards: np.ndarray, m: int) -> np.ndarray:
        raise NotImplementedError


class CentralVecEnv(_BatchVecEnv):
    """``n_envs`` centralised envs as one SB3 VecEnv; see the module doc. A scenario
    distribution may not vary the swarm size here (the action is (M, 3))."""

    def __init__(self, n_envs: int = 8, config: Any = None, observation: str = "slots",
                 selection: str = "best", reward: str = "penalised", credit: str = "shared",
                 compiled: bool = False) -> None:
        scenario = api.check_scenario(config)
        cfg = scenario.space_config
        act = api.central_action_space(cfg, api.check_selection(selection), False)
        super().__init__(n_envs, scenario, n_envs, act, observation, selection, reward=reward, credit=credit,
                         compiled=compiled)

    def _copy_of(self, i: int) -> int:
        return i

    def _subs(self, copies: np.ndarray, m: int | None = None) -> np.ndarray:
        return np.asarray(copies)

    def _observe(self) -> np.ndarray:
        return np.concatenate([batch.observe(self._layout) for batch, _ in self._parts])

    def _motion(self, actions: np.ndarray) -> np.ndarray:
        return check_action(actions, (self.n_copies, self.config.n_uavs, self._width), name="actions")

    def _rewards(self, r: api.Rewards) -> tuple[np.ndarray, np.ndarray]:
        return r.team, r.cost

    def _copy_reward(self, rewards: np.ndarray, m: int) -> np.ndarray:
        return rewards


class ParallelVecEnv(_BatchVecEnv):
    """Parameter sharing: every agent of ``n_copies`` PettingZoo-env copies is one sub-env
    (index ``copy * M + agent``); see the module doc.

    With a scenario distribution that varies the swarm size (a size-agnostic observation only),
    every copy has the largest size's M sub-envs (:attr:`ScenarioDistribution.n_uavs`) and a
    copy of a smaller swarm pads: its sub-envs past its own M observe zeros, get reward 0 and
    cost 0, log no episode, and their actions are dropped. SB3's buffers keep their steps, and
    they are not masked out of the losses: PPO's advantage normalisation counts them (advantage
    ~0) and its value loss fits V of the zero observation on them, so they dilute each update
    by their share of the batch (largest swarm 24: a copy of 8 is two thirds padding)."""

    per_agent = True

    def __init__(self, n_copies: int = 2, config: Any = None, observation: str = "slots",
                 selection: str = "best", central_critic: bool = False, reward: str = "penalised",
                 credit: str = "shared", compiled: bool = False) -> None:
        scenario = api.check_scenario(config, sizes=True)
        cfg = scenario.space_config
        if scenario.varies("n_uavs") and (
                not api.OBSERVATION_SPECS[api.check_observation(observation)].size_agnostic or central_critic):
            raise ValueError(f"config: a distribution over n_uavs needs a size-agnostic observation without "
                             f"central_critic (every swarm size in one network), got observation={observation!r}"
                             + (", central_critic=True" if central_critic else ""))
        act = spaces.Box(-1.0, 1.0, (api.action_width(api.check_selection(selection)),), dtype=np.float32)
        self.n_agents = cfg.n_uavs
        if not isinstance(central_critic, bool):
            raise ValueError(f"central_critic must be a bool, got {central_critic!r}")
        self.central_critic = central_critic
        # own observation, then the centralised state (observe_with_state)
        space = api.observation_space_of(cfg, observation, True, with_state=True) if central_critic else None
        super().__init__(n_copies, scenario, n_copies * cfg.n_uavs, act, observation, selection, space, reward,
                         credit, compiled)

    def _copy_of(self, i: int) -> int:
        return i // self.n_agents

    def _subs(self, copies: np.ndarray, m: int | None = None) -> np.ndarray:
        agents = np.arange(self.n_agents if m is None else m)
        return (np.asarray(copies)[:, None] * self.n_agents + agents).reshape(-1)

    def _observe(self) -> np.ndarray:
        shape = self.observation_space.shape
        assert shape is not None
        obs = np.zeros((self.n_copies, self.n_agents, *shape), dtype=np.float32)
        for batch, members in self._parts:
            if self.central_critic:
                part = api.observe_with_state(batch.cfg, batch.view(), self.observation, batch.compiled)
            else:
                part = batch.observe(self._layout)
            obs[members, :part.shape[1]] = part.reshape(len(members), part.shape[1], -1)
        return obs.reshape(self.num_envs, -1)

    def _motion(self, actions: np.ndarray) -> np.ndarray:
        a = check_action(actions, (self.num_envs, self._width), name="actions")
        return a.reshape(self.n_copies, self.n_agents, self._width)

    def _rewards(self, r: api.Rewards) -> tuple[np.ndarray, np.ndarray]:
        return r.agents.reshape(-1), r.agent_costs.reshape(-1)

    def _copy_reward(self, rewards: np.ndarray, m: int) -> np.ndarray:
        return rewards.reshape(-1, m).mean(1)
