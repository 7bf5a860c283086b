"""PettingZoo front-end: every UAV is an agent (ParallelEnv; AEC through parallel_to_aec)."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from ..core import ScenarioConfig, SwarmView
from . import interface as api
from .render import Recorder


class SwarmAgents(ParallelEnv):
    """What the PettingZoo front-ends share: agents ``uav_0`` .. ``uav_{M-1}`` with one
    observation and one action space each, the episode's scenario (``config``), the check of a
    step's action dict and the step's per-agent dicts."""

    _batch: Any
    _obs_space: spaces.Box
    _act_space: spaces.Box
    possible_agents: list[str]
    agents: list[str]
    _index: dict[str, int]

    @property
    def config(self) -> ScenarioConfig:
        """The episode's scenario: the one given, or the one drawn at the last reset from a
        distribution (before the first reset, its :attr:`~ScenarioDistribution.space_config`)."""
        return self._batch.cfg

    @functools.cache  # noqa: B019 - PettingZoo's documented pattern; one space per agent
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def _actions(self, actions: dict[str, Any], width: int, selection: str) -> np.ndarray:
        """(M, width) the live agents' actions, checked (``ValueError`` naming what is wrong)."""
        if not self.agents:
            raise RuntimeError("step() after the episode ended; call reset()")
        missing = set(self.agents) - set(actions)
        extra = set(actions) - set(self.agents)
        if missing or extra:
            raise ValueError(f"actions must have one entry per live agent; missing {sorted(missing)}, "
                             f"unknown {sorted(extra)}")
        return np.stack([api.check_env_action(actions[ag], (width,), selection, name=f"actions[{ag!r}]")
                         for ag in self.possible_agents])

    def _step_dicts(self, obs: np.ndarray, per_agent: np.ndarray, own: np.ndarray, info: dict[str, Any],
                    done: bool) -> tuple[dict, dict, dict, dict, dict]:
        """PettingZoo's five dicts of a step for the live agents (each agent's ``info["cost"]`` its
        own); the agent list is emptied when the episode is ``done``."""
        agents = self.agents
        out = ({ag: obs[self._index[ag]] for ag in agents},
               {ag: float(per_agent[self._index[ag]]) for ag in agents},
               {ag: False for ag in agents}, {ag: done for ag in agents},
               api.agent_infos(info, agents, own[[self._index[ag] for ag in agents]]))
        if done:
            self.agents = []
        return out


