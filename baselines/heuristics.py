"""Simple policies: hold still, random, and a hand-written altitude-spreading heuristic."""

from __future__ import annotations

import numpy as np

from tdoa_env.core import ScenarioConfig, SubsetTable, SwarmView

from .policy import bearing_to, spread_altitudes, steer


class HoldPolicy:
    """Zero action: every UAV keeps its speed, heading and climb rate (hovers from the start).

    With ``selection="fixed"`` this is the paper's "selected UAVs" baseline; with ``"best"``
    it is re-selection without motion."""

    def __init__(self, selection: str = "fixed", name: str | None = None) -> None:
        self.selection = selection
        self.name = name or ("fixed" if selection == "fixed" else "reselect")
        self._m = 0

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self._m = cfg.n_uavs

    def act(self, view: SwarmView) -> np.ndarray:
        return np.zeros((view.batch_size, self._m, 3))


class RandomPolicy:
    """Uniform random motion commands, re-selection of the best set every step."""

    name = "random"
    selection = "best"

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self._m = cfg.n_uavs
        self._rng = rng

    def act(self, view: SwarmView) -> np.ndarray:
        return self._rng.uniform(-1.0, 1.0, (view.batch_size, self._m, 3))


class AltitudeSpreadHeuristic:
    """Hand-written heuristic (VMAS style, the proof that flying improves the reward):

    every UAV flies towards the emitter estimate at full speed; the UAVs of the current set climb
    or descend to altitudes spread evenly over [z_min, z_max] (ranked by their present altitude,
    so nobody crosses), the others hold their altitude. The env re-selects the best set.
    """

    name = "altitude-spread"
    selection = "best"

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self.cfg = cfg

    def act(self, view: SwarmView) -> np.ndarray:
        cfg = self.cfg
        b, m = view.uav_speed.shape
        alt = view.uav_pos[..., 2].copy()
        targets = spread_altitudes(cfg, np.take_along_axis(alt, view.selected, 1))
        np.put_along_axis(alt, view.selected, targets, axis=1)
        heading = bearing_to(view, view.predicted)
        return steer(cfg, view, heading, np.full((b, m), cfg.v_max), alt)
