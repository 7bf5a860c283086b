"""Numpy-only core of tdoa-swarm: geometry, estimation, tracking, motion and the batched simulation.

Nothing here imports gymnasium; every function is batched over leading axes, takes SI units, and
draws randomness only from a ``np.random.Generator`` passed in.
"""

from ._util import real_array, std_array
from .accuracy import (
    SPEED_OF_LIGHT,
    cep,
    check_covariance,
    chi2_quantile,
    empirical_cep,
    error_ellipse,
    m_to_ns,
    ns_to_m,
)
from .allocation import ALLOCATION_OBJECTIVES, CHANNEL_MODES, Allocation, allocate_sets, greedy_allocation
from .clocks import (
    CLOCK_KINDS,
    ClockModel,
    advance_clock,
    beacon_correction,
    clock_crlb,
    clock_gdop,
    draw_clock_offsets,
    offset_std,
)
from .config import (
    LOCATORS,
    MAX_EMITTERS,
    SCENARIO_PRESETS,
    TEAM_OBJECTIVES,
    EmitterSpec,
    ReceiverClass,
    ScenarioConfig,
    TrackerConfig,
)
from .distribution import (
    HELDOUT_SCENARIOS,
    SCENARIO_DISTRIBUTIONS,
    FieldDraw,
    ScenarioDistribution,
    load_scenario_spec,
    scenario_from_dict,
)
from .emitter import EMITTER_MODELS, EmitterModel, emitter_start, emitter_step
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
    unchecked_best_subsets,
    unchecked_crlb,
    unchecked_gdop,
)
from .locate import locate, unchecked_locate
from .measurement import simulate_tdoa, tdoa_from_noise
from .motion import (
    action_towards,
    check_action,
    constraint_violations,
    emitter_random_step,
    pairwise_distances,
    sample_start,
    uav_step,
    uav_velocity,
    waypoint_position,
    wrap_angle,
)
from .multi import (
    MULTI_SELECTION,
    MultiOutput,
    MultiState,
    draw_multi_reset,
    draw_multi_step,
    multi_reset,
    multi_step,
    multi_views,
    stack_multi_draws,
)
from .names import closest, unknown_name
from .nlos import draw_nlos_bias, locate_robust
from .receivers import (
    advance_clocks,
    beacon_on,
    clock_known_std,
    clocks_on,
    nlos_bias,
    nlos_link_probability,
    nlos_on,
    since_sync,
    uav_timing_std,
)
from .redundancy import failure_probability, set_value, tolerated_outliers
from .sim import (
    SELECTIONS,
    Preview,
    StepOutput,
    SwarmState,
    SwarmView,
    augment_sets,
    bid_set,
    bid_support,
    check_bid_credit,
    compiled_covers,
    draw_acquisition,
    draw_reset,
    draw_step,
    draw_steps,
    flipped_bid_gdop,
    held_course_gdop,
    measuring_sets,
    member_mask,
    plan_state,
    pool_size,
    preview_step,
    reset_state,
    rollout_gdop,
    scenario_best_subsets,
    scenario_crlb,
    scenario_gdop,
    scenario_set_values,
    sigma_pos_for,
    sigma_toa_for,
    stack_draws,
    step_state,
    subset_table,
    view_of,
)
from .tracker import cv_process_noise, kf_init, kf_predict, kf_update

__all__ = ["FieldDraw", "ScenarioDistribution", "load_scenario_spec", "scenario_from_dict", "SCENARIO_DISTRIBUTIONS",
           "HELDOUT_SCENARIOS",
           "ALLOCATION_OBJECTIVES", "CHANNEL_MODES", "Allocation", "allocate_sets", "greedy_allocation",
    "draw_nlos_bias", "locate_robust", "CLOCK_KINDS", "ClockModel", "clock_crlb", "clock_gdop",
    "draw_clock_offsets", "advance_clock", "offset_std", "beacon_correction", "LOCATORS", "ReceiverClass",
    "advance_clocks", "beacon_on", "clock_known_std", "clocks_on", "nlos_bias", "since_sync", "uav_timing_std",
    "nlos_link_probability", "nlos_on", "failure_probability", "set_value", "tolerated_outliers", "augment_sets",
    "measuring_sets", "member_mask", "bid_support", "scenario_set_values",
    "held_course_gdop", "flipped_bid_gdop", "check_bid_credit", "draw_acquisition",
    "EmitterSpec", "MAX_EMITTERS", "TEAM_OBJECTIVES", "MULTI_SELECTION", "MultiOutput", "MultiState",
    "draw_multi_reset", "draw_multi_step", "multi_reset", "multi_step", "multi_views", "stack_multi_draws",

    "SCENARIO_PRESETS", "ScenarioConfig", "TrackerConfig", "SubsetTable", "best_subsets", "combinations_index", "crlb",
    "fisher_information", "gdop", "gdop_components", "range_differences", "toa_sigma",
    "unchecked_best_subsets", "unchecked_crlb", "unchecked_gdop", "locate", "unchecked_locate",
    "simulate_tdoa", "tdoa_from_noise", "EMITTER_MODELS", "EmitterModel", "emitter_start", "emitter_step",
    "action_towards", "wrap_angle", "check_action", "constraint_violations", "emitter_random_step",
    "pairwise_distances", "sample_start", "uav_step", "uav_velocity", "waypoint_position", "SELECTIONS",
    "StepOutput", "SwarmState", "SwarmView", "view_of", "bid_set", "draw_reset", "draw_step", "pool_size",
    "scenario_gdop", "scenario_crlb", "scenario_best_subsets",
    "reset_state", "sigma_toa_for", "sigma_pos_for", "stack_draws", "draw_steps", "step_state", "compiled_covers",
    "rollout_gdop", "subset_table",
    "Preview", "preview_step", "plan_state",
    "cv_process_noise", "kf_init", "kf_predict", "kf_update",
    "SPEED_OF_LIGHT", "cep", "check_covariance", "chi2_quantile", "empirical_cep", "error_ellipse", "m_to_ns",
    "ns_to_m",
    "closest", "unknown_name", "real_array", "std_array",
]
