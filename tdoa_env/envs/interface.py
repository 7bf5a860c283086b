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

Where to add things: a reward term goes into :func:`rewards` (with its weight in
``ScenarioConfig``); an observation feature into :func:`uav_features` or
:func:`global_features` (and the tables of the env docstrings; a change bumps the env id's
version); an info entry into :func:`infos` and :data:`INFO_KEYS`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from ..core import (
    ScenarioConfig,
    StepOutput,
    SubsetTable,
    SwarmState,
    SwarmView,
    check_action,
    draw_reset,
    draw_step,
    pairwise_distances,
    reset_state,
    stack_draws,
    step_state,
    subset_table,
    view_of,
)
from ..core._util import real_array

__all__ = [
    "OBS_BOUND", "UAV_FEATURES", "GLOBAL_FEATURES", "PRIVILEGED_FEATURES", "LAYOUTS", "OBSERVATIONS",
    "RELATIVE_NEIGHBOURS", "LOCAL_NEIGHBOURS", "SELECTION_MODES", "check_observation", "relative_dim",
    "relative_length", "relative_features", "local_dim", "local_features", "per_agent_dim", "observe_with_state",
    "observation_space_of",
    "observation_layout", "central_action_space", "symlog",
    "RESET_OPTIONS", "INFO_KEYS", "REWARD_FLOOR", "EpisodeBatch", "Rewards", "check_config", "check_selection",
    "check_common", "action_width", "split_action", "observation_dim", "observe", "uav_features",
    "global_features", "gdop_reward", "penalties", "costs", "rewards", "infos", "info_row", "REWARDS", "check_reward",
    "COST_KEYS", "CORE_SELECTION", "action_hint", "check_env_action",
]

OBS_BOUND = 10.0
UAV_FEATURES = 8
GLOBAL_FEATURES = 11
PRIVILEGED_FEATURES = 3
LAYOUTS = ("central", "agent", "relative", "local")
OBSERVATIONS = ("slots", "relative", "local")
"""The envs' ``observation`` choices: ``"slots"`` (the fixed-slot layout, 8 M + 11 features:
the default of the v0 ids), ``"relative"`` (R features per UAV, independent of M) and
``"local"`` (L features per UAV, independent of M, no UAV beyond ``comm_range`` observed
directly: the partially observed task)."""
RELATIVE_NEIGHBOURS = 4
"""Nearest other UAVs in each UAV's relative observation (rows padded, ``valid`` = 0, where the
swarm has fewer)."""
LOCAL_NEIGHBOURS = 6
"""Nearest other UAVs within ``comm_range`` in each UAV's local observation (``observation="local"``;
rows padded, ``valid`` = 0, where fewer are in range)."""
SELECTION_MODES = ("best", "screened", "action", "fixed")
CORE_SELECTION = {"best": "best", "screened": "screened", "action": "scores", "fixed": "fixed"}
"""The envs' selection mode -> the core's (:data:`tdoa_env.core.SELECTIONS`): ``"action"`` is the
core's ``"scores"`` (the bids in the action's last column)."""
RESET_OPTIONS = ("uav_positions",)
REWARDS = ("penalised", "accuracy")
"""The envs' ``reward`` choices. ``"accuracy"`` (the v1 ids): the reward is the accuracy term
:func:`gdop_reward` alone and the constraints are costs beside it, ``info["cost"]`` (a
constrained MDP, in the convention of Safety-Gymnasium's Gymnasium bridge). ``"penalised"``
(the v0 ids, and the classes' default): the accuracy term minus the same costs, one reward for
algorithms that cannot use costs; the weights are the scenario's ``penalty_*`` fields."""
COST_KEYS = ("separation", "comm", "no_fly")
"""The constraints that cost, in the order of :func:`costs`' weights (``penalty_separation``,
``penalty_comm``, ``penalty_no_fly``) and of the ``violations_*`` infos."""
REWARD_FLOOR = -6.0
"""Reward of a degenerate set (GDOP = inf): six decades of unitless GDOP."""

