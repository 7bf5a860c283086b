"""The paper's reference planner (Sections III-IV, Fig 4) and the planners it is compared with.

One module though over 450 lines: the planners share the decision encoding, the rollout of a
candidate and the objective; each class is the paper's planner with one stage changed.

Decision variables. For a localisation set of ``n_select`` UAVs the planner chooses one action
per member (speed, heading and climb changes in [-1, 1], the env's action parametrisation, so
every particle is feasible), held over a horizon of H steps. The objective is the paper's eq 32,

    F = sum_{k=1..H} gamma^k GDOP(t + k) / sigma_eff,

GDOP evaluated at the tracker's CV prediction of the emitter (never the truth), plus a penalty
of 100 per pair of UAVs closer than ``min_separation`` at any step. Non-members keep their
motion (zero action), as in the paper.

Flow (Fig 4). Every ``t0`` steps a global search ranks all C(M, k) sets; the paper optimises
every one with the improved PSO, which is infeasible (~3e11 evaluations), so the ranking uses
three probe actions per set (hold; climb to spread the members' altitudes while turning to the
estimate; the greedy GDOP-gradient step) and the ``k_candidates`` best sets are optimised.
Beyond ``global_pool`` sets (large swarms) the probes run on the ``global_pool`` best sets by
GDOP at the one-step prediction.
Between global searches the similarity screening of eq 36 picks the sets to optimise: for every set, the summed distance
between its members' current positions and each kept solution's planned positions (members
matched by the best of the n_select! permutations); the ``k_candidates`` most similar sets are
optimised, warm-started from the solution they resemble (results inherited step to step). The
best is executed and the kept solutions are updated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tdoa_env.core import (
    ScenarioConfig,
    SubsetTable,
    SwarmView,
    action_towards,
    augment_sets,
    bid_set,
    rollout_gdop,
    scenario_best_subsets,
    scenario_gdop,
    subset_table,
    uav_step,
)

from .policy import spread_altitudes
from .pso import OptimizeResult, minimize_ipso, minimize_pso, minimize_pso_batch
from .shield import next_positions, relay_actions

__all__ = ["PlannerConfig", "ScreeningPlanner", "GreedyGradientPlanner", "SubstitutePlanner", "substitute_actions",
           "PRESETS", "reachable_lower_bound"]

_SEPARATION_PENALTY = 100.0


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of :class:`ScreeningPlanner` (``PRESETS`` holds the named ones).

    Attributes:
        horizon: H, steps of the objective (eq 32). gamma: discount. t0: steps between global
        searches (paper: 10). k_candidates: K, sets optimised per decision (paper: 6).
        optimizer: "ipso" (improved PSO, warm-started) or "pso" (classic, cold).
        z_per_candidate: Z, particles around each warm-start candidate (N = Z x candidates).
        particles: N for classic PSO. max_iter: P. q, tol: eq 41 stop on the objective (unitless
        GDOP). schedule_iter: fade length of eq 40's time weights (None: P).
        reselect: whether the set may change between decisions (False: the env's fixed set, the
        best at reset, is kept all mission, its trajectory still optimised).
        altitude_only: optimise only the climb commands (speed and heading changes held at 0):
        separates the gain of altitude changes from that of horizontal motion.
        move_non_members: *ours* (``screening+``): the UAVs outside the chosen set fly as ready
        substitutes (:func:`substitute_actions`, with its guards) instead of holding,
        their actions computed after IPSO has optimised the members' (whose separation penalty
        still assumes the others hold).
        global_pool: the global search's probes run on every set when there are at most this
        many (C(20, 4) = 4,845: the paper scenario), else on this many best sets by GDOP at the
        one-step prediction (an exact ranking, in bounded memory at any M).
    """

    horizon: int = 3
    gamma: float = 0.9
    t0: int = 10
    k_candidates: int = 6
    optimizer: str = "ipso"
    z_per_candidate: int = 6
    particles: int = 24
    max_iter: int = 40
    q: int = 8
    tol: float = 1e-3
    schedule_iter: int | None = 32
    reselect: bool = True
    altitude_only: bool = False
    global_pool: int = 5000
    move_non_members: bool = False

    def __post_init__(self) -> None:
        if self.optimizer not in ("ipso", "pso"):
            raise ValueError(f"optimizer must be 'ipso' or 'pso', got {self.optimizer!r}")
        for name in ("horizon", "t0", "k_candidates", "z_per_candidate", "particles", "max_iter", "q", "global_pool"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")


PRESETS: dict[str, PlannerConfig] = {
    "default": PlannerConfig(),
    # The paper's budget: K = 6 sets, 6000 particles (Z = 1000), P = 10000, q = 200, eq 40's
    # weights over P. Hours per decision here: offered for measurement, not for the demo.
    "paper": PlannerConfig(z_per_candidate=1000, particles=6000, max_iter=10_000, q=200, tol=1e-9,
                           schedule_iter=None),
}


@dataclass
class _Solution:
    """A kept solution of the candidate set S: members, their held action, planned positions."""

    members: np.ndarray  # (k,) UAV indices
    action: np.ndarray  # (k, 3)
    planned: np.ndarray  # (k, 3) positions after one step
    value: float
    result: OptimizeResult | None = field(default=None, repr=False)


def _rollout_objective(
    cfg: ScenarioConfig,
    pos: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    climb: np.ndarray,
    actions: np.ndarray,
    emitter_path: np.ndarray,
    gamma: float,
    others: np.ndarray | None = None,
    members: np.ndarray | None = None,
    step: int = 0,
) -> np.ndarray:
    """eq 32 for a batch of (set, action) pairs.

    Args:
        pos (N, k, 3), speed/heading/climb (N, k): the members' states; actions (N, k, 3) held
        over the horizon; emitter_path (H, 3) predicted emitter; others (H, M', 3) non-member
        positions over the horizon for the separation penalty (or None); members (N, k) the
        sets' UAV indices and step the decision's step (the bound of receivers that differ,
        :func:`~tdoa_env.core.sim.sigma_toa_for`: the path's steps are ``step + 1 ..``).

    Returns:
        (N,) objective, unitless (GDOP / sigma_eff).
    """
    total = np.zeros(pos.shape[0])
    pair_i, pair_j = np.triu_indices(pos.shape[1], 1)  # the members' pairs, for the separation penalty
    # the motion and the GDOP over the horizon in one call (compiled where it covers the scenario:
    # the same bits as the numpy loop), then the terms summed in the loop's order
    path_p, path_g = rollout_gdop(cfg, pos, speed, heading, climb, actions, emitter_path, members, step)
    for ahead in range(len(emitter_path)):
        p = path_p[ahead]
        g = path_g[ahead] / cfg.sigma_eff
        total += gamma ** (ahead + 1) * np.where(np.isfinite(g), g, 1e6)
        if cfg.min_separation > 0:
            d = np.sqrt(((p[:, :, None, :] - p[:, None, :, :]) ** 2).sum(-1))
            close = (d[:, pair_i, pair_j] < cfg.min_separation).sum(-1)
            if others is not None and others.shape[1]:
                do = np.sqrt(((p[:, :, None, :] - others[ahead][None, None]) ** 2).sum(-1))
                close = close + (do < cfg.min_separation).sum((-1, -2))
            total += _SEPARATION_PENALTY * close
    return total


def _predicted_path(view: SwarmView, cfg: ScenarioConfig, horizon: int, b: int = 0) -> np.ndarray:
    """(H, 3) the tracker's constant-velocity prediction 1..H steps ahead."""
    m = view.track_mean[b]
    k = np.arange(1, horizon + 1)[:, None] * cfg.dt
    return m[None, :3] + k * m[None, 3:]


def _hold_path(view: SwarmView, cfg: ScenarioConfig, horizon: int, members: np.ndarray, b: int = 0) -> np.ndarray:
    """(H, M - k, 3) positions of the non-members over the horizon under zero action."""
    others = np.setdiff1d(np.arange(view.uav_pos.shape[1]), members)
    p, s, h, c = (view.uav_pos[b, others], view.uav_speed[b, others], view.uav_heading[b, others],
                  view.uav_climb[b, others])
    out = []
    zero = np.zeros((len(others), 3))
    for _ in range(horizon):
        p, s, h, c = uav_step(cfg, p, s, h, c, zero)
        out.append(p)
    return np.array(out)


def _spread_probe(cfg: ScenarioConfig, view: SwarmView, members: np.ndarray, b: int = 0) -> np.ndarray:
    """(S, k, 3) actions: members climb/descend to altitudes spread over [z_min, z_max] (ranked
    by present altitude) and turn to the emitter estimate at full speed."""
    alt = view.uav_pos[b, members, 2]  # (S, k)
    target = spread_altitudes(cfg, alt)
    d = view.track_mean[b, None, None, :2] - view.uav_pos[b, members, :2]
    heading = np.arctan2(d[..., 1], d[..., 0])
    return action_towards(cfg, view.uav_speed[b, members], view.uav_heading[b, members], view.uav_climb[b, members],
                          cfg.v_max, heading, (target - alt) / cfg.dt)


def _gradient_probe(cfg: ScenarioConfig, view: SwarmView, members: np.ndarray, b: int = 0) -> np.ndarray:
    """(S, k, 3) actions: each member moves along minus the gradient of the set's GDOP at the
    one-step emitter prediction with respect to its own position (full speed horizontally, full
    climb rate vertically) - the greedy-gradient step, as a starting point for the search."""
    target = view.track_mean[b, :3] + cfg.dt * view.track_mean[b, 3:]
    pos = view.uav_pos[b, members]  # (S, k, 3)
    grads = _gdop_gradient(cfg, pos, target, members=members, step=int(view.step[b]) + 1)
    return _steer_along(cfg, view, members, grads, b)


def _gdop_gradient(cfg: ScenarioConfig, pos: np.ndarray, target: np.ndarray, h: float = 50.0,
                   member: np.ndarray | None = None, members: np.ndarray | None = None,
                   step: int | None = None) -> np.ndarray:
    """Central-difference gradient (..., k, 3) of GDOP (m) of sets ``pos`` (..., k, 3) at ``target``
    with respect to each member's position; with ``member`` (S,) (for sets (S, k, 3)) only the
    gradient (S, 3) with respect to member ``member[s]`` of set s (a quarter of the evaluations for k = 4).
    ``members`` (..., k) the sets' UAV indices and ``step`` the measuring step, as
    :func:`~tdoa_env.core.sim.scenario_gdop` takes them."""
    k = pos.shape[-2]
    rows = None if member is None else np.arange(len(member))
    grads = np.zeros(pos.shape if member is None else pos.shape[:-2] + (3,))
    for i in range(k) if member is None else [member]:
        for a in range(3):
            plus, minus = pos.copy(), pos.copy()
            if rows is None:
                plus[..., i, a] += h
                minus[..., i, a] -= h
            else:
                plus[rows, i, a] += h
                minus[rows, i, a] -= h
            gp = scenario_gdop(cfg, plus, target, members, step)
            gm = scenario_gdop(cfg, minus, target, members, step)
            with np.errstate(invalid="ignore"):
                g = np.where(np.isfinite(gp) & np.isfinite(gm), (gp - gm) / (2 * h), 0.0)
            if rows is None:
                grads[..., i, a] = g
            else:
                grads[:, a] = g
    return grads


def _steer_along(cfg: ScenarioConfig, view: SwarmView, members: np.ndarray, grads: np.ndarray,
                 b: int = 0) -> np.ndarray:
    """Actions (..., k, 3) moving members at full speed along -grad (horizontal) and at full climb
    rate along -grad_z; a member with a zero horizontal gradient slows to a stop."""
    gh = -grads[..., :2]
    moving = np.hypot(gh[..., 0], gh[..., 1]) > 0
    heading = np.where(moving, np.arctan2(gh[..., 1], gh[..., 0]), view.uav_heading[b, members])
    speed = np.where(moving, cfg.v_max, 0.0)
    return action_towards(cfg, view.uav_speed[b, members], view.uav_heading[b, members], view.uav_climb[b, members],
                          speed, heading, -np.sign(grads[..., 2]) * cfg.vz_max)


class ScreeningPlanner:
    """The paper's screening + improved-PSO planner as a policy.

    Args:
        preset: "default" (real time here) or "paper"; or pass ``config``.
        config: a :class:`PlannerConfig` (overrides ``preset``).
        name: label in results (default "screening", "classic-pso" or "fixed-optimised").

    With ``config.reselect`` (default) the planner chooses the set (env ``selection="action"``);
    without it the env's fixed set (the best at reset, the paper's "selected UAVs") is kept and
    only its trajectory is optimised (``selection="fixed"``). It sees only
    :class:`~tdoa_env.core.sim.SwarmView`; batches are planned episode by episode.
    """

    def __init__(self, preset: str = "default", config: PlannerConfig | None = None, name: str | None = None):
        if config is None:
            if preset not in PRESETS:
                raise ValueError(f"unknown preset {preset!r}; known: {sorted(PRESETS)}")
            config = PRESETS[preset]
        self.config = config
        self.selection = "action" if config.reselect else "fixed"
        base = ("fixed-altitude" if not config.reselect and config.altitude_only else
                "fixed-optimised" if not config.reselect else
                "classic-pso" if config.optimizer == "pso" else "screening")
        self.name = name or (base + "+" if config.move_non_members else base)

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.table = table
        self.rng = rng
        self._kept: list[list[_Solution]] = []
        self._identity = np.arange(cfg.n_select)

    # ------------------------------------------------------------------ decisions
    def act(self, view: SwarmView) -> np.ndarray:
        b_n, m = view.uav_speed.shape
        if len(self._kept) < b_n:
            self._kept += [[] for _ in range(b_n - len(self._kept))]
        width = 4 if self.config.reselect else 3
        out = np.zeros((b_n, m, width))
        if width == 4:
            out[..., 3] = -1.0
        for b in range(b_n):
            sol = self._decide(view, b)
            out[b, sol.members, :3] = sol.action
            if width == 4:
                out[b, sol.members, 3] = 1.0
            if self.config.move_non_members:
                others, sub = substitute_actions(self.cfg, view, sol.members, b, member_actions=sol.action)
                out[b, others, :3] = sub
        if width == 4 and self.cfg.n_support:
            self._bid_support(view, out)
        return out

    def _bid_support(self, view: SwarmView, out: np.ndarray) -> None:
        """With ``n_select_max``: bid 0.5 (above 0, below the set's 1) for the support that
        :func:`~tdoa_env.core.augment_sets` chooses for the planned set at the planned positions
        and the one-step prediction, so that the planner's set grows as the "best" selection's
        does (docs/errors.md, "The set size chosen per step")."""
        cfg = self.cfg
        pos = uav_step(cfg, view.uav_pos, view.uav_speed, view.uav_heading, view.uav_climb,
                       np.clip(out[..., :3], -1.0, 1.0))[0]
        predicted = view.track_mean[:, :3] + cfg.dt * view.track_mean[:, 3:]
        core = np.sort(bid_set(out[..., 3], cfg.n_select), -1)
        support, _ = augment_sets(cfg, pos, predicted, core, view.step + 1)
        rows, slots = np.nonzero(support >= 0)
        out[rows, support[rows, slots], 3] = 0.5

    def _inherited(self, kept: list[_Solution], members: np.ndarray) -> tuple | None:
        for sol in kept:
            if np.array_equal(sol.members, members):
                return (sol, self._identity)
        return None

    def _decide(self, view: SwarmView, b: int) -> _Solution:
        c = self.config
        kept = self._kept[b]
        warm: list[tuple | None]
        if not c.reselect:
            members = np.array(view.fixed_set[b])
            combos, warm = members[None], [self._inherited(kept, members)]
        elif not kept or int(view.step[b]) % c.t0 == 0:
            combos = self._global_rank(view, b)
            warm = [self._inherited(kept, mem) for mem in combos]
        else:
            combos, screened = self._screen(view, b, kept)
            warm = list(screened)
        solutions = [self._optimise(view, b, members, w) for members, w in zip(combos, warm, strict=True)]
        solutions.sort(key=lambda s: s.value)
        self._kept[b] = solutions[: c.k_candidates]
        return solutions[0]

    def _global_rank(self, view: SwarmView, b: int) -> np.ndarray:
        """The k_candidates best sets by the objective of three probe actions, over all C(M, k)
        sets when there are at most ``global_pool`` of them (M <= 20 for k = 4), else over the
        ``global_pool`` best by GDOP at the one-step prediction (exact ranking, no table)."""
        cfg, c = self.cfg, self.config
        path = _predicted_path(view, cfg, c.horizon, b)
        if len(self.table) <= c.global_pool:
            idx = self.table.indices  # (C, k)
        else:
            pos = view.uav_pos[b]
            idx, _ = scenario_best_subsets(cfg, pos, path[0], c.global_pool, self.table, int(view.step[b]) + 1)
        probes = [np.zeros(idx.shape + (3,)), _spread_probe(cfg, view, idx, b), _gradient_probe(cfg, view, idx, b)]
        pos, sp, hd, cl = (view.uav_pos[b, idx], view.uav_speed[b, idx], view.uav_heading[b, idx],
                           view.uav_climb[b, idx])
        vals = np.min([_rollout_objective(cfg, pos, sp, hd, cl, a, path, c.gamma, members=idx, step=int(view.step[b]))
                       for a in probes], axis=0)
        n = min(c.k_candidates, len(idx))
        top = np.argpartition(vals, n - 1)[:n]
        return idx[top[np.argsort(vals[top])]]

    def _screen(self, view: SwarmView, b: int, kept: list[_Solution]) -> tuple[np.ndarray, list[tuple]]:
        """eq 36: the k_candidates sets whose members sit closest to a kept solution's planned
        positions (members matched to planned positions by the best assignment), exactly, without
        visiting all C(M, k) sets. A set whose best assignment sends a UAV to a planned position
        outside that position's L = k + K - 1 nearest UAVs has at least K sets at least as close
        (swap that UAV for one of the L nearest not in the set), so only assignments within the
        nearest lists count; of those L^k (6,561 for k = 4, K = 6; 1.8e6 for k = 6) only the ones
        whose cost can reach the K-th best set's are built (:func:`_assignments`)."""
        c = self.config
        m = view.uav_pos.shape[1]
        k = self.cfg.n_select
        near = min(m, k + c.k_candidates - 1)
        n = min(c.k_candidates, math.comb(m, k))
        dist, nearest = [], []
        for sol in kept:
            d = np.sqrt(((sol.planned[:, None, :] - view.uav_pos[b][None]) ** 2).sum(-1))  # (k planned, M)
            dist.append(d)
            nearest.append(np.argsort(d, axis=1, kind="stable")[:, :near])  # (k, L)
        bound = _screen_bound(dist, nearest, n)
        sets, costs, sols, tuples = [], [], [], []
        for j, (d, nn) in enumerate(zip(dist, nearest, strict=True)):
            cand = _assignments(d, nn, bound)  # (T, k): UAV assigned to planned position p
            sets.append(np.sort(cand, axis=1))
            costs.append(d[np.arange(k), cand].sum(1))
            sols.append(np.full(len(cand), j))
            tuples.append(cand)
        srt, cost, sol_of, cand = (np.concatenate(v) for v in (sets, costs, sols, tuples))
        order = np.lexsort((sol_of, cost))  # cheapest first, the first kept solution on ties
        key = (srt * (m ** np.arange(k))).sum(1)
        _, first = np.unique(key[order], return_index=True)  # each set at its cheapest assignment
        best = order[first]
        top = best[np.argsort(cost[best], kind="stable")[:n]]
        # member i of the set (ascending) takes the kept solution's planned position perm[i]
        warm = [(kept[sol_of[i]], np.argsort(cand[i], kind="stable")) for i in top]
        return srt[top], warm

    def _optimise(self, view: SwarmView, b: int, members: np.ndarray, warm: tuple | None) -> _Solution:
        cfg, c = self.cfg, self.config
        k = len(members)
        path = _predicted_path(view, cfg, c.horizon, b)
        others = _hold_path(view, cfg, c.horizon, members, b)
        pos, sp, hd, cl = (view.uav_pos[b, members], view.uav_speed[b, members], view.uav_heading[b, members],
                           view.uav_climb[b, members])

        def fun(x: np.ndarray) -> np.ndarray:
            n = x.shape[0]
            return _rollout_objective(cfg, np.broadcast_to(pos, (n, k, 3)), np.broadcast_to(sp, (n, k)),
                                      np.broadcast_to(hd, (n, k)), np.broadcast_to(cl, (n, k)),
                                      x.reshape(n, k, 3), path, c.gamma, others, np.broadcast_to(members, (n, k)),
                                      int(view.step[b]))

        probes = [np.zeros((k, 3)), _spread_probe(cfg, view, members[None], b)[0],
                  _gradient_probe(cfg, view, members[None], b)[0]]
        cands = [p.reshape(-1) for p in probes]
        if warm is not None:
            sol, perm = warm
            # member i of this set matched member perm[i] of the kept solution
            cands.insert(0, sol.action[perm].reshape(-1))
            if sol.result is not None and np.array_equal(sol.members, members):
                cands = [x for x in sol.result.best_candidates(2, min_distance=1e-3)] + cands
        bounds = np.tile([-1.0, 1.0], (3 * k, 1))
        if c.altitude_only:
            bounds[np.arange(3 * k) % 3 != 2] = 0.0  # speed and heading changes fixed at 0
        if c.optimizer == "ipso":
            res = minimize_ipso(fun, bounds, candidates=np.array(cands), z_per_candidate=c.z_per_candidate,
                                max_iter=c.max_iter, q=c.q, tol=c.tol, schedule_iter=c.schedule_iter, rng=self.rng)
        else:
            res = minimize_pso(fun, bounds, n_particles=c.particles, max_iter=c.max_iter, rng=self.rng)
        action = res.x.reshape(k, 3)
        planned, *_ = uav_step(cfg, pos, sp, hd, cl, action)
        return _Solution(members=np.array(members), action=action, planned=planned, value=res.fun, result=res)


def _assignments(d: np.ndarray, nearest: np.ndarray, bound: float) -> np.ndarray:
    """The assignments of distinct UAVs to the k planned positions, each position p taking one of
    its nearest UAVs ``nearest[p]`` ((k, L) indices), whose summed distance ``d[p, uav]`` ((k, M), metres) may
    be at most ``bound``: (T, k) UAV indices in the lexicographic order of the L^k grid (that of
    ``itertools.product``), built position by position and cut as soon as the partial sum plus
    the remaining positions' nearest distances exceeds the bound."""
    k, near = nearest.shape
    rest = np.concatenate([np.cumsum(d[np.arange(k), nearest[:, 0]][::-1])[::-1], [0.0]])  # (k + 1,)
    slack = bound + 1e-9 * (1.0 + abs(bound))  # partial sums add in another order than the cost's
    part = np.zeros((1, 0), dtype=np.intp)
    part_cost = np.zeros(1)
    for p in range(k):
        ext = np.concatenate([np.repeat(part, near, axis=0), np.tile(nearest[p], len(part))[:, None]], axis=1)
        ext_cost = np.repeat(part_cost, near) + np.tile(d[p, nearest[p]], len(part))
        keep = ext_cost + rest[p + 1] <= slack
        if p:
            keep &= (ext[:, :p] != ext[:, p:p + 1]).all(1)
        part, part_cost = ext[keep], ext_cost[keep]
    return part


def _screen_bound(dist: list[np.ndarray], nearest: list[np.ndarray], n: int) -> float:
    """An upper bound (metres) on the n-th best set's cost in eq 36's screening: the n-th
    cheapest distinct set among the assignments to each position's 3 nearest UAVs (any n
    distinct sets bound the n-th best from above); inf when those give fewer than n sets."""
    sets, costs = [], []
    for d, nn in zip(dist, nearest, strict=True):
        cand = _assignments(d, nn[:, :3], np.inf)
        sets.append(np.sort(cand, axis=1))
        costs.append(d[np.arange(len(nn)), cand].sum(1))
    srt, cost = np.concatenate(sets), np.concatenate(costs)
    if not len(srt):
        return np.inf
    _, inv = np.unique(srt, axis=0, return_inverse=True)
    per_set = np.full(inv.max() + 1, np.inf)
    np.minimum.at(per_set, inv.ravel(), cost)
    return float(np.sort(per_set)[n - 1]) if len(per_set) >= n else np.inf


class GreedyGradientPlanner:
    """Greedy baseline (not in the paper): the env picks the best set; each member steps along
    minus the gradient of GDOP (at the tracker's one-step prediction) with respect to its own
    position, as far as its limits allow (full speed along the horizontal part, full climb rate
    along the vertical one). Non-members hold."""

    name = "greedy-gradient"
    selection = "best"

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self.cfg = cfg

    def act(self, view: SwarmView) -> np.ndarray:
        cfg = self.cfg
        bn, m = view.uav_speed.shape
        act = np.zeros((bn, m, 3))
        for b in range(bn):
            members = view.selected[b]
            act[b, members] = _gradient_probe(cfg, view, members[None], b)[0]
        return act


def substitute_actions(
    cfg: ScenarioConfig, view: SwarmView, members: np.ndarray, b: int = 0, guards: bool = True,
    member_actions: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Actions for the UAVs outside the set ``members`` (k,): each prepares as a ready substitute.

    For every non-member, the k sets in which it replaces one member are scored by GDOP at the
    tracker's one-step prediction; the non-member then steps along minus the gradient of its best
    such set's GDOP with respect to its own position (full speed horizontally, full climb rate
    vertically), as the greedy step does for members. The swarm is the resource: when the
    selection changes, the incoming UAV is already where it helps.

    ``guards`` (both on by default): where a UAV would end the step farther than ``0.8 comm_range`` from every
    other one (members moved by ``member_actions`` (k, 3), zero when None; non-members by their
    substitute step), its nearest non-member becomes a relay instead and flies towards it at full
    speed, holding its altitude (see ``_comm_guard``), so the rule keeps the swarm in
    communication; and a non-member that would end within 3 min_separation of another UAV turns
    and climbs away from it instead (``_separation_guard``), so it does not close in on the
    member it prepares to replace.

    Returns:
        ``(others, actions)``: the non-members' indices (M - k,) and their actions (M - k, 3).
    """
    m, k = view.uav_pos.shape[1], len(members)
    others = np.setdiff1d(np.arange(m), members)
    if len(others) == 0:
        return others, np.zeros((0, 3))
    target = view.track_mean[b, :3] + cfg.dt * view.track_mean[b, 3:]
    slots = np.broadcast_to(members, (len(others), k, k)).copy()  # (O, slot replaced, k)
    slots[:, np.arange(k), np.arange(k)] = others[:, None]
    pos = view.uav_pos[b, slots]  # (O, k, k, 3)
    step = int(view.step[b]) + 1
    g = scenario_gdop(cfg, pos, target, slots, step)  # (O, k)
    slot = np.argmin(np.where(np.isfinite(g), g, np.inf), axis=1)
    chosen = pos[np.arange(len(others)), slot]  # (O, k, 3): the best set each non-member joins
    # (O, 3): its own position's gradient
    grads = _gdop_gradient(cfg, chosen, target, member=slot, members=slots[np.arange(len(others)), slot], step=step)
    act = _steer_along(cfg, view, others, grads, b)
    if guards:
        # relays last: a UAV about to leave the network matters more than a neighbour at 600 m
        act = _separation_guard(cfg, view, members, others, act, member_actions, b)
        act = _comm_guard(cfg, view, members, others, act, member_actions, b)
    return others, act


def _comm_guard(cfg: ScenarioConfig, view: SwarmView, members: np.ndarray, others: np.ndarray, act: np.ndarray,
                member_actions: np.ndarray | None, b: int, margin: float = 0.8) -> np.ndarray:
    """Non-members' actions (O, 3) changed so that no UAV is left beyond ``margin * comm_range``
    of every other one after the step: a lonely UAV's nearest non-member (itself, if it is one)
    turns towards it at full speed and holds its altitude, a relay instead of a substitute
    (:func:`baselines.shield.relay_actions` with the non-members free)."""
    free = np.zeros(view.uav_pos.shape[1], dtype=bool)
    free[others] = True
    return relay_actions(cfg, view, _all_actions(view, members, others, act, member_actions), free, b, margin)[others]


def _next_positions(cfg: ScenarioConfig, view: SwarmView, members: np.ndarray, others: np.ndarray,
                    act: np.ndarray, member_actions: np.ndarray | None, b: int) -> np.ndarray:
    """(M, 3) every UAV's position after the step: members by ``member_actions`` (zero when
    None), non-members by ``act``."""
    return next_positions(cfg, view, _all_actions(view, members, others, act, member_actions), b)


def _all_actions(view: SwarmView, members: np.ndarray, others: np.ndarray, act: np.ndarray,
                 member_actions: np.ndarray | None) -> np.ndarray:
    """(M, 3) the swarm's actions: members' ``member_actions`` (zero when None), others' ``act``."""
    everyone = np.zeros((view.uav_pos.shape[1], 3))
    if member_actions is not None:
        everyone[members] = member_actions
    everyone[others] = act
    return everyone


