"""A safety shield: any policy's motion commands, changed as little as needed to keep the
swarm's constraints as hard constraints (communication, separation, no-fly zones).

The benchmark (v1) scores accuracy and reports the constraints as costs beside it; a reference
row that it normalises against must not buy accuracy by breaking them. :class:`Shielded` wraps
a policy (a planner, a heuristic, a trained model): every step it

1. **keeps the network** (:func:`relay_actions`): where a UAV would end the step farther than
   ``relay_margin * comm_range`` from every other one, the nearest *free* UAV (one outside the
   localisation set) flies towards it at full speed, holding its altitude, as a relay; a free UAV
   that is itself alone flies towards its nearest neighbour;
2. **filters every UAV's command** (:func:`shield_actions`): a UAV whose next position would
   come within ``min_separation`` plus one step of travel of another UAV's next position, within
   one step of travel of a no-fly cylinder, or beyond ``hard_margin * comm_range`` of every
   other UAV takes, of a grid of commands (speed change, heading change, climb change in
   {-1, 0, 1} x {-1, -1/2, 0, 1/2, 1} x {-1, 0, 1}, and its own), the one that violates least
   and, among those, is nearest to its own command.

The margins of one step of travel (``v_max * dt``) leave the next step room to turn: the shield
looks one step ahead, and a UAV turns at most ``dtheta_max`` per step. It is a projection onto
a safe set, as safety shields in safe RL are (Alshiekh et al., AAAI 2018), not a guarantee: a
scenario whose start already violates a constraint, or whose geometry leaves no safe command,
still shows cost (the benchmark reports it).
"""

from __future__ import annotations

import itertools

import numpy as np

from tdoa_env.core import (
    ScenarioConfig,
    SubsetTable,
    SwarmView,
    action_towards,
    bid_set,
    bid_support,
    member_mask,
    pairwise_distances,
    uav_step,
)

from .policy import Policy

__all__ = ["Shielded", "relay_actions", "shield_actions", "members_of", "next_positions"]

_GRID = np.array(list(itertools.product((-1.0, 0.0, 1.0), (-1.0, -0.5, 0.0, 0.5, 1.0), (-1.0, 0.0, 1.0))))
"""(45, 3) the alternative commands a filtered UAV chooses from (its own is added)."""


def next_positions(cfg: ScenarioConfig, view: SwarmView, act: np.ndarray, b: int = 0) -> np.ndarray:
    """(M, 3) every UAV's position in episode ``b`` after the step under actions ``act`` (M, 3)."""
    nxt, *_ = uav_step(cfg, view.uav_pos[b], view.uav_speed[b], view.uav_heading[b], view.uav_climb[b], act)
    return nxt


def relay_actions(cfg: ScenarioConfig, view: SwarmView, act: np.ndarray, free: np.ndarray, b: int = 0,
                  margin: float = 0.8) -> np.ndarray:
    """Episode ``b``'s actions (M, 3) with relays: for every UAV that would end the step farther
    than ``margin * comm_range`` from every other one (all moved by ``act``), a free UAV (``free``
    (M,) bool; not one already relaying) turns towards it at full speed and holds its altitude:
    the lonely UAV itself if it is free (towards its nearest neighbour), else the free UAV
    nearest to it. Lonely UAVs are served in index order while free UAVs are left to relay
    (the rule substitute's guard has always followed). Returns a new array."""
    nxt = next_positions(cfg, view, act, b)
    d = pairwise_distances(nxt)
    np.fill_diagonal(d, np.inf)
    act = np.array(act, dtype=np.float64)
    relaying: set[int] = set()
    for lonely in np.flatnonzero(d.min(1) > margin * cfg.comm_range):
        u = int(lonely)
        pool = [int(o) for o in np.flatnonzero(free) if o != u and int(o) not in relaying]
        if not pool:
            break
        o: int = u if free[u] and u not in relaying else pool[int(np.argmin(d[u, pool]))]
        target = nxt[int(d[u].argmin())] if o == u else nxt[u]
        relaying.add(o)
        delta = target[:2] - view.uav_pos[b, o, :2]
        act[o] = action_towards(cfg, view.uav_speed[b, o], view.uav_heading[b, o], view.uav_climb[b, o], cfg.v_max,
                                np.arctan2(delta[1], delta[0]), 0.0)
    return act


