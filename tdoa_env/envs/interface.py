"""The one interface between the simulation and everything that acts on it.

Every front-end (the Gymnasium env, the native vector env, the PettingZoo envs, the SB3 VecEnvs
of ``agents``) and every policy that needs an observation calls these functions; none composes
its own observation, reward or info. Shapes: B episodes, M UAVs, k = ``n_select``.

- :class:`EpisodeBatch`: B episodes of one scenario, each with its own generator.
- :func:`observe`: the observation of a :class:`~tdoa_env.core.sim.SwarmView` in a layout:
  ``"central"`` (B, D) or ``"agent"`` (B, M, D), D = :func:`observation_dim` (the fixed-slot
  observation, ``observation="slots"`` of the envs), or ``"relative"`` (B, M, R), R =
  :func:`relative_dim`: every UAV's size-agnostic ego-centric features (``observation="relative"``),
  :func:`relative_features`. :func:`observation_space_of` gives the env's space for each choice.
- :func:`rewards`: the team reward (B,) and each agent's reward (B, M), from one formula, and
  the costs beside them (a constrained MDP, :func:`costs`): ``reward="accuracy"`` (the v1 ids)
  is the accuracy term alone, ``reward="penalised"`` (the v0 ids) subtracts the costs.
- :func:`infos`: the info entries, flat and numeric, batched; :func:`info_row` one episode's.
- Several emitters (docs/emitters.md): :class:`EmitterBatch`, :func:`observe_emitters`,
  :func:`emitter_rewards` and :func:`emitter_infos`, each the one-emitter function per emitter.

It gathers, under one name, the modules along its seams: :mod:`~tdoa_env.envs.checks` (the
arguments, the action and its space), :mod:`~tdoa_env.envs.episodes` (:class:`EpisodeBatch`),
:mod:`~tdoa_env.envs.observations` (the layouts and their registry :data:`OBSERVATION_SPECS`),
:mod:`~tdoa_env.envs.rewards` (reward and costs) and :mod:`~tdoa_env.envs.infos`.

Where to add things: a reward term goes into :func:`rewards` (with its weight in
``ScenarioConfig``); an observation choice is a features function and an
:class:`ObservationSpec` in :data:`OBSERVATION_SPECS`; a feature of the slot layout goes into
:func:`uav_features` or :func:`global_features` (and the tables of the env docstrings; a change
bumps the env id's version); an info entry into :func:`infos` and :data:`INFO_KEYS`.
"""

from __future__ import annotations

from .checks import (
    CORE_SELECTION,
    SELECTION_MODES,
    action_hint,
    action_width,
    central_action_space,
    check_common,
    check_config,
    check_env_action,
    check_scenario,
    check_selection,
    split_action,
)
from .episodes import RESET_OPTIONS, EmitterBatch, EpisodeBatch
from .infos import INFO_KEYS, SWARM_INFO_KEYS, VIOLATION_INFO_KEYS, agent_infos, emitter_infos, info_row, infos
from .observations import (
    GLOBAL_FEATURES,
    LAYOUTS,
    LOCAL_NEIGHBOURS,
    OBS_BOUND,
    OBSERVATION_SPECS,
    OBSERVATIONS,
    PRIVILEGED_FEATURES,
    RELATIVE_NEIGHBOURS,
    UAV_FEATURES,
    ObservationSpec,
    check_observation,
    emitters_space,
    global_features,
    local_dim,
    local_features,
    observation_dim,
    observation_layout,
    observation_space_of,
    observe,
    observe_emitters,
    observe_with_state,
    per_agent_dim,
    relative_dim,
    relative_features,
    relative_length,
    symlog,
    uav_features,
)
from .rewards import (
    COST_KEYS,
    CREDITS,
    REWARD_FLOOR,
    REWARDS,
    Rewards,
    bid_rewards,
    check_credit,
    check_reward,
    costs,
    credited_rewards,
    difference_rewards,
    emitter_accuracy,
    emitter_rewards,
    gdop_reward,
    penalties,
    rewards,
)

__all__ = [
    "OBS_BOUND", "UAV_FEATURES", "GLOBAL_FEATURES", "PRIVILEGED_FEATURES", "LAYOUTS", "OBSERVATIONS",
    "OBSERVATION_SPECS", "ObservationSpec",
    "RELATIVE_NEIGHBOURS", "LOCAL_NEIGHBOURS", "SELECTION_MODES", "check_observation", "relative_dim",
    "relative_length", "relative_features", "local_dim", "local_features", "per_agent_dim", "observe_with_state",
    "observation_space_of",
    "observation_layout", "central_action_space", "symlog",
    "RESET_OPTIONS", "INFO_KEYS", "REWARD_FLOOR", "EpisodeBatch", "Rewards", "check_config", "check_scenario",
    "check_selection",
    "check_common", "action_width", "split_action", "observation_dim", "observe", "uav_features",
    "global_features", "gdop_reward", "penalties", "costs", "rewards", "infos", "info_row", "agent_infos", "REWARDS",
    "check_reward",
    "COST_KEYS", "CORE_SELECTION", "action_hint", "check_env_action", "CREDITS", "check_credit", "difference_rewards",
    "credited_rewards", "bid_rewards",
    "EmitterBatch", "SWARM_INFO_KEYS", "VIOLATION_INFO_KEYS", "emitter_infos", "emitters_space", "observe_emitters",
    "emitter_accuracy", "emitter_rewards",
]
