"""Localisation sets for several emitters: which UAVs serve which emitter.

With K emitters whose emissions are told apart (by frequency or code, so association is known),
each emitter e has its own set of ``n_select`` receivers and its own GDOP (:func:`scenario_gdop`
at its predicted position). How the sets may overlap is the receivers' channel mode:

- ``"multi"`` (multi-channel receivers): a UAV listens to every emitter, the sets may share
  UAVs and each emitter takes its own best set (the one-emitter ranking, K times: exact).
- ``"single"`` (single-channel receivers): a UAV listens to one emitter at a time, the sets are
  disjoint and the swarm must partition: a combinatorial assignment (K k-sets of M UAVs).

The team objective over emitters (``objective``), both to be minimised:

- ``"mean"``: the mean over emitters of log10 GDOP_e. It is the mean of the reward's accuracy
  term ``-log10(GDOP / sigma_eff)`` (up to its constant), and a ratio measure: halving one
  emitter's GDOP is worth the same wherever that emitter is, so a far emitter's large GDOP does
  not drown the others'.
- ``"worst"``: the largest GDOP_e, for a mission that needs every emitter located; allocations
  of the same worst GDOP are ranked by the mean log10 GDOP.

The single-channel search (:func:`allocate_sets`) is a depth-first branch and bound over each
emitter's candidate sets sorted by GDOP, the emitters taken hardest first, each level skipping
the sets that share a UAV with the ones above it, and cut where the objective's lower bound (each
level below at its best set disjoint from the UAVs already taken) cannot beat the best found. It starts from
the greedy allocation (:func:`greedy_allocation`) and stops at ``max_nodes`` visited sets.
Over all C(M, k) sets per emitter it is exact; beyond ``pool`` sets (large swarms) each emitter
keeps its ``pool`` best by the exact ranking, and the result says whether it is still provably
optimal: it is when no allocation that uses a set outside some emitter's pool can beat it (that
emitter's set at its pool's worst value, the others at their best).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import real_array
from .config import CHANNEL_MODES, TEAM_OBJECTIVES, ScenarioConfig
from .geometry import combinations_index
from .sim import scenario_best_subsets, scenario_gdop

__all__ = ["CHANNEL_MODES", "ALLOCATION_OBJECTIVES", "Allocation", "allocate_sets", "greedy_allocation"]

ALLOCATION_OBJECTIVES = TEAM_OBJECTIVES
DEFAULT_POOL = 5000  # every set of C(20, 4) = 4,845; the best 5,000 per emitter beyond
DEFAULT_MAX_NODES = 20_000
DEGENERATE_GDOP = 1e12  # m: what a degenerate set (GDOP inf) counts as in the search

FloatArray = NDArray[np.float64]
Pair = tuple[float, float]  # an objective's two terms, compared in order (_score)


@dataclass(frozen=True)
class Allocation:
    """Each emitter's set. Shapes: leading batch axes (...), K emitters, k = ``n_select``.

    Attributes:
        sets: (..., K, k) int, emitter e's receivers (ascending UAV indices).
        gdop: (..., K) m, each set's GDOP at its emitter (inf for a degenerate set).
        value: (...,) the objective (mean log10 GDOP, or the worst GDOP in m).
        optimal: (...,) bool, proven optimal: with ``"multi"`` always, with ``"single"`` when
            the search finished within ``max_nodes`` and the pools' certificate holds; never
            where a set is degenerate (``value`` inf).
    """

    sets: NDArray[np.intp]
    gdop: FloatArray
    value: FloatArray
    optimal: NDArray[np.bool_]


def _check(cfg: ScenarioConfig, positions: ArrayLike, emitters: ArrayLike, channel: str, objective: str
           ) -> tuple[FloatArray, FloatArray]:
    if channel not in CHANNEL_MODES:
        raise ValueError(f"channel must be one of {CHANNEL_MODES}, got {channel!r}")
    if objective not in ALLOCATION_OBJECTIVES:
        raise ValueError(f"objective must be one of {ALLOCATION_OBJECTIVES}, got {objective!r}")
    p = real_array("positions", positions)
    x = real_array("emitters", emitters)
    if p.ndim < 2 or p.shape[-1] != 3 or p.shape[-2] != cfg.n_uavs:
        raise ValueError(f"positions must be (..., {cfg.n_uavs}, 3) (n_uavs = {cfg.n_uavs}), got {p.shape}")
    if x.ndim < 2 or x.shape[-1] != 3 or x.shape[-2] < 1:
        raise ValueError(f"emitters must be (..., K, 3) with K >= 1, got {x.shape}")
    if not (np.isfinite(p).all() and np.isfinite(x).all()):
        raise ValueError("positions and emitters must be finite")
    if channel == "single" and x.shape[-2] * cfg.n_select > cfg.n_uavs:
        raise ValueError(f"single-channel sets are disjoint: K = {x.shape[-2]} emitters of n_select = "
                         f"{cfg.n_select} need {x.shape[-2] * cfg.n_select} UAVs, n_uavs is {cfg.n_uavs}")
    lead = np.broadcast_shapes(p.shape[:-2], x.shape[:-2])
    return (np.broadcast_to(p, lead + p.shape[-2:]).reshape((-1,) + p.shape[-2:]),
            np.broadcast_to(x, lead + x.shape[-2:]).reshape((-1,) + x.shape[-2:]))


def _score(gdop: FloatArray, objective: str) -> FloatArray:
    """Each set's terms (..., 2) of the objective, compared in order: (log10 GDOP, 0) for
    ``"mean"``; (GDOP, log10 GDOP) for ``"worst"``, whose ties in the worst emitter (all of them
    when one emitter's every set is degenerate) go to the mean log10 GDOP of the others. A
    degenerate set counts as ``DEGENERATE_GDOP``, so that the other emitters' sets are still
    chosen."""
    g = np.minimum(np.asarray(gdop, dtype=float), DEGENERATE_GDOP)
    with np.errstate(divide="ignore"):  # a noiseless scenario's GDOP 0: -inf, the best
        lg = np.log10(g)
    if objective == "worst":
        return np.stack([g, lg], -1)
    return np.stack([lg, np.zeros_like(lg)], -1)


def _combine(terms: FloatArray, objective: str) -> FloatArray:
    """The objective pair (..., 2) of allocations' terms (..., K, 2)."""
    if objective == "worst":
        return np.stack([terms[..., 0].max(-1), terms[..., 1].mean(-1)], -1)
    return terms.mean(-2)


def _value(gdop: FloatArray, objective: str) -> FloatArray:
    """What :class:`Allocation` reports (...,): the mean log10 GDOP or the worst GDOP (m), inf
    where a set is degenerate."""
    if objective == "worst":
        return gdop.max(-1)
    with np.errstate(divide="ignore"):
        return np.log10(gdop).mean(-1)


def _better(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Whether the pair ``a`` beats ``b`` in order, by more than rounding."""
    t0 = 1e-12 * max(1.0, abs(b[0]))
    t1 = 1e-12 * max(1.0, abs(b[1]))
    return a[0] < b[0] - t0 or (a[0] <= b[0] + t0 and a[1] < b[1] - t1)


def _pools(cfg: ScenarioConfig, pos: FloatArray, emitters: FloatArray, pool: int, step: int | None
           ) -> tuple[list[NDArray[np.intp]], list[FloatArray], bool]:
    """Each emitter's candidate sets (C_e, k) ascending by GDOP and their GDOP (m), and whether
    they are every set."""
    table = combinations_index(cfg.n_uavs, cfg.n_select)
    complete = len(table) <= pool
    k_e = len(emitters)
    if complete:
        idx = table.indices
        sensors = pos[idx]  # (C, k, 3)
        g = scenario_gdop(cfg, sensors[None], emitters[:, None, :], idx[None], step)  # (K, C)
        sets, gd = [], []
        for e in range(k_e):
            order = np.argsort(g[e], kind="stable")
            sets.append(idx[order])
            gd.append(g[e][order])
        return sets, gd, True
    top, _ = scenario_best_subsets(cfg, np.broadcast_to(pos, (k_e,) + pos.shape), emitters, pool, table, step)
    sets, gd = [], []
    for e in range(k_e):
        members = np.sort(top[e], axis=1)
        g = scenario_gdop(cfg, pos[members], emitters[e], members, step)
        order = np.argsort(g, kind="stable")
        sets.append(members[order])
        gd.append(g[order])
    return sets, gd, False


def _greedy_row(cfg: ScenarioConfig, pos: FloatArray, emitters: FloatArray, objective: str, step: int | None,
                sets: list[NDArray[np.intp]], scores: list[FloatArray]) -> tuple[NDArray[np.intp], Pair]:
    """Hardest first: the emitter whose best set among the free UAVs is worst takes it; repeat.
    Then single swaps (a member for a free UAV, or two emitters' members for each other) while
    one improves the objective. The allocation (K, k) and its objective pair."""
    m, k_e = cfg.n_uavs, len(emitters)
    used = np.zeros(m, dtype=bool)
    chosen: dict[int, NDArray[np.intp]] = {}
    while len(chosen) < k_e:
        best_e, best_s, best_v = -1, None, -math.inf
        for e in range(k_e):
            if e in chosen:
                continue
            free = ~used[sets[e]].any(1)
            if free.any():
                i = int(np.argmax(free))
                cand, v = sets[e][i], float(scores[e][i, 0])
            else:  # the pool holds no set of free UAVs: the best of the free UAVs directly
                cand, v = _best_free(cfg, pos, emitters[e], used, step, objective)
            if v > best_v or best_s is None:
                best_e, best_s, best_v = e, cand, v
        assert best_s is not None
        chosen[best_e] = best_s
        used[best_s] = True
    alloc = np.stack([chosen[e] for e in range(k_e)])
    return _local_search(cfg, pos, emitters, alloc, objective, step)


def _best_free(cfg: ScenarioConfig, pos: FloatArray, emitter: FloatArray, used: NDArray[np.bool_],
               step: int | None, objective: str) -> tuple[NDArray[np.intp], float]:
    """The best set of the UAVs not ``used`` (the exact ranking over them, each UAV keeping its
    receiver class and clock) and its first objective term. Only reached when a pool holds no
    set of free UAVs."""
    free = np.flatnonzero(~used)
    top, _ = scenario_best_subsets(cfg, pos, emitter, 1, combinations_index(len(free), cfg.n_select), step,
                                   among=free)
    members = np.sort(top[0])
    g = scenario_gdop(cfg, pos[members], emitter, members, step)
    return members, float(_score(np.asarray(g), objective)[0])


def _local_search(cfg: ScenarioConfig, pos: FloatArray, emitters: FloatArray, alloc: NDArray[np.intp],
                  objective: str, step: int | None) -> tuple[NDArray[np.intp], Pair]:
    m, k_e, k = cfg.n_uavs, len(emitters), cfg.n_select

    def pairs(a: NDArray[np.intp]) -> FloatArray:  # allocations (..., K, k) -> objective pairs (..., 2)
        g = scenario_gdop(cfg, pos[a], np.broadcast_to(emitters, a.shape[:-1] + (3,)), a, step)
        return _combine(_score(g, objective), objective)

    cur = pairs(alloc)
    current = (float(cur[0]), float(cur[1]))
    for _ in range(4 * m):
        owner = np.full(m, -1)
        for e in range(k_e):
            owner[alloc[e]] = e
        moves = []
        for e in range(k_e):
            for j in range(k):
                for u in range(m):
                    if owner[u] == e:
                        continue
                    new = alloc.copy()
                    if owner[u] >= 0:  # swap with emitter owner[u]'s member u
                        f = owner[u]
                        new[f, new[f] == u] = alloc[e, j]
                    new[e, j] = u
                    moves.append(new)
        if not moves:  # every UAV in the one set: nothing to swap
            break
        cand = np.sort(np.stack(moves), axis=-1)
        vals = pairs(cand)
        i = int(np.lexsort((vals[:, 1], vals[:, 0]))[0])
        if not _better((float(vals[i, 0]), float(vals[i, 1])), current):
            break
        alloc, current = cand[i], (float(vals[i, 0]), float(vals[i, 1]))
    return alloc, current  # every set's members ascending: the pools', _best_free's and the moves' sorted


def _masks(sets: NDArray[np.intp], words: int) -> NDArray[np.uint64]:
    """Each set's UAVs as a bit mask (C, words) of 64-bit words."""
    out = np.zeros((len(sets), words), dtype=np.uint64)
    for col in sets.T:
        bit = np.left_shift(np.uint64(1), (col % 64).astype(np.uint64))
        np.bitwise_or.at(out, (np.arange(len(sets)), col // 64), bit)
    return out


def _branch_and_bound(sets: list[NDArray[np.intp]], scores: list[FloatArray], m: int, objective: str,
                      incumbent: NDArray[np.intp], incumbent_value: Pair, max_nodes: int
                      ) -> tuple[NDArray[np.intp], Pair, bool]:
    """The best disjoint choice of one set per emitter from ``sets`` (each (C_e, k), ascending
    by ``scores`` (C_e, 2), compared in order): (K, k), its objective pair, whether the search
    finished within ``max_nodes``. At each node every level below is bounded by its best set
    disjoint from the UAVs taken above. The first term adds up (``"mean"``) or takes the largest
    (``"worst"``); the second always adds up."""
    k_e = len(sets)
    words = (m + 63) // 64
    order = sorted(range(k_e), key=lambda e: -scores[e][0, 0])  # hardest first: its best is worst
    masks = [_masks(sets[e], words) for e in order]
    sc = [scores[e] for e in order]
    worst = objective == "worst"

    def join(a: Pair, b: Pair) -> Pair:
        return (max(a[0], b[0]) if worst else a[0] + b[0], a[1] + b[1])

    best_v = (incumbent_value[0] * (1 if worst else k_e), incumbent_value[1] * k_e)  # sums; the mean divides
    best = [incumbent[e] for e in order]
    choice: list[int] = [0] * k_e
    nodes = 0
    finished = True
    empty: Pair = (-math.inf if worst else 0.0, 0.0)

    def visit(lvl: int, used: NDArray[np.uint64], partial: Pair) -> None:
        nonlocal best_v, best, nodes, finished
        free = [np.flatnonzero(~(masks[j] & used).any(1)) for j in range(lvl, k_e)]
        if any(not len(f) for f in free):
            return
        rest = empty
        for j, f in enumerate(free[1:]):  # each level below at its best free set
            rest = join(rest, (float(sc[lvl + 1 + j][f[0], 0]), float(sc[lvl + 1 + j][f[0], 1])))
        for i in free[0]:
            total = join(partial, (float(sc[lvl][i, 0]), float(sc[lvl][i, 1])))
            if not join(total, rest) < best_v:
                return  # ascending: every later set is no better
            nodes += 1
            if nodes > max_nodes:
                finished = False
                return
            choice[lvl] = int(i)
            if lvl + 1 == k_e:
                best_v, best = total, [sets[order[j]][choice[j]] for j in range(k_e)]
                continue
            visit(lvl + 1, used | masks[lvl][i], total)
            if not finished:
                return

    visit(0, np.zeros(words, dtype=np.uint64), empty)
    out = np.empty((k_e,) + incumbent.shape[1:], dtype=np.intp)
    for lvl, e in enumerate(order):
        out[e] = best[lvl]
    return out, (best_v[0] / (1 if worst else k_e), best_v[1] / k_e), finished


def _count(name: str, v: object) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"{name} must be an int >= 1, got {v!r}")
    return int(v)


def allocate_sets(cfg: ScenarioConfig, positions: ArrayLike, emitters: ArrayLike, channel: str = "single",
                  objective: str = "mean", step: int | None = None, pool: int = DEFAULT_POOL,
                  max_nodes: int = DEFAULT_MAX_NODES, method: str = "exact") -> Allocation:
    """Each of K emitters' localisation set of ``cfg.n_select`` UAVs, for the team objective.

    Args:
        cfg: the scenario (its noise, receivers, clocks and estimator set the GDOP).
        positions: (..., M, 3) m, the UAVs (M = ``cfg.n_uavs``).
        emitters: (..., K, 3) m, where each emitter is believed to be (a prediction, not the truth).
        channel: ``"single"`` (disjoint sets) or ``"multi"`` (sets may share UAVs).
        objective: ``"mean"`` (mean log10 GDOP) or ``"worst"`` (largest GDOP, m; its ties, as
            when one emitter's every set is degenerate, go to the others' mean log10 GDOP).
        step: the step, an int >= 0 shared by the batch, for clocks whose known offset std
            grows (:func:`sigma_toa_for`).
        pool: candidate sets per emitter (all C(M, k) when there are at most this many).
        max_nodes: the single-channel search's budget of visited sets (its result is then the
            best found and ``optimal`` is False).
        method: ``"exact"`` (the branch and bound above) or ``"greedy"``
            (:func:`greedy_allocation`'s, for comparison).

    Returns:
        An :class:`Allocation`. A degenerate set counts as a GDOP of ``DEGENERATE_GDOP`` (1e12 m)
        in the search, so the other emitters' sets are still chosen; the reported ``gdop`` and
        ``value`` are then inf and ``optimal`` is False. Rows are independent: a batch gives
        each row what it gives alone.
    """
    if method not in ("exact", "greedy"):
        raise ValueError(f"method must be 'exact' or 'greedy', got {method!r}")
    pool, max_nodes = _count("pool", pool), _count("max_nodes", max_nodes)
    if step is not None:
        if isinstance(step, (bool, np.bool_)) or not isinstance(step, (int, np.integer)) or step < 0:
            raise ValueError(f"step must be None or an int >= 0 (one step for the batch), got {step!r}")
        step = int(step)
    p, x = _check(cfg, positions, emitters, channel, objective)
    lead = np.broadcast_shapes(np.shape(positions)[:-2], np.shape(emitters)[:-2])
    k_e = x.shape[1]
    out_sets = np.empty((len(p), k_e, cfg.n_select), dtype=np.intp)
    out_opt = np.empty(len(p), dtype=bool)
    for r in range(len(p)):
        sets, gd, complete = _pools(cfg, p[r], x[r], pool, step)
        if channel == "multi":
            out_sets[r] = np.stack([s[0] for s in sets])
            out_opt[r] = True
            continue
        scores = [_score(g, objective) for g in gd]
        alloc, v0 = _greedy_row(cfg, p[r], x[r], objective, step, sets, scores)
        if method == "greedy":
            out_sets[r], out_opt[r] = alloc, False
            continue
        alloc, found, finished = _branch_and_bound(sets, scores, cfg.n_uavs, objective, alloc, v0, max_nodes)
        out_sets[r] = np.sort(alloc, axis=-1)
        out_opt[r] = finished and (complete or _certified(scores, found, objective))
    g = scenario_gdop(cfg, np.take_along_axis(p[:, None], out_sets[..., None], axis=2), x, out_sets, step)
    value = _value(g, objective)
    out_opt &= np.isfinite(value)
    return Allocation(sets=out_sets.reshape(lead + (k_e, cfg.n_select)), gdop=g.reshape(lead + (k_e,)),
                      value=value.reshape(lead), optimal=out_opt.reshape(lead))


def _certified(scores: list[FloatArray], value: Pair, objective: str) -> bool:
    """Whether no allocation using a set outside some emitter's pool can beat ``value``: that
    emitter's terms at least its pool's worst (the pool holds the best by the first term, and
    the second grows with it), the others' at their best."""
    k_e = len(scores)
    mins = np.array([s[0] for s in scores])  # (K, 2)
    for e in range(k_e):
        others = np.delete(mins, e, axis=0)
        last = scores[e][-1]
        second = (float(last[1]) + float(others[:, 1].sum())) / k_e
        if objective == "worst":
            floor = (max(float(last[0]), float(others[:, 0].max()) if len(others) else -math.inf), second)
        else:
            floor = ((float(last[0]) + float(others[:, 0].sum())) / k_e, second)
        if floor < value:
            return False
    return True


def greedy_allocation(cfg: ScenarioConfig, positions: ArrayLike, emitters: ArrayLike, objective: str = "mean",
                      step: int | None = None, pool: int = DEFAULT_POOL) -> Allocation:
    """The single-channel heuristic: hardest emitter first, each taking its best set of the
    UAVs still free, then single swaps while one improves the objective. The exact search's
    starting point; :func:`allocate_sets` with ``method="greedy"``."""
    return allocate_sets(cfg, positions, emitters, "single", objective, step, pool, method="greedy")
