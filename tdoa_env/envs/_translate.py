"""What the front-ends share: a batch of episodes with their own generators, and the translation of
core state into observations, rewards and infos. No simulation logic lives here.
"""

from __future__ import annotations

import warnings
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
    draw_reset,
    draw_step,
    reset_state,
    shared_reward,
    stack_draws,
    step_state,
    subset_table,
    view_of,
)
from ..core._util import real_array

OBS_BOUND = 10.0
UAV_FEATURES = 8
GLOBAL_FEATURES = 11
PRIVILEGED_FEATURES = 3
SELECTION_MODES = ("best", "action", "fixed")
_CORE_SELECTION = {"best": "best", "action": "scores", "fixed": "fixed"}
RESET_OPTIONS = ("uav_positions",)


def check_selection(selection: str) -> str:
    if selection not in SELECTION_MODES:
        raise ValueError(f"selection must be one of {SELECTION_MODES}, got {selection!r}")
    return selection


def check_config(config: ScenarioConfig | None) -> ScenarioConfig:
    if config is None:
        return ScenarioConfig()
    if not isinstance(config, ScenarioConfig):
        raise ValueError(f"config must be a ScenarioConfig, got {type(config).__name__}")
    return config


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


class EpisodeBatch:
    """B episodes of one scenario, each with its own ``np.random.Generator``.

    ``reset(indices, seeds)`` and ``step(actions)`` draw each episode's randomness from its own
    generator in a fixed order and run the batched core once, so B episodes here equal B
    single-episode batches draw for draw.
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
        """What the swarm knows in every episode (the input of planners and heuristics)."""
        if self.state is None:
            raise RuntimeError("call reset() first")
        return view_of(self.state)

    def seed(self, index: int, seed: int | None) -> None:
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
            self.last = _scatter_output(self.last, out, indices)
        return out

    def step(self, indices: NDArray[np.intp], motion: np.ndarray, scores: np.ndarray | None) -> StepOutput:
        """Step the episodes at ``indices`` with motion (len, M, 3) and scores (len, M) or None."""
        assert self.state is not None
        draws = stack_draws([draw_step(self.cfg, self.rngs[i]) for i in indices])
        whole = len(indices) == self.batch
        sub = self.state if whole else self.state.take(indices)
        new, out = step_state(self.cfg, sub, motion, draws, _CORE_SELECTION[self.selection], scores, self.table)
        if whole:
            self.state, self.last = new, out
        else:
            self.state = _scatter(self.state, new, indices)
            self.last = _scatter_output(self.last, out, indices)
        return out


def _scatter(state: SwarmState, part: SwarmState, indices: NDArray[np.intp]) -> SwarmState:
    fields = {}
    for name in state.__dataclass_fields__:
        a = np.array(getattr(state, name))
        a[indices] = getattr(part, name)
        fields[name] = a
    return SwarmState(**fields)


def _scatter_output(whole: StepOutput | None, part: StepOutput, indices: NDArray[np.intp]) -> StepOutput:
    assert whole is not None
    fields: dict[str, Any] = {}
    for name in whole.__dataclass_fields__:
        a, b = getattr(whole, name), getattr(part, name)
        if isinstance(a, dict):
            merged = {}
            for key in a:
                arr = np.array(a[key])
                arr[indices] = b[key]
                merged[key] = arr
            fields[name] = merged
        else:
            arr = np.array(a)
            arr[indices] = b
            fields[name] = arr
    return StepOutput(**fields)


def split_action(action: np.ndarray, selection: str) -> tuple[np.ndarray, np.ndarray | None]:
    """(..., M, 3 or 4) validated action -> motion (..., M, 3) and scores (..., M) or None."""
    if selection == "action":
        return action[..., :3], action[..., 3]
    return action, None


def penalties(cfg: ScenarioConfig, out: StepOutput) -> np.ndarray:
    """(B, M) each UAV's constraint penalty: the configured weight per violated constraint."""
    v = out.violations
    return (cfg.penalty_separation * v["separation"] + cfg.penalty_comm * v["comm"]
            + cfg.penalty_no_fly * v["no_fly"])


def team_reward(cfg: ScenarioConfig, out: StepOutput) -> np.ndarray:
    """(B,) the centralised reward: shared GDOP reward minus every UAV's penalties."""
    return shared_reward(cfg, out.gdop) - penalties(cfg, out).sum(-1)


def uav_features(cfg: ScenarioConfig, state: SwarmState) -> np.ndarray:
    """(B, M, 8): position relative to the emitter estimate / length_scale (x, y), altitude mapped
    to [-1, 1] over [z_min, z_max], speed / v_max, cos and sin of heading, climb / vz_max, and
    1 for members of the current localisation set."""
    est = state.track_mean[:, None, :3]
    rel = (state.uav_pos[..., :2] - est[..., :2]) / cfg.length_scale
    z = (2.0 * (state.uav_pos[..., 2] - cfg.z_min) / (cfg.z_max - cfg.z_min)) - 1.0
    sel = np.zeros(state.uav_speed.shape)
    np.put_along_axis(sel, state.selected, 1.0, axis=-1)
    return np.concatenate(
        [rel, z[..., None], (state.uav_speed / cfg.v_max)[..., None], np.cos(state.uav_heading)[..., None],
         np.sin(state.uav_heading)[..., None], (state.uav_climb / cfg.vz_max)[..., None], sel[..., None]],
        axis=-1,
    )