def _separation_guard(cfg: ScenarioConfig, view: SwarmView, members: np.ndarray, others: np.ndarray,
                      act: np.ndarray, member_actions: np.ndarray | None, b: int, margin: float = 3.0) -> np.ndarray:
    """Non-members' actions (O, 3) changed so that a non-member that would end the step within
    ``margin * min_separation`` of another UAV turns away from it at full speed and climbs or
    descends away from it at the full rate instead (a substitute's best spot is next to the
    member it would replace: without this it closes in on it)."""
    if cfg.min_separation <= 0 or len(others) == 0:
        return act
    nxt = _next_positions(cfg, view, members, others, act, member_actions, b)
    d = np.sqrt(((nxt[:, None, :] - nxt[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    close = d[others].min(1) < margin * cfg.min_separation
    if not close.any():
        return act
    act = act.copy()
    o = others[close]
    near = d[o].argmin(1)
    away = view.uav_pos[b, o] - nxt[near]
    heading = np.arctan2(away[:, 1], away[:, 0])
    climb = np.where(away[:, 2] >= 0, cfg.vz_max, -cfg.vz_max)
    act[close] = action_towards(cfg, view.uav_speed[b, o], view.uav_heading[b, o], view.uav_climb[b, o], cfg.v_max,
                                heading, climb)
    return act


class SubstitutePlanner(GreedyGradientPlanner):
    """Greedy-gradient members and ready substitutes (not in the paper): the env picks the best
    set; each member takes the greedy GDOP-gradient step (as :class:`GreedyGradientPlanner`) and
    every other UAV moves by :func:`substitute_actions` (towards where it would best replace one
    member, kept within communication range of the swarm and clear of the other UAVs). Where
    greedy-gradient holds 16 of the paper's 20 UAVs, this rule flies the whole swarm."""

    name = "substitute"

    def __init__(self, guards: bool = True, name: str | None = None) -> None:
        self.guards = guards
        if name is not None:
            self.name = name

    def act(self, view: SwarmView) -> np.ndarray:
        act = super().act(view)  # the members' greedy step; the others hold ...
        for b in range(view.uav_speed.shape[0]):  # ... until they fly as substitutes
            members = view.selected[b]
            others, sub = substitute_actions(self.cfg, view, members, b, self.guards, act[b, members])
            act[b, others] = sub
        return act


def reachable_lower_bound(
    cfg: ScenarioConfig,
    start: np.ndarray,
    emitter: np.ndarray,
    step: int,
    rng: np.random.Generator,
    n_sets: int = 4,
    iterations: int = 120,
    particles: int = 32,
) -> float:
    """Best GDOP (m) found for any n_select UAVs placed anywhere inside the sets they can reach
    ``step`` steps after starting at ``start`` (M, 3) at rest, seen from the true ``emitter``.

    Reachable set of a UAV: a vertical cylinder around its start, of radius the distance it can
    cover with speed increments of dv_max per step up to v_max, and altitudes it can reach with
    climb-rate increments of dvz_max up to vz_max, within [z_min, z_max]. Candidate sets come from
    :func:`~tdoa_env.core.geometry.best_subsets` over several placements inside the cylinders
    (towards the emitter at the highest, the lowest and alternating altitudes, and at the start);
    the ``n_sets`` best are each optimised by classic PSO over the members' positions (12
    variables, seeded at those placements), all the sets' runs in one loop
    (:func:`~baselines.pso.minimize_pso_batch`: the runs one after the other would give the same,
    bit for bit). The minimum is the bound: what the optimiser found.
    A policy cannot beat the true optimum, which is <= this value.
    """
    if not isinstance(n_sets, (int, np.integer)) or isinstance(n_sets, bool) or n_sets < 1:
        raise ValueError(f"n_sets must be an int >= 1, got {n_sets!r}")
    k = cfg.n_select
    m = start.shape[0]
    speeds = np.minimum(cfg.v_max, cfg.dv_max * np.arange(1, step + 1))
    radius = float(speeds.sum() * cfg.dt)
    climbs = np.minimum(cfg.vz_max, cfg.dvz_max * np.arange(1, step + 1))
    dz = float(climbs.sum() * cfg.dt)
    z_lo = np.maximum(cfg.z_min, start[:, 2] - dz)
    z_hi = np.minimum(cfg.z_max, start[:, 2] + dz)
    toward = np.arctan2(emitter[1] - start[:, 1], emitter[0] - start[:, 0])
    near = start[:, :2] + radius * np.c_[np.cos(toward), np.sin(toward)]
    alt_options = {"high": z_hi, "low": z_lo, "alt": np.where(np.arange(m) % 2 == 0, z_hi, z_lo),
                   "alt2": np.where(np.arange(m) % 2 == 1, z_hi, z_lo)}
    placements = [np.c_[near, z] for z in alt_options.values()] + [start.copy()]
    table = subset_table(cfg)
    chosen: dict[tuple[int, ...], None] = {}
    for place in placements:
        idx, _ = scenario_best_subsets(cfg, place, emitter, n_sets, table, step)
        for row in idx:
            chosen.setdefault(tuple(int(i) for i in row), None)
    sets = np.array(list(chosen)[: 3 * n_sets])  # (R, k): each optimised by its own PSO, all in one loop
    s0 = start[sets]  # (R, k, 3)
    zl, zh = z_lo[sets], z_hi[sets]  # (R, k)
    rows = np.broadcast_to(sets[:, None, :], (len(sets), particles, k)).reshape(-1, k)

    def fun(x: np.ndarray) -> np.ndarray:
        n_runs, n = x.shape[:2]
        x = x.reshape(n_runs, n, k, 3)  # (r in [0, 1], angle / pi in [-1, 1], altitude fraction in [0, 1])
        r = np.sqrt(x[..., 0]) * radius
        ang = np.pi * x[..., 1]
        z = zl[:, None] + x[..., 2] * (zh - zl)[:, None]
        pos = np.stack([s0[:, None, :, 0] + r * np.cos(ang), s0[:, None, :, 1] + r * np.sin(ang), z], -1)
        g = scenario_gdop(cfg, pos.reshape(-1, k, 3), emitter, rows, step).reshape(n_runs, n)
        return np.where(np.isfinite(g), g, 1e12)

    bounds = np.tile([[0.0, 1.0], [-1.0, 1.0], [0.0, 1.0]], (k, 1))
    seeds = []
    for cmb, lo, hi in zip(sets, zl, zh, strict=True):
        ang0 = toward[cmb] / np.pi
        run = []
        for z in alt_options.values():
            frac = np.where(hi > lo, (z[cmb] - lo) / np.where(hi > lo, hi - lo, 1.0), 0.0)
            run.append(np.stack([np.ones(k), ang0, frac], -1).reshape(-1))
        seeds.append(np.array(run))
    res = minimize_pso_batch(fun, bounds, n_particles=particles, max_iter=iterations, rng=rng, x0=seeds)
    best = min(r.fun for r in res)
    return float(best)