INFO_KEYS: dict[str, str] = {
    "gdop": "(,) m: sqrt(trace CRLB) of the set at the true emitter, the predicted RMS fix error "
            "(+inf for a degenerate set; the altitude-constrained CRLB with the scenario's altitude_constraint)",
    "gdop_estimate": "(,) m: the same at the tracker's prediction, what the swarm can compute (+inf: degenerate)",
    "selected": "(k,) int: the localisation set, reference first",
    "selected_mask": "(M,) int8: 1 for the members of the set",
    "fix": "(3,) m: the fix (+inf where none)",
    "fix_error_m": "(,) m: |fix - truth| (+inf where no fix)",
    "track_error_m": "(,) m: |track - truth|",
    "track": "(6,) m, m/s: the tracker's state",
    "fix_accepted": "(,) bool: the tracker took the fix",
    "violations_separation": "(,) int: UAVs closer than min_separation to another",
    "violations_comm": "(,) int: UAVs whose nearest neighbour is beyond comm_range",
    "violations_no_fly": "(,) int: UAVs inside a no-fly zone",
    "cost": "(,) float: the step's cost, sum over the constraints of weight x violating UAVs (penalty_separation, "
            "penalty_comm, penalty_no_fly); in the PettingZoo envs each agent's own (Safety-Gymnasium's info['cost'])",
    "step": "(,) int: steps taken",
    "emitter_true": "(3,) m: the true emitter, for scoring only (never observed unless privileged)",
}
"""Every info entry: shape per episode (batched envs add a leading axis), unit, meaning."""


# ---------------------------------------------------------------------------- arguments
def check_reward(reward: str) -> str:
    """``reward`` if it is one of :data:`REWARDS`, else ``ValueError``."""
    if reward not in REWARDS:
        raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
    return reward


def check_selection(selection: str) -> str:
    """``selection`` if it is one of :data:`SELECTION_MODES`, else ``ValueError``."""
    if selection not in SELECTION_MODES:
        raise ValueError(f"selection must be one of {SELECTION_MODES}, got {selection!r}")
    return selection


def check_config(config: ScenarioConfig | str | None) -> ScenarioConfig:
    """The paper scenario for None, the config itself, a preset name or TOML path
    (:meth:`~tdoa_env.core.config.ScenarioConfig.from_spec`: what the versioned ids pass), or
    ``ValueError``."""
    if config is None:
        return ScenarioConfig()
    if isinstance(config, str):
        return ScenarioConfig.from_spec(config)
    if not isinstance(config, ScenarioConfig):
        raise ValueError(f"config must be a ScenarioConfig, a preset name or a TOML path, got "
                         f"{type(config).__name__}")
    return config


def check_observation(observation: str) -> str:
    """``observation`` if it is one of :data:`OBSERVATIONS`, else ``ValueError``."""
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
    return observation


def check_common(
    config: ScenarioConfig | None, selection: str, privileged: bool, render_mode: str | None, render_modes: list[str]
) -> tuple[ScenarioConfig, str, bool, str | None]:
    """The arguments every front-end takes, validated: (config, selection, privileged, render_mode)."""
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"render_mode must be one of {render_modes} or None, got {render_mode!r}")
    return check_config(config), check_selection(selection), bool(privileged), render_mode


def action_width(selection: str) -> int:
    """Per-UAV action size: 3 motion commands, plus a selection score for ``selection="action"``."""
    return 4 if selection == "action" else 3


def action_hint(shape: tuple[int, ...], selection: str) -> str:
    """What to say beside a refused action of ``shape``: that a 4-wide action carries set bids
    (``selection="action"``) or that this env's needs them; "" when the width is not the matter."""
    width = action_width(selection)
    if not shape or shape[-1] not in (3, 4) or shape[-1] == width:
        return ""
    if shape[-1] == 4:
        return (" (a 4th entry per UAV is a set bid: make the env with selection='action', the selection of "
                "a policy that bids for the set, such as the screening planner; policy.selection says)")
    return " (this env has selection='action': each UAV's action has a 4th entry, its bid for the set)"


def check_env_action(action: Any, shape: tuple[int, ...], selection: str, name: str = "action") -> np.ndarray:
    """:func:`~tdoa_env.core.check_action` with :func:`action_hint` added to a shape error."""
    try:
        return check_action(action, shape, name)
    except ValueError as exc:
        hint = action_hint(tuple(np.shape(action)), selection) if "must have shape" in str(exc) else ""
        if not hint:
            raise
        raise ValueError(f"{exc}{hint}") from None


def split_action(action: np.ndarray, selection: str) -> tuple[np.ndarray, np.ndarray | None]:
    """(..., M, 3 or 4) validated action -> motion (..., M, 3) and scores (..., M) or None."""
    if selection == "action":
        return action[..., :3], action[..., 3]
    return action, None


