"""The policy interface every planner, heuristic and trained agent implements.

A policy sees only :class:`~tdoa_env.core.sim.SwarmView` (what the swarm knows: UAV states, the
tracker's estimate, the current set) and returns actions for a batch of B episodes in the action
layout of the env's selection mode (``policy.selection``): ``(B, M, 3)`` motion commands for
``"best"`` and ``"fixed"``, ``(B, M, 4)`` with a selection score for ``"action"``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from tdoa_env.core import ScenarioConfig, SubsetTable, SwarmView


@runtime_checkable
class Policy(Protocol):
    """name: label in results; selection: env selection mode the policy needs."""

    name: str
    selection: str

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        """Start of an episode (batch): scenario, the set table and the policy's own generator."""

    def act(self, view: SwarmView) -> np.ndarray:
        """Actions for every episode of the batch."""


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def steer(
    cfg: ScenarioConfig,
    view: SwarmView,
    heading: np.ndarray,
    speed: np.ndarray,
    altitude: np.ndarray,
) -> np.ndarray:
    """Actions (B, M, 3) that move each UAV towards a wanted heading (rad), speed (m/s) and
    altitude (m), each (B, M), as far as one step's limits allow."""
    a0 = (np.clip(speed, cfg.v_min, cfg.v_max) - view.uav_speed) / cfg.dv_max
    a1 = wrap_angle(heading - view.uav_heading) / cfg.dtheta_max
    want_climb = np.clip((altitude - view.uav_pos[..., 2]) / cfg.dt, -cfg.vz_max, cfg.vz_max)
    a2 = (want_climb - view.uav_climb) / cfg.dvz_max
    return np.clip(np.stack([a0, a1, a2], -1), -1.0, 1.0)


def bearing_to(view: SwarmView, target: np.ndarray) -> np.ndarray:
    """(B, M) heading from every UAV to target (B, 3), rad."""
    d = target[:, None, :2] - view.uav_pos[..., :2]
    return np.arctan2(d[..., 1], d[..., 0])


def spread_altitudes(cfg: ScenarioConfig, altitude: np.ndarray) -> np.ndarray:
    """Target altitudes (..., k) spread evenly over [z_min, z_max] for sets whose members are at
    ``altitude`` (..., k), ranked by present altitude so that nobody crosses."""
    rank = np.argsort(np.argsort(altitude, axis=-1), axis=-1)
    return np.linspace(cfg.z_min, cfg.z_max, altitude.shape[-1])[rank]
