"""The policy interface every planner, heuristic and trained agent implements.

A policy sees only :class:`~tdoa_env.core.sim.SwarmView` (what the swarm knows: UAV states, the
tracker's estimate, the current set) and returns actions for a batch of B episodes in the action
layout of the env's selection mode (``policy.selection``): ``(B, M, 3)`` motion commands for
``"best"`` and ``"fixed"``, ``(B, M, 4)`` with a selection score for ``"action"``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from tdoa_env.core import ScenarioConfig, SubsetTable, SwarmView, action_towards, wrap_angle

__all__ = ["Policy", "ObservationPolicy", "steer", "bearing_to", "spread_altitudes", "wrap_angle"]


@runtime_checkable
class Policy(Protocol):
    """name: label in results; selection: env selection mode the policy needs."""

    name: str
    selection: str

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        """Start of an episode (batch): scenario, the set table and the policy's own generator."""

    def act(self, view: SwarmView) -> np.ndarray:
        """Actions for every episode of the batch."""


def steer(
    cfg: ScenarioConfig,
    view: SwarmView,
    heading: np.ndarray,
    speed: np.ndarray,
    altitude: np.ndarray,
) -> np.ndarray:
    """Actions (B, M, 3) that move each UAV towards a wanted heading (rad), speed (m/s) and
    altitude (m), each (B, M), as far as one step's limits allow
    (:func:`tdoa_env.core.motion.action_towards` with the climb rate that reaches the altitude
    in one step)."""
    return action_towards(cfg, view.uav_speed, view.uav_heading, view.uav_climb, speed, heading,
                          (altitude - view.uav_pos[..., 2]) / cfg.dt)


def bearing_to(view: SwarmView, target: np.ndarray) -> np.ndarray:
    """(B, M) heading from every UAV to target (B, 3), rad."""
    d = target[:, None, :2] - view.uav_pos[..., :2]
    return np.arctan2(d[..., 1], d[..., 0])


def spread_altitudes(cfg: ScenarioConfig, altitude: np.ndarray) -> np.ndarray:
    """Target altitudes (..., k) spread evenly over [z_min, z_max] for sets whose members are at
    ``altitude`` (..., k), ranked by present altitude so that nobody crosses."""
    rank = np.argsort(np.argsort(altitude, axis=-1), axis=-1)
    return np.linspace(cfg.z_min, cfg.z_max, altitude.shape[-1])[rank]


class ObservationPolicy:
    """A policy over the envs' per-agent observations, for rules and learners outside SB3.

    ``fn`` maps one episode's observations to actions: by default an (M, P) float32 array (row
    i UAV i's observation of layout ``observation``, P = its per-agent size, what the PettingZoo
    env gives agent i) to an (M, 3) array, or (M, 4) with ``selection="action"`` (the last
    column the agent's bid for the set); with ``dict_form=True`` PettingZoo's form, a dict
    ``{"uav_0": obs, ...}`` to a dict of actions. It is called once per step and episode;
    actions are clipped to [-1, 1] by the env. ``name`` is the label in results.
    """

    def __init__(self, fn: Callable[[Any], Any], observation: str = "local", selection: str = "best",
                 name: str = "observation-policy", dict_form: bool = False) -> None:
        from tdoa_env.envs.interface import check_observation, check_selection

        if not callable(fn):
            raise ValueError(f"fn must be callable, got {fn!r}")
        self.fn = fn
        self.observation = check_observation(observation)
        self.selection = check_selection(selection)
        self.name = str(name)
        self.dict_form = bool(dict_form)

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng

    def act(self, view: SwarmView) -> np.ndarray:
        from tdoa_env.envs.interface import action_width, observation_layout, observe

        obs = observe(self.cfg, view, observation_layout(self.observation, per_agent=True))  # (B, M, P)
        m, width = obs.shape[1], action_width(self.selection)
        out = np.empty((obs.shape[0], m, width))
        for b in range(obs.shape[0]):
            if self.dict_form:
                acts = self.fn({f"uav_{i}": obs[b, i] for i in range(m)})
                missing = [f"uav_{i}" for i in range(m) if not isinstance(acts, dict) or f"uav_{i}" not in acts]
                if missing:
                    raise ValueError(f"{self.name}: fn must return a dict with an action per agent, missing {missing}")
                a = np.stack([np.asarray(acts[f"uav_{i}"], dtype=float) for i in range(m)])
            else:
                a = np.asarray(self.fn(obs[b]), dtype=float)
            if a.shape != (m, width) or not np.isfinite(a).all():
                raise ValueError(f"{self.name}: fn must return finite actions of shape {(m, width)}, got {a.shape}")
            out[b] = a
        return out
