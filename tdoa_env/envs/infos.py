"""The info entries of every front-end: flat, numeric, batched (:data:`INFO_KEYS`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core import MultiOutput, MultiState, ScenarioConfig, StepOutput, SwarmState, member_mask
from .rewards import costs

__all__ = ["INFO_KEYS", "VIOLATION_INFO_KEYS", "SWARM_INFO_KEYS", "infos", "info_row", "agent_infos", "emitter_infos"]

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


def infos(cfg: ScenarioConfig, state: SwarmState, out: StepOutput, agent_costs: np.ndarray | None = None,
          copy: bool = True) -> dict[str, np.ndarray]:
    """Every entry of :data:`INFO_KEYS`, batched: arrays with leading axis B (fresh copies;
    with ``copy=False`` some are the state's and the output's own arrays, for a caller that
    copies what it keeps, such as :func:`info_row`); ``cost`` is the team's (the PettingZoo
    envs put each agent's own, :func:`costs`, in its info). ``agent_costs``: the step's
    :func:`costs` (B, M) where the caller has them already (the
    :class:`~tdoa_env.envs.rewards.Rewards` of the step), else computed here."""
    v = out.violations
    mask = member_mask(out.selected, out.support, state.uav_speed.shape[-1], np.int8)
    own = np.array if copy else np.asarray
    return {
        "gdop": own(out.gdop),
        "gdop_estimate": own(out.gdop_estimate),
        "selected": own(out.selected),
        "selected_mask": mask,
        "support": own(out.support),
        "set_size": out.set_size,  # computed: a fresh array
        "fix": own(state.fix),
        "fix_error_m": own(out.fix_error),
        "track_error_m": own(out.track_error),
        "track": own(state.track_mean),
        "fix_accepted": own(out.fix_accepted),
        "violations_separation": v["separation"].sum(-1),
        "violations_comm": v["comm"].sum(-1),
        "violations_no_fly": v["no_fly"].sum(-1),
        "cost": (costs(cfg, out) if agent_costs is None else agent_costs).sum(-1).astype(float),
        "step": own(state.step),
        "emitter_true": own(state.emitter_pos),
    }


VIOLATION_INFO_KEYS = ("violations_comm", "violations_separation", "violations_no_fly")
"""The per-constraint counts among the info entries (the UAVs violating each after the step)."""
SWARM_INFO_KEYS = VIOLATION_INFO_KEYS + ("cost", "step")
"""The info entries that are the swarm's, not an emitter's: with several emitters they keep
their one-emitter shape (:func:`emitter_infos`)."""


def _pad_value(a: np.ndarray) -> object:
    """What an empty emitter slot holds: NaN (floats), False (bools), 0 (int8 masks), -1 (indices)."""
    if a.dtype.kind == "f":
        return np.nan
    if a.dtype.kind == "b":
        return False
    return 0 if a.dtype == np.int8 else -1


def emitter_infos(cfg: ScenarioConfig, state: MultiState, out: MultiOutput) -> dict[str, np.ndarray]:
    """The info entries of B episodes of K emitters, fixed shapes: those of
    :data:`SWARM_INFO_KEYS` as :func:`infos` gives them; every other entry of :data:`INFO_KEYS`
    per emitter slot, (B, S, ...) with S = ``cfg.emitter_slots`` (an empty slot holds NaN, -1,
    0 or False: :func:`_pad_value`); ``emitter_valid`` (B, S) bool, which slots hold an
    emitter; ``team_accuracy`` (B,), the step's team accuracy term
    (:func:`~tdoa_env.envs.rewards.emitter_rewards` with ``reward="accuracy"``)."""
    from .rewards import emitter_rewards

    per = [infos(c, s, o) for c, s, o in zip(cfg.emitter_configs, state.emitters, out.emitters, strict=True)]
    slots, k_e = cfg.emitter_slots, cfg.n_emitters
    res = {key: per[0][key] for key in SWARM_INFO_KEYS}
    for key in per[0]:
        if key in SWARM_INFO_KEYS:
            continue
        stacked = np.stack([p[key] for p in per], axis=1)
        if slots > k_e:
            pad = np.full((stacked.shape[0], slots - k_e) + stacked.shape[2:], _pad_value(stacked), dtype=stacked.dtype)
            stacked = np.concatenate([stacked, pad], axis=1)
        res[key] = stacked
    valid = np.zeros((state.batch_size, slots), dtype=bool)
    valid[:, :k_e] = True
    res["emitter_valid"] = valid
    res["team_accuracy"] = emitter_rewards(cfg, out, "accuracy").team.astype(float)
    return res


def agent_infos(info: dict[str, Any], agents: list[str], own_costs: np.ndarray) -> dict[str, dict[str, Any]]:
    """The PettingZoo envs' per-agent infos: every agent's is ``info`` (:func:`info_row`) with its
    own ``cost`` (``own_costs`` (len(agents),), in agent order). The agents share ``info``'s
    arrays, which are made read-only: a write raises instead of changing every agent's info."""
    for value in info.values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return {a: dict(info, cost=float(own_costs[i])) for i, a in enumerate(agents)}


def info_row(batched: dict[str, np.ndarray], b: int) -> dict[str, Any]:
    """Episode b of :func:`infos` (of ``copy=False`` too): scalars as Python numbers, the rest as
    arrays of their own."""
    row: dict[str, Any] = {}
    for key, value in batched.items():
        row[key] = value.item(b) if value.ndim == 1 else value[b].copy()  # every entry is an array
    return row