# ---------------------------------------------------------------------------- episodes
class EpisodeBatch:
    """B episodes of one scenario, each with its own ``np.random.Generator``.

    ``reset(indices, options)`` and ``step(indices, motion, scores)`` draw each episode's
    randomness from its own generator in a fixed order and run the batched core once, so B
    episodes here equal B single-episode batches draw for draw. ``state`` and ``last`` hold the
    current :class:`~tdoa_env.core.sim.SwarmState` and :class:`~tdoa_env.core.sim.StepOutput`.
    """

    def __init__(self, cfg: ScenarioConfig, batch: int, selection: str) -> None:
        self.cfg = cfg
        self.batch = batch
        self.selection = check_selection(selection)
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(batch)]
        self.state: SwarmState | None = None
        self.last: StepOutput | None = None

    @property
    def table(self) -> SubsetTable:
        """All C(n_uavs, n_select) sets, built on first use and cached per (M, k)."""
        return subset_table(self.cfg)

    def view(self) -> SwarmView:
        """What the swarm knows in every episode (the input of policies)."""
        if self.state is None:
            raise RuntimeError("call reset() first")
        return view_of(self.state)

    def observe(self, layout: str = "central", privileged: bool = False) -> np.ndarray:
        """:func:`observe` of every episode (with the truth only when ``privileged``)."""
        if self.state is None:
            raise RuntimeError("call reset() first")
        return observe(self.cfg, view_of(self.state), layout, self.state.emitter_pos if privileged else None)

    def seed(self, index: int, seed: int | None) -> None:
        """Reseed episode ``index`` (``None``: fresh entropy)."""
        self.rngs[index], _ = seeding.np_random(seed)

    def _reset_draws(
        self, indices: NDArray[np.intp], options: dict[str, Any] | None, strict: bool
    ) -> dict[str, np.ndarray]:
        draws = stack_draws([draw_reset(self.cfg, self.rngs[i]) for i in indices])
        if options:
            unknown = set(options) - set(RESET_OPTIONS)
            if unknown:
                msg = f"unknown reset option(s) {sorted(unknown)}; known: {list(RESET_OPTIONS)}"
                if strict:
                    raise ValueError(msg)
                warnings.warn(msg + " (ignored)", UserWarning, stacklevel=4)
            if "uav_positions" in options:
                pos = real_array("options['uav_positions']", options["uav_positions"])
                m = self.cfg.n_uavs
                if pos.shape != (m, 3) or not np.isfinite(pos).all():
                    raise ValueError(f"options['uav_positions'] must be a finite ({m}, 3) array, got {pos.shape}")
                if (pos[:, 2] < self.cfg.z_min).any() or (pos[:, 2] > self.cfg.z_max).any():
                    raise ValueError("options['uav_positions'] altitudes must lie in [z_min, z_max]")
                draws["uav_pos"] = np.broadcast_to(pos, draws["uav_pos"].shape).copy()
        return draws

    def reset(
        self, indices: NDArray[np.intp], options: dict[str, Any] | None = None, strict: bool = True
    ) -> StepOutput:
        """Reset the episodes at ``indices`` (all on the first call). Unknown option keys raise
        ``ValueError``, or only warn with ``strict=False`` (the PettingZoo front-ends: its API
        tests reset with arbitrary options)."""
        draws = self._reset_draws(indices, options, strict)
        new, out = reset_state(self.cfg, draws, self.table)
        if self.state is None or len(indices) == self.batch:
            self.state = new
            self.last = out
        else:
            self.state = _scatter(self.state, new, indices)
            self.last = _scatter(self.last, out, indices)
        return out

    def step(self, indices: NDArray[np.intp], motion: np.ndarray, scores: np.ndarray | None) -> StepOutput:
        """Step the episodes at ``indices`` with motion (len, M, 3) and scores (len, M) or None."""
        assert self.state is not None
        draws = stack_draws([draw_step(self.cfg, self.rngs[i]) for i in indices])
        whole = len(indices) == self.batch
        sub = self.state if whole else self.state.take(indices)
        new, out = step_state(self.cfg, sub, motion, draws, CORE_SELECTION[self.selection], scores, self.table)
        if whole:
            self.state, self.last = new, out
        else:
            self.state = _scatter(self.state, new, indices)
            self.last = _scatter(self.last, out, indices)
        return out


def _scatter(whole: Any, part: Any, indices: NDArray[np.intp]) -> Any:
    """A copy of the dataclass ``whole`` (SwarmState or StepOutput) with rows ``indices`` of each
    array field (and of each array in a dict field) replaced by ``part``'s."""
    assert whole is not None
    fields: dict[str, Any] = {}
    for name in whole.__dataclass_fields__:
        a, b = getattr(whole, name), getattr(part, name)
        if isinstance(a, dict):
            fields[name] = {key: _put(a[key], b[key], indices) for key in a}
        else:
            fields[name] = _put(a, b, indices)
    return type(whole)(**fields)


def _put(a: np.ndarray, b: np.ndarray, indices: NDArray[np.intp]) -> np.ndarray:
    out = np.array(a)
    out[indices] = b
    return out