def _shortfall(cfg: ScenarioConfig, p: np.ndarray, others: np.ndarray, step: float, hard_margin: float) -> np.ndarray:
    """(C,) how far each candidate position ``p`` (C, 3) is from safe, in metres summed over the
    constraints (0: safe), with the other UAVs at ``others`` (M - 1, 3)."""
    bad = np.zeros(len(p))
    if len(others):
        d = np.sqrt(((p[:, None, :] - others[None]) ** 2).sum(-1))  # (C, M - 1)
        if cfg.min_separation > 0:
            bad += np.maximum(cfg.min_separation + step - d, 0.0).sum(-1)
        bad += np.maximum(d.min(-1) - hard_margin * cfg.comm_range, 0.0)
    for zx, zy, zr in cfg.no_fly_zones:
        bad += np.maximum(zr + step - np.hypot(p[:, 0] - zx, p[:, 1] - zy), 0.0)
    return bad


def shield_actions(cfg: ScenarioConfig, view: SwarmView, act: np.ndarray, b: int = 0, hard_margin: float = 0.95,
                   passes: int = 2) -> np.ndarray:
    """Episode ``b``'s actions (M, 3), each UAV's replaced where its next position would not be
    safe (see the module doc) by the grid command that is least unsafe and, at equal safety,
    nearest to its own; UAVs are visited in index order, each against the others' latest next
    positions, ``passes`` times. Returns a new array."""
    act = np.clip(np.array(act, dtype=np.float64), -1.0, 1.0)
    m = act.shape[0]
    step = cfg.v_max * cfg.dt
    nxt = next_positions(cfg, view, act, b)
    for _ in range(passes):
        changed = False
        for u in range(m):
            others = np.delete(nxt, u, axis=0)
            if _shortfall(cfg, nxt[u:u + 1], others, step, hard_margin)[0] <= 0:
                continue
            cand = np.vstack([act[u:u + 1], _GRID])
            n = len(cand)
            p, *_ = uav_step(cfg, np.broadcast_to(view.uav_pos[b, u], (n, 3)), np.full(n, view.uav_speed[b, u]),
                             np.full(n, view.uav_heading[b, u]), np.full(n, view.uav_climb[b, u]), cand)
            bad = _shortfall(cfg, p, others, step, hard_margin)
            dev = ((cand - act[u]) ** 2).sum(-1)
            best = int(np.lexsort((dev, np.round(bad, 3)))[0])
            if best != 0:
                act[u], nxt[u] = cand[best], p[best]
                changed = True
        if not changed:
            break
    return act


def members_of(policy_selection: str, action: np.ndarray, view: SwarmView, k: int, n_support: int = 0) -> np.ndarray:
    """(B, M) bool: the UAVs that each episode's step will measure with as far as the policy
    decides it (with ``selection="action"`` its k highest bids and the support its bids choose,
    at most ``n_support``; else the current set and its support)."""
    m = view.uav_speed.shape[-1]
    if policy_selection == "action":  # the env clips the bids to [-1, 1] before choosing
        bids = np.clip(action[..., 3], -1.0, 1.0)
        return member_mask(bid_set(bids, k), bid_support(bids, k, n_support), m)
    return member_mask(view.selected, view.support, m)


class Shielded:
    """``policy`` with its motion commands through the shield (relays, then the filter; see the
    module doc); its set choice (``selection``, bids) untouched. ``name``: the label in results
    (default the policy's name + ``"-safe"``)."""

    def __init__(self, policy: Policy, name: str | None = None, relay_margin: float = 0.8,
                 hard_margin: float = 0.95) -> None:
        if not isinstance(policy, Policy):
            raise ValueError(f"policy must be a Policy (name, selection, reset, act), got {policy!r}")
        for label, v in (("relay_margin", relay_margin), ("hard_margin", hard_margin)):
            if not (isinstance(v, (int, float)) and 0 < v <= 1):
                raise ValueError(f"{label} must be in (0, 1], got {v!r}")
        self.policy = policy
        self.selection = policy.selection
        self.name = name or f"{policy.name}-safe"
        self.relay_margin, self.hard_margin = float(relay_margin), float(hard_margin)

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.policy.reset(cfg, table, rng)

    def act(self, view: SwarmView) -> np.ndarray:
        a = np.array(self.policy.act(view), dtype=np.float64)
        a[..., :3] = np.clip(a[..., :3], -1.0, 1.0)
        free = ~members_of(self.selection, a, view, self.cfg.n_select, self.cfg.n_support)
        for b in range(a.shape[0]):
            motion = relay_actions(self.cfg, view, a[b, :, :3], free[b], b, self.relay_margin)
            a[b, :, :3] = shield_actions(self.cfg, view, motion, b, self.hard_margin)
        return a
