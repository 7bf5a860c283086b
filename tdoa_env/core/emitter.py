"""Emitter motion models: a small registry that the simulation (and anything that needs the
emitter's path, such as the harness's lower bound, through the simulation) uses.

A model is a step function and, optionally, an initial-heading rule::

    def step(cfg, step, position, heading, turn) -> (position, heading)

with ``step`` (B,) the index of the step being entered (1 for the first), ``position`` (B, 3) m,
``heading`` (B,) rad and ``turn`` (B,) standard normals drawn for the step (used or not, always
drawn, so that every model keeps the draw order). Every model starts at the first waypoint.

Adding a model is one function, one entry in :data:`EMITTER_MODELS` and its name in
:data:`~tdoa_env.core.config.EMITTER_MOTIONS`, the names ``ScenarioConfig`` accepts as
``emitter_motion`` (this module refuses to import when the two differ).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .config import EMITTER_MOTIONS, ScenarioConfig
from .motion import emitter_random_step, waypoint_position

__all__ = ["EmitterModel", "EMITTER_MODELS", "emitter_start", "emitter_step"]

FloatArray = NDArray[np.float64]
StepFn = Callable[["ScenarioConfig", NDArray[np.int64], FloatArray, FloatArray, FloatArray],
                  tuple[FloatArray, FloatArray]]
HeadingFn = Callable[["ScenarioConfig", FloatArray], FloatArray]


@dataclass(frozen=True)
class EmitterModel:
    """An emitter motion model: ``step`` as in the module doc; ``initial_heading(cfg, drawn)``
    maps the uniform heading drawn at reset (B,) to the start heading (default: the draw)."""

    step: StepFn
    initial_heading: HeadingFn | None = None
    doc: str = ""


def _waypoints(cfg: ScenarioConfig, step: NDArray[np.int64], pos: FloatArray, heading: FloatArray,
               turn: FloatArray) -> tuple[FloatArray, FloatArray]:
    return waypoint_position(cfg.emitter_waypoints, cfg.emitter_speed, step * cfg.dt), heading


def _static(cfg: ScenarioConfig, step: NDArray[np.int64], pos: FloatArray, heading: FloatArray,
            turn: FloatArray) -> tuple[FloatArray, FloatArray]:
    return np.broadcast_to(np.asarray(cfg.emitter_waypoints[0]), pos.shape).copy(), heading


def _random(cfg: ScenarioConfig, step: NDArray[np.int64], pos: FloatArray, heading: FloatArray,
            turn: FloatArray) -> tuple[FloatArray, FloatArray]:
    return emitter_random_step(pos, heading, turn, cfg.emitter_speed, cfg.dt, cfg.emitter_turn_std)


def _along_first_leg(cfg: ScenarioConfig, drawn: FloatArray) -> FloatArray:
    """Towards the second waypoint when there is one, else the drawn heading."""
    wps = cfg.emitter_waypoints
    if len(wps) < 2:
        return drawn
    d = np.asarray(wps[1]) - np.asarray(wps[0])
    return np.full(drawn.shape, np.arctan2(d[1], d[0]))


EMITTER_MODELS: dict[str, EmitterModel] = {
    "waypoints": EmitterModel(_waypoints, doc="along the waypoint polyline at emitter_speed, stopping at the end"),
    "static": EmitterModel(_static, doc="stays at the first waypoint"),
    "random": EmitterModel(_random, _along_first_leg,
                           doc="constant speed, heading a random walk (emitter_turn_std per step), "
                               "starting towards the second waypoint"),
}
if tuple(EMITTER_MODELS) != EMITTER_MOTIONS:  # pragma: no cover - a model added to one list only
    raise ImportError(f"EMITTER_MODELS {tuple(EMITTER_MODELS)} and config.EMITTER_MOTIONS {EMITTER_MOTIONS} differ")


def emitter_start(cfg: ScenarioConfig, drawn_heading: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(B, 3) start positions (the first waypoint) and (B,) start headings, rad, from the
    headings (B,) drawn at reset."""
    model = EMITTER_MODELS[cfg.emitter_motion]
    drawn = np.asarray(drawn_heading, dtype=np.float64)
    pos = np.broadcast_to(np.asarray(cfg.emitter_waypoints[0], dtype=np.float64), drawn.shape + (3,)).copy()
    heading = drawn.copy() if model.initial_heading is None else model.initial_heading(cfg, drawn)
    return pos, heading


def emitter_step(cfg: ScenarioConfig, step: NDArray[np.int64], position: FloatArray, heading: FloatArray,
                 turn: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The emitter after entering step ``step`` (B,): new (B, 3) position and (B,) heading."""
    return EMITTER_MODELS[cfg.emitter_motion].step(cfg, step, position, heading, turn)