# ---------------------------------------------------------------------------- observations
def observation_dim(cfg: ScenarioConfig, privileged: bool = False) -> int:
    """D = 8 M + 11 (+ 3 with ``privileged``): the same for the central and the agent layout."""
    return cfg.n_uavs * UAV_FEATURES + GLOBAL_FEATURES + (PRIVILEGED_FEATURES if privileged else 0)


def uav_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, M, 8): position relative to the emitter estimate / length_scale (x, y), altitude mapped
    to [-1, 1] over [z_min, z_max], speed / v_max, cos and sin of heading, climb / vz_max, and
    1 for members of the current localisation set."""
    est = view.track_mean[:, None, :3]
    rel = (view.uav_pos[..., :2] - est[..., :2]) / cfg.length_scale
    z = (2.0 * (view.uav_pos[..., 2] - cfg.z_min) / (cfg.z_max - cfg.z_min)) - 1.0
    sel = _membership(view)
    return np.concatenate(
        [rel, z[..., None], (view.uav_speed / cfg.v_max)[..., None], np.cos(view.uav_heading)[..., None],
         np.sin(view.uav_heading)[..., None], (view.uav_climb / cfg.vz_max)[..., None], sel[..., None]],
        axis=-1,
    )


def global_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, 11): emitter estimate relative to the start-box centre / length_scale (x, y) and z /
    length_scale; estimated velocity / max(emitter_speed, v_max); log10 of the track's position
    std per axis over sigma_eff, / 4; mission time fraction; log10(GDOP at the estimate /
    sigma_eff) / 4."""
    cx, cy = cfg.start_centre
    est = view.track_mean
    pos = np.stack([(est[:, 0] - cx), (est[:, 1] - cy), est[:, 2]], -1) / cfg.length_scale
    vel = est[:, 3:] / max(cfg.emitter_speed, cfg.v_max)
    std = np.sqrt(np.maximum(np.diagonal(view.track_cov, axis1=-2, axis2=-1)[:, :3], 1e-12))
    with np.errstate(divide="ignore"):
        logstd = np.log10(std / cfg.sigma_eff) / 4.0
        lg = np.log10(np.asarray(view.gdop_estimate) / cfg.sigma_eff) / 4.0
    t = (view.step / cfg.n_steps)[:, None]
    return np.concatenate([pos, vel, logstd, t, lg[:, None]], -1)


def relative_dim(cfg: ScenarioConfig, privileged: bool = False) -> int:
    """R = 16 + 8 k + 5 :data:`RELATIVE_NEIGHBOURS` (+ 3 with ``privileged``): 68 for k = 4, at any M."""
    return 16 + 8 * cfg.n_select + 5 * RELATIVE_NEIGHBOURS + (PRIVILEGED_FEATURES if privileged else 0)


def relative_length(cfg: ScenarioConfig) -> float:
    """The length L of the relative observation's :func:`symlog`: what a UAV flies in ten steps
    at full speed, ``10 v_max dt`` (5 km in the paper), m."""
    return 10.0 * cfg.v_max * cfg.dt


def symlog(x: np.ndarray, scale: float) -> np.ndarray:
    """``sign(x) log(1 + |x| / scale)``, elementwise: linear (x / scale) for |x| << scale and
    logarithmic beyond, so that 500 m (0.10), 5 km (0.69) and 200 km (3.7) are all O(1) at
    scale 5 km, where dividing by one length leaves either the near or the far end at ~0."""
    return np.sign(x) * np.log1p(np.abs(x) / scale)


def _body(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Vectors v (..., 3) in the frame of a UAV whose heading has cos c, sin s (...):
    x forward, y to the left, z up."""
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1], v[..., 2]], -1)


def _ego_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, M, 16) indices 0..15 of :func:`relative_features` (and of :func:`local_features`): the
    UAV's own state and the shared emitter estimate with its uncertainty, in the UAV's frame."""
    b, m = view.uav_speed.shape
    pos = view.uav_pos
    c, s = np.cos(view.uav_heading), np.sin(view.uav_heading)  # (B, M)
    ell = relative_length(cfg)
    sel = _membership(view)
    z = (2.0 * (pos[..., 2] - cfg.z_min) / (cfg.z_max - cfg.z_min)) - 1.0
    own = np.stack([z, view.uav_speed / cfg.v_max, view.uav_climb / cfg.vz_max, sel], -1)  # (B, M, 4)

    to_est = _body(view.track_mean[:, None, :3] - pos, c, s)  # (B, M, 3)
    dist = np.linalg.norm(to_est, axis=-1, keepdims=True)
    unit = np.divide(to_est, dist, out=np.zeros_like(to_est), where=dist > 0)
    vel = view.track_mean[:, None, 3:] / max(cfg.emitter_speed, cfg.v_max)
    vel = _body(np.broadcast_to(vel, (b, m, 3)), c, s)
    cov = view.track_cov[:, :3, :3]
    a, d, c2 = cov[:, 0, 0], cov[:, 1, 1], cov[:, 0, 1]
    major = 0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + c2 ** 2)  # the horizontal ellipse's major axis
    var = np.maximum(np.stack([0.5 * (a + d), major, cov[:, 2, 2]], -1), 1e-12)
    with np.errstate(divide="ignore"):
        logstd = np.log10(np.sqrt(var) / cfg.sigma_eff) / 4.0
    glob = np.concatenate([logstd, global_features(cfg, view)[:, 9:]], -1)  # (B, 5): log stds, time, log GDOP
    target = np.concatenate([unit, np.log1p(dist / ell), vel, np.broadcast_to(glob[:, None], (b, m, 5))], -1)
    return np.concatenate([own, target], -1)


