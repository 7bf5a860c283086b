"""Numpy-only core of tdoa-swarm: geometry, estimation, tracking, motion and the batched simulation.

Nothing here imports gymnasium; every function is batched over leading axes, takes SI units, and
draws randomness only from a ``np.random.Generator`` passed in.
"""

from .config import ScenarioConfig, TrackerConfig
from .geometry import (
    SubsetTable,
    best_subsets,
    combinations_index,
    crlb,
    fisher_information,
    gdop,
    gdop_components,
    range_differences,
    toa_sigma,
)
from .locate import locate
from .measurement import simulate_tdoa, tdoa_from_noise
from .motion import (
    check_action,
    constraint_violations,
    emitter_random_step,
    pairwise_distances,
    sample_start,
    uav_step,
    uav_velocity,
    waypoint_position,
)
from .sim import (
    SELECTIONS,
    StepOutput,
    SwarmState,
    SwarmView,
    draw_reset,
    draw_step,
    predicted_emitter,
    reset_state,
    shared_reward,
    sigma_toa_for,
    stack_draws,
    step_state,
    subset_table,
    view_of,
)
from .tracker import cv_process_noise, cv_transition, kf_init, kf_predict, kf_update

__all__ = [
    "ScenarioConfig", "TrackerConfig", "SubsetTable", "best_subsets", "combinations_index", "crlb",
    "fisher_information", "gdop", "gdop_components", "range_differences", "toa_sigma", "locate",
    "simulate_tdoa", "tdoa_from_noise", "check_action", "constraint_violations", "emitter_random_step",
    "pairwise_distances", "sample_start", "uav_step", "uav_velocity", "waypoint_position", "SELECTIONS",
    "StepOutput", "SwarmState", "SwarmView", "view_of", "draw_reset", "draw_step", "predicted_emitter",
    "reset_state", "shared_reward", "sigma_toa_for", "stack_draws", "step_state", "subset_table",
    "cv_process_noise", "cv_transition", "kf_init", "kf_predict", "kf_update",
]