class TdoaSwarmParallelEnv(SwarmAgents):
    """The TDOA swarm as a cooperative multi-agent environment: agents ``uav_0`` .. ``uav_{M-1}``.

    The simulation, the localisation set, the starting state and the episode end are those of
    :class:`~tdoa_env.envs.swarm_env.TdoaSwarmEnv`.

    ## Action space (per agent)

    ``Box(-1, 1, (3,), float32)``: (speed change, heading change, climb-rate change) as fractions
    of the limits; ``(4,)`` with ``selection="action"``, the last entry the agent's bid to be in
    the localisation set (the k highest bids form it, ties to the lower index: the
    decentralised set choice of the partially observed task). Clipped to the box; wrong shape
    or NaN/inf raises ``ValueError``.

    ## Observation space (per agent)

    ``observation="slots"`` (default): ``Box(-10, 10, (8 M + 11,), float32)``: the agent's own 8
    UAV features first, then the other UAVs' in index order, then the 11 global features (see
    the single env's table); the same layout for every agent, so one policy can be shared.
    ``observation="relative"``: ``Box(-10, 10, (R,))``, R = 68 for k = 4 at any swarm size: the
    agent's own state, the emitter estimate and its uncertainty, the localisation set's members
    and its 4 nearest UAVs, all in its own frame and scaled so that km-scale geometry is O(1)
    (the table is ``tdoa_env.envs.interface.relative_features``'s): one network flies every
    agent of a swarm of any size. ``observation="local"`` (the partially observed task,
    ``TdoaSwarmPartial-v0``): ``Box(-10, 10, (L,))``, L = 58 at any swarm size: the agent's own
    state, the shared emitter estimate and its uncertainty, its membership, and its 6 nearest
    neighbours within ``comm_range`` (relative position, membership, relative heading; padded
    with zeros and a 0 in the row's ``valid`` entry where fewer are in range); no state of a
    UAV beyond ``comm_range`` but through the fusion centre's broadcast (the estimate, its
    uncertainty and the set's GDOP, ``tdoa_env.envs.interface.local_features``). ``state()`` returns the
    centralised slot observation of the single env (for centralised critics), whichever
    ``observation``.

    ## Rewards and costs

    ``reward="penalised"`` (default, the v0 ids): each agent gets the shared accuracy term
    ``-log10(GDOP / sigma_eff)`` minus its own cost (separation, communication range, no-fly;
    the single env's weights). ``reward="accuracy"`` (the v1 ids): each agent gets the shared
    accuracy term alone, the constrained-MDP form. In both, each agent's ``info["cost"]`` is its
    own cost, and the agents' costs sum to the single env's ``info["cost"]``. The return the
    benchmark scores is the single env's: the sum over steps of the accuracy term (any agent's
    return with ``reward="accuracy"``) with the team cost (the sum of the agents') beside it.

    ``credit="difference"`` (the default is ``"shared"``): each agent's accuracy term is instead its
    difference reward, the shared term minus what it would have been had this UAV held its
    course (one GDOP evaluation per member of the set; 0 for a UAV outside it;
    ``tdoa_env.envs.interface.difference_rewards``), a per-agent learning signal; the team's
    reward, the costs and the infos are unchanged. ``credit="bids"`` (with ``selection="action"``):
    each agent's accuracy term is the shared one plus its bid credit, the shared term minus what
    it would have been had its bid flipped its membership of the set (out for a member, the next
    bidder in; in for the others, in the lowest bidder's place; one GDOP evaluation per agent;
    ``tdoa_env.envs.interface.bid_rewards``).

    ## Info (per agent)

    The single env's info entries (flat and numeric, fixed shapes; see its table and
    ``tdoa_env.envs.interface.INFO_KEYS``), the same dict for every agent but ``cost``, the
    agent's own.

    ## Episode end

    All agents are truncated together when the mission ends (``n_steps`` steps); the agent list
    is then empty until ``reset``.

    ## Arguments

    ``config``, ``selection``, ``privileged``, ``render_mode``, ``observation``, ``reward``, ``compiled`` as for
    the single env;
    ``credit``: ``"shared"``, ``"difference"`` or ``"bids"`` (above);
    ``reset`` accepts ``options={"uav_positions": (M, 3)}`` (a bad value raises ``ValueError``). Unlike
    the Gymnasium envs, an unknown option key only warns: PettingZoo's own API tests reset with
    ``options={"options": 1}``.
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "name": "tdoa_swarm_v0",
                                "is_parallelizable": True, "render_fps": 4}

    def __init__(
        self,
        config: ScenarioConfig | None = None,
        selection: str = "best",
        privileged: bool = False,
        render_mode: str | None = None,
        observation: str = "slots",
        reward: str = "penalised",
        credit: str = "shared",
        compiled: bool = False,
    ) -> None:
        self.scenario, self.selection, self.privileged, self.render_mode = api.check_common(
            config, selection, privileged, render_mode, self.metadata["render_modes"])
        self._batch = api.EpisodeBatch(self.scenario, 1, self.selection, compiled)
        self.reward = api.check_reward(reward)
        self.credit = api.check_credit(credit, self.selection, self.scenario)
        self.observation = api.check_observation(observation)
        self._layout = api.observation_layout(self.observation, per_agent=True)
        m = self.config.n_uavs
        self.possible_agents = [f"uav_{i}" for i in range(m)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._width = api.action_width(self.selection)
        self._obs_space = api.observation_space_of(self.config, self.observation, True, self.privileged)
        dim = api.observation_dim(self.config, self.privileged)
        self._act_space = spaces.Box(-1.0, 1.0, (self._width,), dtype=np.float32)
        self.state_space = spaces.Box(-api.OBS_BOUND, api.OBS_BOUND, (dim,), dtype=np.float32)
        self._recorder = Recorder(self.config, self.render_mode)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None or self._batch.state is None:
            self._batch.seed(0, seed)
        out = self._batch.reset(np.array([0]), options, strict=False)
        self.agents = list(self.possible_agents)
        self._recorder.clear(self.config)
        self._recorder.record(self._batch.state)
        obs = self._observe(self._layout)
        info = api.info_row(api.infos(self.config, self._batch.state, out), 0)
        own = api.costs(self.config, out)[0]
        return ({a: obs[i] for i, a in enumerate(self.agents)},
                api.agent_infos(info, self.agents, own))

    def step(self, actions: dict[str, Any]):
        a = self._actions(actions, self._width, self.selection)
        motion, scores = api.split_action(a[None], self.selection)
        before = self._batch.state
        out = self._batch.step(np.array([0]), motion, scores)
        state = self._batch.state
        assert state is not None and before is not None
        self._recorder.record(state)
        obs = self._observe(self._layout)
        step_rewards = api.credited_rewards(self.config, out, self.reward, self.credit, before, state, scores,
                                            self._batch.compiled)
        per_agent, own = step_rewards.agents[0], step_rewards.agent_costs[0]
        done = bool(state.step[0] >= self.config.n_steps)
        info = api.info_row(api.infos(self.config, state, out, step_rewards.agent_costs, copy=False), 0)
        result = self._step_dicts(obs, per_agent, own, info, done)
        if self.render_mode == "human":
            self.render()
        return result

    def state(self) -> np.ndarray:
        """The centralised observation (as the single env's), for centralised critics."""
        if self._batch.state is None:
            raise RuntimeError("call reset() first")
        return self._observe("central")

    def _observe(self, layout: str) -> np.ndarray:
        return self._batch.observe(layout, self.privileged)[0]

    def swarm_view(self) -> SwarmView:
        """What the swarm knows now (batch of 1)."""
        return self._batch.view()

    def render(self):
        if self.render_mode is None:
            return None
        return self._recorder.render(self._batch.last)

    def close(self) -> None:
        self._recorder.close()



def parallel_env(**kwargs: Any) -> TdoaSwarmParallelEnv:
    """The PettingZoo ParallelEnv (see :class:`TdoaSwarmParallelEnv` for the arguments)."""
    return TdoaSwarmParallelEnv(**kwargs)


def env(**kwargs: Any):
    """The PettingZoo AEC env, derived from the ParallelEnv with ``parallel_to_aec``."""
    return parallel_to_aec(TdoaSwarmParallelEnv(**kwargs))


def raw_env(**kwargs: Any):
    return env(**kwargs)


def named_parallel_env(name: str, **kwargs: Any) -> TdoaSwarmParallelEnv:
    """:func:`parallel_env` with ``metadata["name"]`` set to ``name`` (a task's own, such as
    ``tdoa_swarm_partial_v1``): the entry point ``pettingzoo.make`` calls for a registered id."""
    par = TdoaSwarmParallelEnv(**kwargs)
    par.metadata = {**par.metadata, "name": name}
    return par


def named_aec_env(name: str, **kwargs: Any):
    """:func:`env` with ``metadata["name"]`` set to ``name`` (see :func:`named_parallel_env`)."""
    return parallel_to_aec(named_parallel_env(name, **kwargs))