def _nearest(view: SwarmView, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every UAV's ``min(n, M - 1)`` nearest other UAVs, nearest first (3-D distance, ties to the
    lower index): their indices and distances, each (B, M, min(n, M - 1))."""
    d = pairwise_distances(view.uav_pos)  # (B, M, M), diagonal +inf
    near = np.argsort(d, axis=-1, kind="stable")[..., : min(n, d.shape[-1] - 1)]
    return near, np.take_along_axis(d, near, -1)


def _membership(view: SwarmView) -> np.ndarray:
    """(B, M) 1.0 for the members of the current set."""
    sel = np.zeros(view.uav_speed.shape)
    np.put_along_axis(sel, view.selected, 1.0, axis=-1)
    return sel


def relative_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, M, R) every UAV's ego-centric, size-agnostic features (R = :func:`relative_dim`).

    Every vector is in the UAV's own frame (x along its heading, y to its left, z up) and every
    scalar is invariant under rotations about the vertical and horizontal translations of the
    whole scene, so that one rule serves every UAV in every orientation and place; lengths go
    through :func:`symlog` with L = :func:`relative_length`, so that km-scale geometry is O(1)
    (divided by ``length_scale``, 228 km in the paper, it would be ~0.004). The count does not
    depend on M: the same network flies a swarm of any size.

    | index | content |
    |---|---|
    | 0 | own altitude mapped to [-1, 1] over [z_min, z_max] |
    | 1 | own speed / v_max |
    | 2 | own climb rate / vz_max |
    | 3 | 1 if the UAV is in the localisation set |
    | 4..6 | unit vector from the UAV to the emitter estimate |
    | 7 | log(1 + distance to the estimate / L) |
    | 8..10 | estimated emitter velocity / max(emitter_speed, v_max) |
    | 11..13 | log10(track position std / sigma_eff) / 4: horizontal RMS, horizontal major axis, vertical |
    | 14 | mission time fraction |
    | 15 | log10(GDOP of the set at the estimate / sigma_eff) / 4 |
    | 16 + 8 j + 0..2 | set member j (in set order, reference first) minus own position, symlog |
    | 16 + 8 j + 3 | 1 if member j is this UAV |
    | 16 + 8 j + 4..6 | unit vector from the emitter estimate to member j |
    | 16 + 8 j + 7 | log(1 + member j's distance to the estimate / L) |
    | 16 + 8 k + 5 n + 0..2 | n-th nearest other UAV minus own position, symlog |
    | 16 + 8 k + 5 n + 3 | 1 if that UAV is in the set |
    | 16 + 8 k + 5 n + 4 | 1 if the row is a UAV (0: padding, the swarm has fewer others) |

    Index 15 (and 11..13 for a degenerate track) is +-inf where the GDOP is infinite (a
    degenerate set); :func:`observe` clips every feature to [-10, 10].

    The members' unit vectors seen from the estimate are what the set's GDOP is made of (the
    TDOA Fisher information is built from their differences, and the gradient with respect to a
    receiver from its unit vector over its range): given directly, a network need not
    reconstruct them from differences of log-scaled positions.
    """
    b, m = view.uav_speed.shape
    k = view.selected.shape[-1]
    pos = view.uav_pos
    c, s = np.cos(view.uav_heading), np.sin(view.uav_heading)  # (B, M)
    ell = relative_length(cfg)
    sel = _membership(view)
    ego = _ego_features(cfg, view)

    rows = np.arange(b)[:, None, None]
    members = pos[rows[..., 0], view.selected]  # (B, k, 3)
    rel_m = _body(members[:, None] - pos[:, :, None], c[..., None], s[..., None])  # (B, M, k, 3)
    is_self = (view.selected[:, None, :] == np.arange(m)[None, :, None]).astype(float)
    from_est = members - view.track_mean[:, None, :3]  # (B, k, 3)
    rng_m = np.linalg.norm(from_est, axis=-1, keepdims=True)
    u_m = np.divide(from_est, rng_m, out=np.zeros_like(from_est), where=rng_m > 0)
    u_m = _body(np.broadcast_to(u_m[:, None], (b, m, k, 3)), c[..., None], s[..., None])
    mem = np.concatenate([symlog(rel_m, ell), is_self[..., None], u_m,
                          np.broadcast_to(np.log1p(rng_m / ell)[:, None], (b, m, k, 1))], -1).reshape(b, m, 8 * k)

    n = RELATIVE_NEIGHBOURS
    near, _ = _nearest(view, n)  # (B, M, have)
    have = near.shape[-1]
    rel_n = _body(pos[rows, near] - pos[:, :, None], c[..., None], s[..., None])
    nb = np.zeros((b, m, n, 5))
    nb[:, :, :have] = np.concatenate([symlog(rel_n, ell), sel[rows, near][..., None], np.ones((b, m, have, 1))],
                                     -1)
    return np.concatenate([ego, mem, nb.reshape(b, m, 5 * n)], -1)


