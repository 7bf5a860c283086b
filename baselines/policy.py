"""The policy interface every planner, heuristic and trained agent implements.

A policy sees only :class:`~tdoa_env.core.sim.SwarmView` (what the swarm knows: UAV states, the
tracker's estimate, the current set) and returns actions for a batch of B episodes in the action
layout of the env's selection mode (``policy.selection``): ``(B, M, 3)`` motion commands for
``"best"`` and ``"fixed"``, ``(B, M, 4)`` with a selection score for ``"action"``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from tdoa_env.core import ScenarioConfig, SubsetTable, SwarmView, action_towards, wrap_angle

__all__ = ["Policy", "steer", "bearing_to", "spread_altitudes", "wrap_angle"]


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
