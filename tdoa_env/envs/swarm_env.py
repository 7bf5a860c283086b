"""The centralised Gymnasium environment: one controller flies the whole swarm."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ..core import ScenarioConfig, SwarmView
from . import interface as api
from .render import Recorder


class TdoaSwarmEnv(gym.Env):
    """A swarm of M UAVs with TDOA receivers localising a moving ground emitter.

    Every step (``dt`` = 60 s in the paper) the UAVs change speed, heading and climb rate within
    their limits, a localisation set of ``n_select`` UAVs measures range differences of the
    emitter's signal, the fusion centre computes a fix (closed form or Chan-Ho, the tracker's
    prediction choosing between ambiguous roots) and a constant-velocity Kalman tracker takes it
    with its CRLB covariance. The accuracy of a fix is set by the geometry: GDOP.

    ## Action space

    ``Box(-1, 1, (M, 3), float32)``: per UAV (speed change, heading change, climb-rate change) as
    fractions of ``dv_max``, ``dtheta_max`` and ``dvz_max``; every action in the box is feasible.
    With ``selection="action"`` the shape is ``(M, 4)`` and column 3 is a score: the
    ``n_select`` UAVs with the highest scores form the set (ties to the lower index). Values
    outside [-1, 1] are clipped; a wrong shape or NaN/inf raises ``ValueError``. A flat array of
    the right size is accepted. With ``flat_action=True`` the space itself is flat,
    ``Box(-1, 1, (M * 3,))`` (UAV i's commands at 3 i .. 3 i + 2), for the single-agent stacks
    that assume a 1-D action (CleanRL's ``ppo_continuous_action.py`` allocates
    ``single_action_space.shape`` per step); the default stays (M, 3), the v0 layout.

    ## Observation space

    ``observation="slots"`` (default): ``Box(-10, 10, (8 M + 11,), float32)``, all normalised,
    nothing the swarm cannot know (``observation="relative"``: ``Box(-10, 10, (M, R))``, row i
    UAV i's ego-centric features, R = 68 for k = 4 at any M; the table is
    ``tdoa_env.envs.interface.relative_features``'s; ``observation="local"``: ``Box(-10, 10,
    (M, L))``, L = 58 at any M, row i what UAV i sees of the swarm within ``comm_range``,
    ``tdoa_env.envs.interface.local_features``):

    | index | content |
    |---|---|
    | 8 i + 0, 1 | UAV i position minus the emitter estimate (x, y) / ``length_scale`` |
    | 8 i + 2 | UAV i altitude mapped to [-1, 1] over [z_min, z_max] |
    | 8 i + 3 | UAV i speed / v_max |
    | 8 i + 4, 5 | cos, sin of UAV i heading |
    | 8 i + 6 | UAV i climb rate / vz_max |
    | 8 i + 7 | 1 if UAV i is in the current localisation set |
    | 8 M + 0..2 | emitter estimate: (x - start-box centre, y - centre, z) / length_scale |
    | 8 M + 3..5 | estimated emitter velocity / max(emitter_speed, v_max) |
    | 8 M + 6..8 | log10(track position std per axis / sigma_eff) / 4 |
    | 8 M + 9 | mission time fraction |
    | 8 M + 10 | log10(GDOP of the set at the estimate / sigma_eff) / 4 |
    | 8 M + 11..13 | only with ``privileged=True``: (true emitter - estimate) / (100 sigma_eff) |

    ## Rewards and costs

    The accuracy term ``-log10(GDOP / sigma_eff)`` of the set at the true emitter (minus decades
    of unitless GDOP: -1.85 at the paper's start, -0.18 at the free-placement optimum, -6 for a
    degenerate set); its discounted sum is the scale-free (log) form of the paper's objective
    sum_k gamma^k GDOP(t + k) (eq 32). The constraints are costs: every UAV closer than
    ``min_separation`` to another costs ``penalty_separation``, every UAV whose nearest neighbour
    is beyond ``comm_range`` ``penalty_comm``, every UAV inside a no-fly cylinder
    ``penalty_no_fly`` (1 each by default: the cost counts UAV-steps), reported as
    ``info["cost"]``, the convention of Safety-Gymnasium's Gymnasium bridge, beside the counts
    ``violations_*``.

    | ``reward`` | step reward | ids |
    |---|---|---|
    | ``"penalised"`` (default) | accuracy term minus ``info["cost"]`` | every ``-v0`` id |
    | ``"accuracy"`` | accuracy term alone (a constrained MDP: costs in ``info["cost"]``) | every ``-v1`` id |

    ## Starting state

    UAVs uniform in ``start_area`` at ``start_altitude`` (pairs at least
    ``min_start_separation`` apart), at rest with random headings; the emitter at its first
    waypoint. An acquisition fix by all M UAVs starts the tracker; the first set is the best one
    at that estimate.

    ## Episode end

    Never terminates. Truncates when the mission ends (``n_steps = duration / dt``: 100 for the
    paper); ``gymnasium.make`` also adds a ``TimeLimit`` of ``max_episode_steps = 100``
    (pass ``max_episode_steps=cfg.n_steps`` for a scenario of another length).

    ## Info

    Flat and numeric, fixed shapes (``tdoa_env.envs.interface.INFO_KEYS``), so that libraries
    that stack infos into tensors can:

    | key | shape, unit | content |
    |---|---|---|
    | ``gdop`` | float, m | sqrt trace CRLB of the set at the truth: the predicted RMS fix error (+inf: degenerate) |
    | ``gdop_estimate`` | float, m | the same at the tracker's estimate (what the swarm can compute) |
    | ``selected`` | (k,) int | the localisation set, reference first |
    | ``selected_mask`` | (M,) int8 | 1 for the UAVs that measured: the set's members and its support |
    | ``support`` | (E,) int | the support receivers beside the set (``n_select_max``; -1: unused; (0,) without) |
    | ``set_size`` | int | the receivers that measured: ``n_select`` plus the support used |
    | ``fix`` | (3,) m | the fix (+inf when none) |
    | ``fix_error_m``, ``track_error_m`` | float, m | distance of the fix / the track to the truth |
    | ``track`` | (6,) m, m/s | the tracker's state |
    | ``fix_accepted`` | bool | the tracker took the fix |
    | ``violations_separation``, ``violations_comm``, ``violations_no_fly`` | int | UAVs violating each constraint |
    | ``cost`` | float | the step's cost: weight x violating UAVs, summed over the constraints |
    | ``step`` | int | steps taken |
    | ``emitter_true`` | (3,) m | the truth, for scoring only (observed only with ``privileged``) |

    ## Arguments

    - ``config``: a :class:`~tdoa_env.core.config.ScenarioConfig` (default: the paper scenario).
    - ``selection``: ``"best"`` (exhaustive best set at the estimate every step, default; exact
      at any swarm size, ~10 ns per set: 0.05 ms at M = 20, ~0.7 s at M = 200),
      ``"screened"`` (large swarms: a full ranking every ``config.screen_period`` steps, then
      only its ``config.screen_pool`` best sets, the current set and its single-member swaps),
      ``"action"`` (scored by the action) or ``"fixed"`` (the first set, all mission).
    - ``privileged``: append the estimate's true error to the observation (for studies only).
    - ``observation``: ``"slots"`` (the table above), ``"relative"`` (size-agnostic rows) or
      ``"local"`` (size-agnostic rows of the partially observed task).
    - ``flat_action``: declare the action space flat, ``(M * 3,)`` (or ``(M * 4,)``); the v1 ids'
      default.
    - ``reward``: ``"penalised"`` (default, the v0 ids) or ``"accuracy"`` (the v1 ids; see
      Rewards and costs).
    - ``render_mode``: ``None``, ``"rgb_array"`` or ``"human"`` (matplotlib, imported lazily).
    - ``compiled``: step with the compiled (numba) simulation step where it covers the scenario
      (``tdoa_env.core.compiled_covers``: sets of four, no clock, NLOS or altitude models), else
      the numpy step, and observe with the compiled features (every scenario; the slot,
      relative and local layouts). The same episodes but the track's last bits (its Kalman
      update is loops, not LAPACK: within a stated tolerance; the recorded episodes replay
      unchanged, tested), ~5x the steps/s of the numpy step; its kernels compile once
      (~20-25 s here, then cached on disk). Default False (docs/performance.md).

    Reset ``options``: ``{"uav_positions": (M, 3) array}`` starts the swarm there; any other
    key raises ``ValueError``.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}

    def __init__(
        self,
        config: ScenarioConfig | None = None,
        selection: str = "best",
        privileged: bool = False,
        render_mode: str | None = None,
        observation: str = "slots",
        flat_action: bool = False,
        reward: str = "penalised",
        compiled: bool = False,
    ) -> None:
        self.scenario, self.selection, self.privileged, self.render_mode = api.check_common(
            config, selection, privileged, render_mode, self.metadata["render_modes"])
        self._batch = api.EpisodeBatch(self.scenario, 1, self.selection, compiled)
        self.reward = api.check_reward(reward)
        self.observation = api.check_observation(observation)
        self.action_space = api.central_action_space(self.config, self.selection, flat_action)
        self._action_shape = (self.config.n_uavs, api.action_width(self.selection))
        self.observation_space = api.observation_space_of(self.config, self.observation, False, self.privileged)
        self._layout = api.observation_layout(self.observation, per_agent=False)
        self._recorder = Recorder(self.config, self.render_mode)

    @property
    def config(self) -> ScenarioConfig:
        """The episode's scenario: the one given, or the one drawn at the last reset from a
        distribution (before the first reset, its :attr:`~ScenarioDistribution.space_config`)."""
        return self._batch.cfg

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._batch.rngs[0] = self.np_random
        out = self._batch.reset(np.array([0]), options)
        self._recorder.clear(self.config)
        self._recorder.record(self._batch.state)
        if self.render_mode == "human":
            self.render()
        return self._observe(), api.info_row(api.infos(self.config, self._batch.state, out), 0)

    def step(self, action):
        if self._batch.state is None:
            raise RuntimeError("call reset() before step()")
        a = api.check_env_action(action, self._action_shape, self.selection, n_uavs=self.config.n_uavs)
        motion, scores = api.split_action(a[None], self.selection)
        out = self._batch.step(np.array([0]), motion, scores)
        state = self._batch.state
        self._recorder.record(state)
        step_rewards = api.rewards(self.config, out, self.reward, compiled=self._batch.compiled)
        reward = float(step_rewards.team[0])
        truncated = bool(state.step[0] >= self.config.n_steps)
        if self.render_mode == "human":
            self.render()
        info = api.info_row(api.infos(self.config, state, out, step_rewards.agent_costs, copy=False), 0)
        return self._observe(), reward, False, truncated, info

    def _observe(self) -> np.ndarray:
        return self._batch.observe(self._layout, self.privileged)[0]

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        return self._recorder.render(self._batch.last)

    def close(self) -> None:
        self._recorder.close()

    # ------------------------------------------------------------------ for planners
    def swarm_view(self) -> SwarmView:
        """What the swarm knows now (batch of 1): the input of planners and heuristics."""
        return self._batch.view()

    @property
    def subset_table(self):
        """The precomputed table of all localisation sets (shared with planners)."""
        return self._batch.table

