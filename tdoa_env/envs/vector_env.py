"""A native batched Gymnasium VectorEnv: N episodes in one numpy simulation."""

from __future__ import annotations

import copy
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..core import ScenarioConfig, SwarmView, check_action
from ..core._util import real_array
from . import interface as api
from .render import Recorder


class TdoaSwarmVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~tdoa_env.envs.swarm_env.TdoaSwarmEnv` simulated as one batch.

    ## Spaces

    | | space |
    |---|---|
    | action | ``Box(-1, 1, (N, M, 3 or 4), float32)``: the single env's per copy (a flat ``(N, M * 3)`` is accepted) |
    | observation | ``Box(-10, 10, (N, 8 M + 11 [+ 3]), float32)``: the single env's table per copy |
    | | ``(N, M, R)`` with ``observation="relative"``, ``(N, M, L)`` with ``"local"`` |

    ## Rewards, episode end, info

    The single env's reward per copy, ``(N,)`` (``reward`` chooses it, as there), and its
    ``info["cost"]`` per copy. Copies never terminate; each truncates at
    ``max_episode_steps`` or at the mission's end. Autoreset is ``NEXT_STEP``: the step after a
    copy ends resets it, ignores its action and returns reward 0. Infos are the single env's
    entries batched (arrays with leading axis N) with a ``_key`` mask each (the Gymnasium
    vector convention).

    Seeding: ``reset(seed=s)`` seeds copy i with ``s + i`` (a list seeds each copy), the same
    generators ``SyncVectorEnv`` gives N single envs, so the trajectories are step for step those
    of N single envs (``tests/test_envs.py`` checks it). Autoresets continue each copy's generator.

    ## Arguments

    - ``num_envs``: N >= 1.
    - ``config``, ``selection``, ``privileged``, ``observation``, ``flat_action``, ``reward``, ``compiled``: as
      for the single env.
    - ``threads``: with ``compiled=True``, the threads that step parts of the batch (the compiled
      motion, ranking, measurement and fix release the GIL; the same episodes at any count, tested)
      where the compiled step covers the scenario (``tdoa_env.core.compiled_covers``; elsewhere
      one thread steps). Default 1. They take the machine's other cores: leave 1 beside a
      training that uses them.
    - ``max_episode_steps``: truncation length (``gymnasium.make_vec`` passes the registered 100;
      default ``config.n_steps``). Copies also truncate when the mission ends.
    - ``render_mode``: ``None`` or ``"rgb_array"`` (renders copy 0).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        num_envs: int = 1,
        config: ScenarioConfig | None = None,
        selection: str = "best",
        privileged: bool = False,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        observation: str = "slots",
        flat_action: bool = False,
        reward: str = "penalised",
        compiled: bool = False,
        threads: int = 1,
    ) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if not isinstance(threads, (int, np.integer)) or isinstance(threads, bool) or threads < 1:
            raise ValueError(f"threads must be an int >= 1, got {threads!r}")
        if threads > 1 and compiled is not True:
            raise ValueError(f"threads={threads} steps parts of the batch on the compiled step: it needs compiled=True")
        self._threads = int(threads)
        self._pool = self._thread_pool()
        scenario, self.selection, self.privileged, self.render_mode = api.check_common(
            config, selection, privileged, render_mode, self.metadata["render_modes"])
        self.config = api.check_config(scenario)  # one scenario for every copy (a distribution: ParallelVecEnv)
        self.reward = api.check_reward(reward)
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps) if max_episode_steps is not None else self.config.n_steps
        if self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.observation = api.check_observation(observation)
        self._layout = api.observation_layout(self.observation, per_agent=False)
        m = self.config.n_uavs
        self._action_shape = (m, api.action_width(self.selection))
        self.single_action_space = api.central_action_space(self.config, self.selection, flat_action)
        self.single_observation_space = api.observation_space_of(self.config, self.observation, False,
                                                                 self.privileged)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._batch = api.EpisodeBatch(self.config, self.num_envs, self.selection, compiled, self._pool)
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._recorder = Recorder(self.config, self.render_mode)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list must have {self.num_envs} entries, got {len(seeds)}")
        for i, s in enumerate(seeds):
            if s is not None or self._batch.state is None:
                self._batch.seed(i, s)
        everyone = np.arange(self.num_envs)
        self._batch.reset(everyone, options)
        self._elapsed[:] = 0
        self._autoreset[:] = False
        return self._observe(), self._infos(everyone)

    def step(self, actions):
        if self._batch.state is None:
            raise RuntimeError("call reset() before step()")
        a = real_array("actions", actions)
        expect = (self.num_envs,) + self._action_shape
        if a.shape != expect:
            if a.shape == (self.num_envs, int(np.prod(self._action_shape))):
                a = a.reshape(expect)
            else:
                raise ValueError(f"actions must have shape {expect}, got {a.shape}"
                                 + api.action_hint(a.shape, self.selection, self.config.n_uavs))
        rewards = np.zeros(self.num_envs)
        stepping = np.flatnonzero(~self._autoreset)
        resetting = np.flatnonzero(self._autoreset)
        if len(stepping):
            act = check_action(a[stepping], (len(stepping),) + self._action_shape, name="actions")
            motion, scores = api.split_action(act, self.selection)
            out = self._batch.step(stepping, motion, scores)
            rewards[stepping] = api.rewards(self.config, out, self.reward, compiled=self._batch.compiled).team
            self._elapsed[stepping] += 1
        if len(resetting):
            self._batch.reset(resetting)
            self._elapsed[resetting] = 0
        state = self._batch.state
        last = self._batch.last
        assert state is not None and last is not None
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = (self._elapsed >= self.max_episode_steps) | (state.step >= self.config.n_steps)
        truncated[resetting] = False
        self._autoreset = terminated | truncated
        return self._observe(), rewards, terminated, truncated, self._infos(np.arange(self.num_envs))

    def _observe(self) -> np.ndarray:
        return self._batch.observe(self._layout, self.privileged)

    def _infos(self, indices: np.ndarray) -> dict[str, Any]:
        """The single env's infos batched, each with its ``_key`` mask (Gymnasium's convention)."""
        info: dict[str, Any] = api.infos(self.config, self._batch.state, self._batch.last)
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[indices] = True
        for key in list(info):
            info["_" + key] = mask.copy()
        return info

    def swarm_view(self) -> SwarmView:
        """What the swarm knows in every copy (batch of N)."""
        return self._batch.view()

    @property
    def subset_table(self):
        return self._batch.table

    def render(self):
        """Copy 0 now (no history is kept for a vector env), as an (H, W, 3) frame."""
        self._recorder.clear()
        self._recorder.record(self._batch.state)
        return self._recorder.render(self._batch.last)

    def close_extras(self, **kwargs: Any) -> None:
        self._recorder.close()
        if self._pool is not None:  # a step after close runs on one thread, as with threads=1
            self._pool.shutdown(wait=True)
            self._pool = self._batch.executor = None

    def _thread_pool(self) -> ThreadPoolExecutor | None:
        return ThreadPoolExecutor(self._threads, thread_name_prefix="tdoa-step") if self._threads > 1 else None

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and copying leave the thread pool out (it cannot be copied) ..."""
        state = self.__dict__.copy()
        state["_pool"] = None
        state["_batch"] = copy.copy(self._batch)
        state["_batch"].executor = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """... and the copy makes its own."""
        self.__dict__.update(state)
        self._pool = self._thread_pool()
        self._batch.executor = self._pool