def global_features(cfg: ScenarioConfig, state: SwarmState, out: StepOutput) -> np.ndarray:
    """(B, 11): emitter estimate relative to the start-box centre / length_scale (x, y) and z /
    length_scale; estimated velocity / max(emitter_speed, v_max); log10 of the track's position
    std per axis over sigma_eff, / 4; mission time fraction; log10(GDOP at the estimate /
    sigma_eff) / 4."""
    cx, cy = cfg.start_centre
    est = state.track_mean
    pos = np.stack([(est[:, 0] - cx), (est[:, 1] - cy), est[:, 2]], -1) / cfg.length_scale
    vel = est[:, 3:] / max(cfg.emitter_speed, cfg.v_max)
    std = np.sqrt(np.maximum(np.diagonal(state.track_cov, axis1=-2, axis2=-1)[:, :3], 1e-12))
    with np.errstate(divide="ignore"):
        logstd = np.log10(std / cfg.sigma_eff) / 4.0
        lg = np.log10(np.asarray(out.gdop_estimate) / cfg.sigma_eff) / 4.0
    t = (state.step / cfg.n_steps)[:, None]
    return np.concatenate([pos, vel, logstd, t, lg[:, None]], -1)


def privileged_features(cfg: ScenarioConfig, state: SwarmState) -> np.ndarray:
    """(B, 3): (true emitter - estimate) / (100 sigma_eff). Only with ``privileged=True``."""
    return (state.emitter_pos - state.track_mean[:, :3]) / (100.0 * cfg.sigma_eff)


def _finish(x: np.ndarray) -> np.ndarray:
    return np.clip(np.nan_to_num(x, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND), -OBS_BOUND, OBS_BOUND).astype(
        np.float32)


def central_obs_dim(cfg: ScenarioConfig, privileged: bool) -> int:
    return cfg.n_uavs * UAV_FEATURES + GLOBAL_FEATURES + (PRIVILEGED_FEATURES if privileged else 0)


def central_observation(cfg: ScenarioConfig, state: SwarmState, out: StepOutput, privileged: bool) -> np.ndarray:
    """(B, M * 8 + 11 [+ 3]) float32 in [-10, 10]: every UAV's features, then the global ones."""
    parts = [uav_features(cfg, state).reshape(state.batch_size, -1), global_features(cfg, state, out)]
    if privileged:
        parts.append(privileged_features(cfg, state))
    return _finish(np.concatenate(parts, -1))


def agent_observations(cfg: ScenarioConfig, state: SwarmState, out: StepOutput, privileged: bool) -> np.ndarray:
    """(B, M, M * 8 + 11 [+ 3]) float32: for agent i its own features first, then the other UAVs in
    index order, then the global features (the same layout for every agent: parameter sharing)."""
    u = uav_features(cfg, state)  # (B, M, F)
    m = cfg.n_uavs
    order = np.array([[i] + [j for j in range(m) if j != i] for i in range(m)])  # (M, M)
    per_agent = u[:, order, :].reshape(state.batch_size, m, -1)
    g = global_features(cfg, state, out)
    parts = [per_agent, np.broadcast_to(g[:, None, :], (state.batch_size, m, g.shape[-1]))]
    if privileged:
        pf = privileged_features(cfg, state)
        parts.append(np.broadcast_to(pf[:, None, :], (state.batch_size, m, pf.shape[-1])))
    return _finish(np.concatenate(parts, -1))


def info_at(state: SwarmState, out: StepOutput, b: int) -> dict[str, Any]:
    """The info dict of episode b: gdop (m, at the truth), gdop_estimate (m), selected (k,),
    fix (3,) m (+inf: none), fix_error_m, track_error_m, track (6,), fix_accepted, violations
    (counts per constraint), step, and emitter_true (3,) for scoring only."""
    v = out.violations
    return {
        "gdop": float(out.gdop[b]),
        "gdop_estimate": float(out.gdop_estimate[b]),
        "selected": np.array(out.selected[b]),
        "fix": np.array(state.fix[b]),
        "fix_error_m": float(out.fix_error[b]),
        "track_error_m": float(out.track_error[b]),
        "track": np.array(state.track_mean[b]),
        "fix_accepted": bool(out.fix_accepted[b]),
        "violations": {k: int(v[k][b].sum()) for k in v},
        "step": int(state.step[b]),
        "emitter_true": np.array(state.emitter_pos[b]),
    }


def snapshot(state: SwarmState, b: int = 0) -> dict[str, Any]:
    """Copies of what the renderer draws of episode b at this step."""
    return {"uav_pos": state.uav_pos[b].copy(), "emitter": state.emitter_pos[b].copy(), "fix": state.fix[b].copy(),
            "track": state.track_mean[b, :3].copy(), "selected": state.selected[b].copy(), "step": int(state.step[b])}


class Recorder:
    """An episode's history for rendering and the lazily built matplotlib renderer (shared by the
    single and PettingZoo envs; nothing is kept without a render mode)."""

    def __init__(self, cfg: ScenarioConfig, render_mode: str | None) -> None:
        self.cfg = cfg
        self.render_mode = render_mode
        self.history: list[dict[str, Any]] = []
        self._renderer: Any = None

    def clear(self) -> None:
        self.history = []

    def record(self, state: SwarmState | None) -> None:
        if self.render_mode is not None and state is not None:
            self.history.append(snapshot(state))

    def render(self, last: StepOutput | None) -> np.ndarray | None:
        """The frame for ``rgb_array``; draws the window and returns None for ``human``."""
        if self.render_mode is None:
            return None
        from .render import SwarmRenderer

        if self._renderer is None:
            self._renderer = SwarmRenderer(self.cfg, human=self.render_mode == "human")
        frame = self._renderer.draw(self.history, last)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