def local_dim(cfg: ScenarioConfig, privileged: bool = False) -> int:
    """L = 16 + 7 :data:`LOCAL_NEIGHBOURS` (+ 3 with ``privileged``): 58, at any M and k."""
    return 16 + 7 * LOCAL_NEIGHBOURS + (PRIVILEGED_FEATURES if privileged else 0)


def local_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, M, L) every UAV's partial view (L = :func:`local_dim`): what it knows itself, what the
    fusion centre broadcasts, and its neighbours within ``comm_range``; no state of a UAV beyond
    it enters directly (through the broadcast it does: the estimate, its uncertainty and the
    set's GDOP come from the set's measurements, wherever its members are).

    Indices 0..15 are :func:`relative_features`' (own altitude, speed, climb rate and membership
    flag; the shared emitter estimate, its velocity and uncertainty, the mission time and the
    set's GDOP at the estimate, all in the UAV's frame): the fusion centre's broadcast. Then the
    :data:`LOCAL_NEIGHBOURS` nearest other UAVs within ``comm_range`` (3-D distance <=
    ``comm_range``, the communication constraint's own test), nearest first; rows past the last
    such neighbour are zero with ``valid`` = 0, so the size depends on neither M nor the range:

    | index | content |
    |---|---|
    | 16 + 7 n + 0..2 | n-th nearest neighbour minus own position, own frame, symlog with L = :func:`relative_length` |
    | 16 + 7 n + 3 | 1 if that neighbour is in the localisation set |
    | 16 + 7 n + 4, 5 | cos and sin of its heading relative to own |
    | 16 + 7 n + 6 | valid: 1 for a neighbour, 0 for padding (none within range) |

    Unlike :func:`relative_features` it holds no positions of the set's members: a UAV knows
    where its neighbours are, not where the far side of the swarm is.
    """
    b, m = view.uav_speed.shape
    pos = view.uav_pos
    c, s = np.cos(view.uav_heading), np.sin(view.uav_heading)
    sel = _membership(view)
    n = LOCAL_NEIGHBOURS
    near, dist = _nearest(view, n)  # (B, M, have)
    have = near.shape[-1]
    rows = np.arange(b)[:, None, None]
    heard = dist <= cfg.comm_range  # (B, M, have)
    rel = symlog(_body(pos[rows, near] - pos[:, :, None], c[..., None], s[..., None]), relative_length(cfg))
    dh = view.uav_heading[rows, near] - view.uav_heading[:, :, None]
    block = np.concatenate([rel, sel[rows, near][..., None], np.cos(dh)[..., None], np.sin(dh)[..., None],
                            np.ones((b, m, have, 1))], -1) * heard[..., None]
    nb = np.zeros((b, m, n, 7))
    nb[:, :, :have] = block
    return np.concatenate([_ego_features(cfg, view), nb.reshape(b, m, 7 * n)], -1)


def _finish(x: np.ndarray) -> np.ndarray:
    return np.clip(np.nan_to_num(x, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND), -OBS_BOUND, OBS_BOUND).astype(
        np.float32)


def observe(cfg: ScenarioConfig, view: SwarmView, layout: str = "central", truth: np.ndarray | None = None
            ) -> np.ndarray:
    """The observation of B episodes, float32 in [-10, 10].

    Args:
        cfg: the scenario. view: what the swarm knows (B episodes).
        layout: ``"central"``: (B, D), every UAV's 8 features in index order, then the 11 global
            ones; ``"agent"``: (B, M, D), for agent i its own features first, then the other UAVs
            in index order, then the global features (one layout for every agent: parameter
            sharing); ``"relative"``: (B, M, R), :func:`relative_features` (any M, one layout for
            every agent and for the central env's set observation); ``"local"``: (B, M, L),
            :func:`local_features` (any M; no UAV beyond ``comm_range`` directly).
        truth: (B, 3) true emitter positions, m, for ``privileged`` observations only: appends
            (truth - estimate) / (100 sigma_eff) (to every row of the per-UAV layouts).
    """
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    b = view.batch_size
    if layout in ("relative", "local"):
        rows = relative_features(cfg, view) if layout == "relative" else local_features(cfg, view)
        if truth is not None:
            err = (np.asarray(truth) - view.track_mean[:, :3]) / (100.0 * cfg.sigma_eff)
            rows = np.concatenate([rows, np.broadcast_to(err[:, None], (b, cfg.n_uavs, 3))], -1)
        return _finish(rows)
    u = uav_features(cfg, view)  # (B, M, F)
    g = global_features(cfg, view)
    extra = [] if truth is None else [(np.asarray(truth) - view.track_mean[:, :3]) / (100.0 * cfg.sigma_eff)]
    if layout == "central":
        return _finish(np.concatenate([u.reshape(b, -1), g] + extra, -1))
    m = cfg.n_uavs
    order = np.array([[i] + [j for j in range(m) if j != i] for i in range(m)])  # (M, M)
    parts = [u[:, order, :].reshape(b, m, -1)] + [np.broadcast_to(x[:, None, :], (b, m, x.shape[-1]))
                                                  for x in [g] + extra]
    return _finish(np.concatenate(parts, -1))


def per_agent_dim(cfg: ScenarioConfig, observation: str, privileged: bool = False) -> int:
    """One agent's observation size: D (``"slots"``), R (``"relative"``) or L (``"local"``)."""
    sizes = {"slots": observation_dim, "relative": relative_dim, "local": local_dim}
    return sizes[check_observation(observation)](cfg, privileged)


def observe_with_state(cfg: ScenarioConfig, view: SwarmView, observation: str) -> np.ndarray:
    """(B, M, P + D): each agent's observation (P = :func:`per_agent_dim`, the layout of
    ``observation``) followed by the centralised state (the central slot observation, D = 8 M +
    11, what the PettingZoo env's ``state()`` returns): the input of a centralised critic that
    shares the network's rows with a decentralised actor, which reads the first P only."""
    own = observe(cfg, view, observation_layout(observation, per_agent=True))
    state = observe(cfg, view, "central")
    return np.concatenate([own, np.broadcast_to(state[:, None], own.shape[:2] + state.shape[-1:])], -1)


def observation_space_of(cfg: ScenarioConfig, observation: str, per_agent: bool, privileged: bool = False,
                         with_state: bool = False):
    """The Box an env declares: ``per_agent`` (the PettingZoo envs, one agent's) gives (D,) for
    ``"slots"``, (R,) for ``"relative"`` and (L,) for ``"local"``; central gives (D,), (M, R)
    and (M, L): the set of every UAV's rows (a shared per-UAV network consumes it row by row).
    ``with_state`` (per agent): one agent's rows of :func:`observe_with_state`, (P + D,)."""
    from gymnasium import spaces

    size = per_agent_dim(cfg, observation, privileged) + (observation_dim(cfg) if with_state else 0)
    shape: tuple[int, ...] = (size,) if per_agent or observation == "slots" else (cfg.n_uavs, size)
    return spaces.Box(-OBS_BOUND, OBS_BOUND, shape, dtype=np.float32)


def central_action_space(cfg: ScenarioConfig, selection: str, flat_action: bool):
    """The central envs' action Box: (M, 3), or (M, 4) with ``selection="action"``; flattened to
    (M * width,) with ``flat_action`` (``ValueError`` unless it is a bool)."""
    from gymnasium import spaces

    if not isinstance(flat_action, bool):
        raise ValueError(f"flat_action must be a bool, got {flat_action!r}")
    shape: tuple[int, ...] = (cfg.n_uavs, action_width(selection))
    if flat_action:
        shape = (shape[0] * shape[1],)
    return spaces.Box(-1.0, 1.0, shape, dtype=np.float32)


def observation_layout(observation: str, per_agent: bool) -> str:
    """The :func:`observe` layout behind an env's ``observation`` choice."""
    if check_observation(observation) != "slots":
        return observation
    return "agent" if per_agent else "central"


# ---------------------------------------------------------------------------- rewards
@dataclass(frozen=True)
class Rewards:
    """team: (B,) the centralised reward; agents: (B, M) each agent's (PettingZoo, SB3 sharing);
    cost: (B,) the step's team cost; agent_costs: (B, M) each agent's own cost (:func:`costs`)."""

    team: np.ndarray
    agents: np.ndarray
    cost: np.ndarray
    agent_costs: np.ndarray


def gdop_reward(cfg: ScenarioConfig, gdop_m: np.ndarray) -> np.ndarray:
    """The shared accuracy term: -log10(GDOP / sigma_eff), minus decades of unitless GDOP.

    The free-placement optimum (GDOP 1.5 sigma) scores -0.18, the paper's start (~70) -1.85 (both
    for the unconstrained 3-D GDOP; with the scenario's altitude_constraint the GDOP, and so the
    score, is the constrained one, higher at the same geometry); a
    degenerate set scores :data:`REWARD_FLOOR`. Maximising its discounted sum minimises the
    discounted sum of log-GDOP, the scale-free form of the paper's objective (eq 32)."""
    with np.errstate(divide="ignore"):
        r = -np.log10(np.asarray(gdop_m) / cfg.sigma_eff)
    return np.maximum(np.where(np.isfinite(r), r, REWARD_FLOOR), REWARD_FLOOR)


def costs(cfg: ScenarioConfig, out: StepOutput) -> np.ndarray:
    """(B, M) each UAV's cost of a step: the scenario's weight (``penalty_separation``,
    ``penalty_comm``, ``penalty_no_fly``; 1 each by default, so that a cost counts UAV-steps) for
    every constraint of :data:`COST_KEYS` it violates after the step."""
    v = out.violations
    return (cfg.penalty_separation * v["separation"] + cfg.penalty_comm * v["comm"]
            + cfg.penalty_no_fly * v["no_fly"])


penalties = costs
"""The same per-UAV weights: what ``reward="penalised"`` subtracts (the name of the v0 docs)."""


def rewards(cfg: ScenarioConfig, out: StepOutput, reward: str = "penalised") -> Rewards:
    """The rewards and costs of a step. ``reward="penalised"``: ``team`` = accuracy term minus
    every UAV's cost (the v0 central env's reward), ``agents`` = accuracy term minus the agent's
    own cost; ``reward="accuracy"``: both are the accuracy term alone (the v1 ids). ``cost`` and
    ``agent_costs`` are the same in both."""
    shared = gdop_reward(cfg, out.gdop)
    per_uav = costs(cfg, out)
    team_cost = per_uav.sum(-1)
    if check_reward(reward) == "accuracy":
        return Rewards(team=shared, agents=np.repeat(shared[:, None], per_uav.shape[-1], -1), cost=team_cost,
                       agent_costs=per_uav)
    return Rewards(team=shared - team_cost, agents=shared[:, None] - per_uav, cost=team_cost, agent_costs=per_uav)


# ---------------------------------------------------------------------------- infos
def infos(cfg: ScenarioConfig, state: SwarmState, out: StepOutput) -> dict[str, np.ndarray]:
    """Every entry of :data:`INFO_KEYS`, batched: arrays with leading axis B (fresh copies);
    ``cost`` is the team's (the PettingZoo envs put each agent's own, :func:`costs`, in its info)."""
    v = out.violations
    mask = np.zeros(state.uav_speed.shape, dtype=np.int8)
    np.put_along_axis(mask, out.selected, 1, axis=-1)
    return {
        "gdop": np.array(out.gdop),
        "gdop_estimate": np.array(out.gdop_estimate),
        "selected": np.array(out.selected),
        "selected_mask": mask,
        "fix": np.array(state.fix),
        "fix_error_m": np.array(out.fix_error),
        "track_error_m": np.array(out.track_error),
        "track": np.array(state.track_mean),
        "fix_accepted": np.array(out.fix_accepted),
        "violations_separation": v["separation"].sum(-1),
        "violations_comm": v["comm"].sum(-1),
        "violations_no_fly": v["no_fly"].sum(-1),
        "cost": costs(cfg, out).sum(-1).astype(float),
        "step": np.array(state.step),
        "emitter_true": np.array(state.emitter_pos),
    }


def info_row(batched: dict[str, np.ndarray], b: int) -> dict[str, Any]:
    """Episode b of :func:`infos`: scalars as Python numbers, the rest as arrays."""
    row: dict[str, Any] = {}
    for key, value in batched.items():
        x = value[b]
        row[key] = x.item() if np.ndim(x) == 0 else np.array(x)
    return row
