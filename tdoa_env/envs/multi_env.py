"""The several-emitter front-ends: a Gymnasium env and a PettingZoo ParallelEnv over K emitters."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo.utils.conversions import parallel_to_aec

from ..core import ScenarioConfig, SwarmView
from . import interface as api
from .episodes import EmitterBatch
from .infos import emitter_infos
from .observations import emitters_space, observe_emitters
from .parallel_env import SwarmAgents
from .rewards import emitter_rewards

__all__ = ["TdoaMultiEmitterEnv", "TdoaMultiEmitterParallelEnv", "multi_parallel_env", "multi_env",
           "named_multi_parallel_env", "named_multi_aec_env"]


def _setup(config: Any, render_mode: str | None, observation: str, reward: str, compiled: bool
           ) -> tuple[ScenarioConfig, str, str, EmitterBatch]:
    """The arguments both front-ends take, checked: (scenario, observation, reward, its batch of one)."""
    if render_mode is not None:
        raise ValueError(f"render_mode: the several-emitter envs do not render yet (the compare harness plots "
                         f"the sets by emitter, docs/emitters.md), got {render_mode!r}")
    scenario = api.check_config(config, several=True)
    return scenario, api.check_observation(observation), api.check_reward(reward), EmitterBatch(scenario, 1, compiled)


class TdoaMultiEmitterEnv(gym.Env):
    """A swarm of M UAVs with TDOA receivers localising K moving emitters (1-4, the scenario's
    ``extra_emitters``; docs/emitters.md).

    The emissions are told apart (by frequency or code), so each emitter has its own localisation
    set, TDOA measurements, fix, Kalman track and CRLB, as the one emitter of
    :class:`~tdoa_env.envs.swarm_env.TdoaSwarmEnv` has. The sets are chosen every step by the
    scenario's ``channel``: ``"multi"`` (every UAV hears every emitter) gives each emitter its own
    best set, the sets may share UAVs; ``"single"`` (a UAV hears one emitter at a time) gives the
    disjoint sets that maximise the team objective (``tdoa_env.core.allocate_sets``, exact
    branch and bound). The agent flies the swarm; which UAVs serve which emitter follows from
    where it flies them.

    ## Action space

    As the single env's: ``Box(-1, 1, (M, 3), float32)`` (speed, heading and climb-rate changes
    per UAV as fractions of their limits), ``(M * 3,)`` with ``flat_action=True`` (the v1 ids).

    ## Observation space

    S = ``config.emitter_slots`` blocks (K, or ``max_emitters`` to share spaces across tasks of
    different K), then S flags. Block e is the single env's observation of the chosen layout as
    emitter e sees it (every UAV relative to emitter e's estimate, membership in emitter e's set,
    its track and its set's GDOP); empty slots are zeros, their flags 0:

    | ``observation`` | shape | block |
    |---|---|---|
    | ``"slots"`` | ``(S (8 M + 11) + S,)`` | the single env's table, per emitter |
    | ``"relative"`` | ``(M, S R + S)``, R = 68 for k = 4 | the relative rows, per emitter |
    | ``"local"`` | ``(M, S L + S)``, L = 58 | the local rows, per emitter |

    With one slot the observation is the single env's, no flag.

    ## Rewards and costs

    The team accuracy term over emitters (``config.team_objective``): ``"mean"`` (default), the
    mean of the emitters' ``-log10(GDOP_e / sigma_eff)``, a ratio measure (halving any emitter's
    GDOP is worth the same, so a far emitter's large GDOP does not drown the others'); ``"worst"``,
    the lowest, for missions that need every emitter. The costs are the swarm's, as in the single
    env (``info["cost"]``, Safety-Gymnasium's convention):

    | ``reward`` | step reward |
    |---|---|
    | ``"penalised"`` (default) | team accuracy term minus ``info["cost"]`` |
    | ``"accuracy"`` (the v1 ids) | team accuracy term alone (costs in ``info["cost"]``) |

    ## Starting state

    The single env's swarm start; every emitter at its first waypoint; each emitter's track
    started by an acquisition fix of the whole swarm; the first sets chosen as at every step.

    ## Episode end

    Never terminates; truncates after ``n_steps`` (100 for the paper's mission).

    ## Info

    Fixed shapes (``tdoa_env.envs.infos.emitter_infos``): the swarm's entries as in the single env,
    every other entry per emitter slot:

    | key | shape, unit | content |
    |---|---|---|
    | ``gdop``, ``gdop_estimate`` | (S,) m | each set's GDOP at its emitter / at its estimate (NaN: empty) |
    | ``selected`` | (S, k) int | each emitter's set (-1: empty slot) |
    | ``selected_mask`` | (S, M) int8 | 1 for the UAVs of each emitter's set |
    | ``fix``, ``track``, ``emitter_true`` | (S, 3), (S, 6), (S, 3) | per emitter, as the single env's |
    | ``fix_error_m``, ``track_error_m`` | (S,) m | per emitter |
    | ``fix_accepted`` | (S,) bool | per emitter |
    | ``support``, ``set_size`` | (S, 0), (S,) | per emitter (sets of ``n_select``) |
    | ``emitter_valid`` | (S,) bool | which slots hold an emitter |
    | ``team_accuracy`` | float | the team accuracy term (the v1 reward) |
    | ``violations_*``, ``cost``, ``step`` | as the single env's | the swarm's |

    ## Arguments

    ``config`` (a ScenarioConfig, preset name or TOML path; K = 1 runs the one-emitter
    simulation bit for bit), ``privileged``, ``observation`` (``"slots"``, ``"relative"``,
    ``"local"``), ``flat_action``, ``reward``, ``compiled`` as for the single env. No
    ``selection`` (the channel mode chooses the sets) and no rendering yet.
    """

    metadata: dict[str, Any] = {"render_modes": [], "render_fps": 4}

    def __init__(self, config: ScenarioConfig | str | None = None, privileged: bool = False,
                 render_mode: str | None = None, observation: str = "slots", flat_action: bool = False,
                 reward: str = "penalised", compiled: bool = False) -> None:
        self.scenario, self.observation, self.reward, self._batch = _setup(config, render_mode, observation, reward,
                                                                           compiled)
        self.privileged, self.selection, self.render_mode = bool(privileged), "best", None
        cfg = self.config
        self.action_space = api.central_action_space(cfg, "best", flat_action)
        self._action_shape = (cfg.n_uavs, 3)
        self.observation_space = emitters_space(cfg, self.observation, False, self.privileged)
        self._layout = api.observation_layout(self.observation, per_agent=False)

    @property
    def config(self) -> ScenarioConfig:
        """The scenario."""
        return self._batch.cfg

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._batch.rngs[0] = self.np_random
        out = self._batch.reset(np.array([0]), options)
        assert self._batch.state is not None
        return self._observe(), api.info_row(emitter_infos(self.config, self._batch.state, out), 0)

    def step(self, action):
        if self._batch.state is None:
            raise RuntimeError("call reset() before step()")
        a = api.check_env_action(action, self._action_shape, "best", n_uavs=self.config.n_uavs)
        out = self._batch.step(np.array([0]), a[None])
        state = self._batch.state
        reward = float(emitter_rewards(self.config, out, self.reward).team[0])
        truncated = bool(state.swarm.step[0] >= self.config.n_steps)
        return self._observe(), reward, False, truncated, api.info_row(emitter_infos(self.config, state, out), 0)

    def _observe(self) -> np.ndarray:
        assert self._batch.state is not None
        truths = [s.emitter_pos for s in self._batch.state.emitters] if self.privileged else None
        return observe_emitters(self.config, self._batch.views(), self._layout, truths)[0]

    def swarm_views(self) -> tuple[SwarmView, ...]:
        """What the swarm knows of each emitter now (batches of 1): the input of planners."""
        return self._batch.views()

    @property
    def subset_table(self):
        """The precomputed table of all localisation sets (shared with planners)."""
        return self._batch.table


class TdoaMultiEmitterParallelEnv(SwarmAgents):
    """The several-emitter task as a cooperative multi-agent environment: agents ``uav_0`` ..
    ``uav_{M-1}``; the simulation, rewards, episode end and arguments of
    :class:`TdoaMultiEmitterEnv`.

    ## Action space (per agent)

    ``Box(-1, 1, (3,), float32)``: the agent's speed, heading and climb-rate changes.

    ## Observation space (per agent)

    The agent's row of the chosen layout per emitter slot, then the S slot flags:
    ``"slots"``: ``(S (8 M + 11) + S,)`` (the agent's own features first in each block, as the
    single PettingZoo env's); ``"relative"``: ``(S R + S,)``; ``"local"``: ``(S L + S,)``.
    ``state()`` is the central env's ``"slots"`` observation, for centralised critics.

    ## Rewards and costs

    Every agent gets the team's accuracy term (minus its own cost with ``reward="penalised"``);
    each agent's ``info["cost"]`` is its own cost, and they sum to the central env's.

    ## Info (per agent)

    The central env's entries, the same dict for every agent but ``cost``.
    """

    metadata: dict[str, Any] = {"render_modes": [], "name": "tdoa_swarm_multi_emitter_v1", "is_parallelizable": True,
                                "render_fps": 4}

    def __init__(self, config: ScenarioConfig | str | None = None, privileged: bool = False,
                 render_mode: str | None = None, observation: str = "slots", reward: str = "penalised",
                 compiled: bool = False) -> None:
        self.scenario, self.observation, self.reward, self._batch = _setup(config, render_mode, observation, reward,
                                                                           compiled)
        self.privileged, self.selection, self.render_mode = bool(privileged), "best", None
        cfg = self.config
        self._layout = api.observation_layout(self.observation, per_agent=True)
        self.possible_agents = [f"uav_{i}" for i in range(cfg.n_uavs)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_space = emitters_space(cfg, self.observation, True, self.privileged)
        self._act_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self.state_space = emitters_space(cfg, "slots", False, self.privileged)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None or self._batch.state is None:
            self._batch.seed(0, seed)
        out = self._batch.reset(np.array([0]), options, strict=False)
        assert self._batch.state is not None
        self.agents = list(self.possible_agents)
        obs = self._observe(self._layout)
        info = api.info_row(emitter_infos(self.config, self._batch.state, out), 0)
        own = emitter_rewards(self.config, out).agent_costs[0]
        return ({a: obs[i] for i, a in enumerate(self.agents)},
                api.agent_infos(info, self.agents, own))

    def step(self, actions: dict[str, Any]):
        a = self._actions(actions, 3, "best")
        out = self._batch.step(np.array([0]), a[None])
        state = self._batch.state
        assert state is not None
        obs = self._observe(self._layout)
        step_rewards = emitter_rewards(self.config, out, self.reward)
        per_agent, own = step_rewards.agents[0], step_rewards.agent_costs[0]
        done = bool(state.swarm.step[0] >= self.config.n_steps)
        info = api.info_row(emitter_infos(self.config, state, out), 0)
        return self._step_dicts(obs, per_agent, own, info, done)

    def state(self) -> np.ndarray:
        """The central env's ``"slots"`` observation, for centralised critics."""
        if self._batch.state is None:
            raise RuntimeError("call reset() first")
        return self._observe("central")

    def _observe(self, layout: str) -> np.ndarray:
        assert self._batch.state is not None
        truths = [s.emitter_pos for s in self._batch.state.emitters] if self.privileged else None
        return observe_emitters(self.config, self._batch.views(), layout, truths)[0]

    def swarm_views(self) -> tuple[SwarmView, ...]:
        """What the swarm knows of each emitter now (batches of 1)."""
        return self._batch.views()

    def render(self) -> None:
        return None

    def close(self) -> None:
        return None


def multi_parallel_env(**kwargs: Any) -> TdoaMultiEmitterParallelEnv:
    """The several-emitter PettingZoo ParallelEnv (arguments: :class:`TdoaMultiEmitterParallelEnv`)."""
    return TdoaMultiEmitterParallelEnv(**kwargs)


def multi_env(**kwargs: Any):
    """The several-emitter PettingZoo AEC env, from the ParallelEnv with ``parallel_to_aec``."""
    return parallel_to_aec(TdoaMultiEmitterParallelEnv(**kwargs))


def named_multi_parallel_env(name: str, **kwargs: Any) -> TdoaMultiEmitterParallelEnv:
    """:func:`multi_parallel_env` with ``metadata["name"]`` set to a task's own."""
    par = TdoaMultiEmitterParallelEnv(**kwargs)
    par.metadata = {**par.metadata, "name": name}
    return par


def named_multi_aec_env(name: str, **kwargs: Any):
    """:func:`multi_env` with ``metadata["name"]`` set to a task's own."""
    return parallel_to_aec(named_multi_parallel_env(name, **kwargs))
