"""The info entries of every front-end: flat, numeric, batched (:data:`INFO_KEYS`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core import ScenarioConfig, StepOutput, SwarmState, member_mask
from .rewards import costs

__all__ = ["INFO_KEYS", "infos", "info_row"]

INFO_KEYS: dict[str, str] = {
    "gdop": "(,) m: sqrt(trace CRLB) of the set at the true emitter, the predicted RMS fix error "
            "(+inf for a degenerate set; the altitude-constrained CRLB with the scenario's altitude_constraint)",
    "gdop_estimate": "(,) m: the same at the tracker's prediction, what the swarm can compute (+inf: degenerate)",
    "selected": "(k,) int: the localisation set, reference first",
    "selected_mask": "(M,) int8: 1 for the UAVs that measured: the set and its support",
    "support": "(E,) int: the support receivers that measured beside the set, ascending, -1 for unused slots "
               "(E = n_select_max - n_select; (0,) with sets of n_select)",
    "set_size": "(,) int: the receivers that measured (n_select plus the support used)",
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


def infos(cfg: ScenarioConfig, state: SwarmState, out: StepOutput) -> dict[str, np.ndarray]:
    """Every entry of :data:`INFO_KEYS`, batched: arrays with leading axis B (fresh copies);
    ``cost`` is the team's (the PettingZoo envs put each agent's own, :func:`costs`, in its info)."""
    v = out.violations
    mask = member_mask(out.selected, out.support, state.uav_speed.shape[-1]).astype(np.int8)
    return {
        "gdop": np.array(out.gdop),
        "gdop_estimate": np.array(out.gdop_estimate),
        "selected": np.array(out.selected),
        "selected_mask": mask,
        "support": np.array(out.support),
        "set_size": np.array(out.set_size),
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
