"""The references for several emitters: one-emitter policies extended per emitter, the
per-emitter lower bound, and the rollout of the several-emitter envs (docs/emitters.md).

A several-emitter policy sees one :class:`~tdoa_env.core.sim.SwarmView` per emitter (the
swarm's UAVs, that emitter's track and set: :func:`tdoa_env.core.multi_views`) and returns the
swarm's motion, (B, M, 3). :class:`PerEmitter` makes one of any one-emitter policy: a copy per
emitter plans on that emitter's view, its set being the one the env's allocation gave it (the
channel mode's joint sets take the place of a planner's own set choice, which could not keep
the sets disjoint), and every UAV flies the command of the emitter that owns it:

- a UAV in one set: that set's emitter;
- a UAV in several sets (multi-channel receivers): the one of them whose set's GDOP at the
  estimate is the largest (the worst served);
- a UAV in no set: the emitter whose estimate is nearest to it horizontally (the spare UAVs
  split into clusters around the emitters, where they are ready to join a set).

With ``safe`` the swarm's commands then pass the safety shield of :mod:`baselines.shield`
(relays from the UAVs in no set, then the filter), as the one-emitter ``-safe`` rows do.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tdoa_env import ScenarioConfig, SubsetTable, SwarmView, member_mask
from tdoa_env.envs.interface import VIOLATION_INFO_KEYS as VIOLATION_KEYS
from tdoa_env.envs.interface import EmitterBatch, check_env_action, emitter_infos

from .heuristics import HoldPolicy
from .planner import PRESETS, GreedyGradientPlanner, ScreeningPlanner, SubstitutePlanner, reachable_lower_bound
from .shield import relay_actions, shield_actions

__all__ = ["PerEmitter", "ShieldedEmitters", "shield_swarm", "EMITTER_METHODS", "EMITTER_METHOD_DESCRIPTIONS",
           "DEFAULT_EMITTER_METHODS", "owners",
           "make_emitter_policy", "fly_emitters", "emitter_lower_bound_episode"]


def owners(views: Sequence[SwarmView]) -> np.ndarray:
    """(B, M) the emitter whose command each UAV flies (the module doc's rule), from the
    emitters' views (K of B episodes)."""
    m = views[0].uav_pos.shape[1]
    member = np.stack([member_mask(v.selected, v.support, m) for v in views], axis=1)  # (B, K, M)
    g = np.stack([np.where(np.isfinite(v.gdop_estimate), v.gdop_estimate, np.inf) for v in views], axis=1)  # (B, K)
    worst_member = np.argmax(np.where(member, g[:, :, None], -1.0), axis=1)  # (B, M)
    est = np.stack([v.track_mean[:, :2] for v in views], axis=1)  # (B, K, 2)
    d = np.hypot(*(views[0].uav_pos[:, None, :, :2] - est[:, :, None, :]).transpose(3, 0, 1, 2))  # (B, K, M)
    nearest = np.argmin(d, axis=1)
    return np.where(member.any(axis=1), worst_member, nearest)


class PerEmitter:
    """A one-emitter policy extended per emitter (the module doc). ``factory()`` makes one
    copy per emitter; ``name`` is the label in results; ``safe`` passes the swarm's commands
    through the shield."""

    selection = "best"

    def __init__(self, factory: Callable[[], Any], name: str, safe: bool = False) -> None:
        self.factory = factory
        self.name = name
        self.safe = bool(safe)

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.policies = [self.factory() for _ in cfg.emitter_configs]
        for p, c, r in zip(self.policies, cfg.emitter_configs, rng.spawn(cfg.n_emitters), strict=True):
            p.reset(c, table, r)

    def act(self, views: Sequence[SwarmView]) -> np.ndarray:
        # each copy plans for its emitter's current set (a planner that keeps its set keeps that one)
        acts = [np.asarray(p.act(dataclasses.replace(v, fixed_set=v.selected)))[..., :3]
                for p, v in zip(self.policies, views, strict=True)]
        own = owners(views)
        out = np.take_along_axis(np.stack(acts, axis=1), own[:, None, :, None], axis=1)[:, 0]
        return shield_swarm(self.cfg, views, out) if self.safe else out


def shield_swarm(cfg: ScenarioConfig, views: Sequence[SwarmView], action: np.ndarray) -> np.ndarray:
    """The swarm's commands (B, M, 3) through the safety shield of :mod:`baselines.shield`: relays
    from the UAVs in no emitter's set, then the filter (the one-emitter ``-safe`` rows' shield,
    the sets being every emitter's)."""
    out = np.clip(np.array(action, dtype=np.float64), -1.0, 1.0)
    m = out.shape[1]
    free = ~np.stack([member_mask(v.selected, v.support, m) for v in views], axis=1).any(axis=1)
    swarm = views[0]  # its UAV fields are the swarm's
    for b in range(out.shape[0]):
        motion = relay_actions(cfg, swarm, out[b], free[b], b)
        out[b] = shield_actions(cfg, swarm, motion, b)
    return out


class ShieldedEmitters:
    """A several-emitter policy with its commands through :func:`shield_swarm`; ``name`` its
    label (default the policy's + ``"-safe"``)."""

    selection = "best"

    def __init__(self, policy: Any, name: str | None = None) -> None:
        self.policy = policy
        self.name = name or f"{policy.name}-safe"

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.policy.reset(cfg, table, rng)

    def check(self, cfg: ScenarioConfig) -> None:
        if callable(getattr(self.policy, "check", None)):
            self.policy.check(cfg)

    def act(self, views: Sequence[SwarmView]) -> np.ndarray:
        return shield_swarm(self.cfg, views, self.policy.act(views))


def _ipso(move_non_members: bool) -> ScreeningPlanner:
    config = dataclasses.replace(PRESETS["default"], reselect=False, move_non_members=move_non_members)
    return ScreeningPlanner(config=config)


def _screening() -> PerEmitter:
    return PerEmitter(lambda: _ipso(False), "screening")


def _screening_plus() -> PerEmitter:
    return PerEmitter(lambda: _ipso(True), "screening+")


def _screening_plus_safe() -> PerEmitter:
    return PerEmitter(lambda: _ipso(True), "screening+-safe", safe=True)


EMITTER_METHODS: dict[str, Callable[[], PerEmitter]] = {
    "screening": _screening,
    "screening+": _screening_plus,
    "greedy-gradient": lambda: PerEmitter(GreedyGradientPlanner, "greedy-gradient"),
    "substitute": lambda: PerEmitter(SubstitutePlanner, "substitute"),
    "reselect": lambda: PerEmitter(lambda: HoldPolicy("best"), "reselect"),
    "greedy-gradient-safe": lambda: PerEmitter(GreedyGradientPlanner, "greedy-gradient-safe", safe=True),
    "substitute-safe": lambda: PerEmitter(SubstitutePlanner, "substitute-safe", safe=True),
    "screening+-safe": _screening_plus_safe,
}
"""The several-emitter methods by name: the one-emitter methods of the same names, per emitter
(:class:`PerEmitter`); ``lower-bound`` beside them (:func:`emitter_lower_bound_episode`)."""

EMITTER_METHOD_DESCRIPTIONS = {
    "screening": "the paper's planner per emitter: the allocation's set, its members' motion by the improved PSO "
                 "(warm-started while the set stays)",
    "screening+": "screening per emitter, and each spare UAV flies as a ready substitute for its nearest emitter",
    "greedy-gradient": "each set's members step down their emitter's GDOP gradient; the spare UAVs hold",
    "substitute": "greedy-gradient per emitter, and each spare UAV readies itself for its nearest emitter's set",
    "reselect": "the allocation's sets every step; nobody moves",
    "greedy-gradient-safe": "greedy-gradient through the safety shield",
    "substitute-safe": "substitute through the safety shield",
    "screening+-safe": "screening+ through the safety shield",
}

DEFAULT_EMITTER_METHODS = ("screening", "screening+", "greedy-gradient", "substitute", "substitute-safe", "reselect",
                           "lower-bound")


def make_emitter_policy(method: Any) -> Any:
    """A fresh several-emitter policy: for a name of :data:`EMITTER_METHODS`; a
    :class:`~baselines.methods.Method`'s factory's (a trained model's, the agents layer's:
    anything with ``name``, ``reset(cfg, table, rng)`` and ``act(views)``); or ``method`` itself
    if it is a policy."""
    if callable(getattr(method, "act", None)) and callable(getattr(method, "reset", None)):
        return method
    if callable(getattr(method, "factory", None)) and isinstance(getattr(method, "name", None), str):
        return method.factory()
    if method not in EMITTER_METHODS:
        from tdoa_env import unknown_name

        raise ValueError(unknown_name("method for several emitters", method, list(EMITTER_METHODS) + ["lower-bound"]))
    return EMITTER_METHODS[method]()


def fly_emitters(method: Any, cfg: ScenarioConfig, seeds: Sequence[int], record: bool = False,
                 before: Callable[[int, EmitterBatch, np.ndarray], np.ndarray] | None = None,
                 after: Callable[[int, Any], None] | None = None) -> list[dict[str, Any]]:
    """Fly one episode of a several-emitter ``method`` per env seed, as one batch (the harness's
    rollout for K > 1; the one-emitter :func:`~baselines.rollout.fly`'s contract: env seed ``s``,
    the policy's generator from ``(seeds[0], 1)``).

    Returns one dict per episode: the one-emitter keys, team-wide (``error``, ``track_error``,
    ``gdop``: the mean over emitters of each emitter's value, NaN where an emitter has no fix;
    ``h_error``, ``v_error`` likewise; ``reward`` the team accuracy term; ``cost``, the
    violations, ``decision_s``, ``set_size``), and per emitter, (T, K): ``emitter_error``,
    ``emitter_track_error``, ``emitter_gdop``; with ``record`` also ``uav_pos`` (T + 1, M, 3),
    ``emitter`` (T + 1, K, 3) and ``selected`` (T, K, k). ``before(t, batch, action) -> flown``
    and ``after(t, out)`` see every step as :func:`~baselines.rollout.fly`'s hooks do (``out`` a
    :class:`~tdoa_env.core.multi.MultiOutput`): the imitation collector's."""
    policy = make_emitter_policy(method)
    seeds = [int(s) for s in seeds]
    b, n, m, k_e = len(seeds), cfg.n_steps, cfg.n_uavs, cfg.n_emitters
    batch = EmitterBatch(cfg, b)
    for i, s in enumerate(seeds):
        batch.seed(i, s)
    everyone = np.arange(b)
    batch.reset(everyone)
    policy.reset(cfg, batch.table, np.random.default_rng([seeds[0], 1]))
    per = ("emitter_error", "emitter_track_error", "emitter_gdop", "emitter_h_error", "emitter_v_error")
    team = ("decision_s", "reward", "cost", "set_size") + VIOLATION_KEYS
    out = [{key: np.empty((n, k_e)) for key in per} | {key: np.empty(n) for key in team} for _ in range(b)]
    assert batch.state is not None
    pos, emitter, selected = [batch.state.swarm.uav_pos.copy()], [_emitters(batch)], []
    for t in range(n):
        t0 = time.perf_counter()
        action = np.asarray(policy.act(batch.views()))
        decision = (time.perf_counter() - t0) / b
        if before is not None:
            action = before(t, batch, action)
        act = check_env_action(action, (b, m, 3), "best", n_uavs=m)
        step = batch.step(everyone, act)
        if after is not None:
            after(t, step)
        info = emitter_infos(cfg, batch.state, step)
        acc = info["team_accuracy"]  # the team's accuracy term, emitter_rewards' "accuracy"
        miss = info["fix"][:, :k_e] - info["emitter_true"][:, :k_e]  # (B, K, 3)
        fixed = np.isfinite(info["fix_error_m"][:, :k_e])
        with np.errstate(invalid="ignore"):
            h = np.where(fixed, np.hypot(miss[..., 0], miss[..., 1]), np.nan)
            v = np.where(fixed, np.abs(miss[..., 2]), np.nan)
        for i, ep in enumerate(out):
            ep["emitter_error"][t] = np.where(fixed[i], info["fix_error_m"][i, :k_e], np.nan)
            ep["emitter_track_error"][t] = info["track_error_m"][i, :k_e]
            ep["emitter_gdop"][t] = info["gdop"][i, :k_e]
            ep["emitter_h_error"][t], ep["emitter_v_error"][t] = h[i], v[i]
            ep["decision_s"][t] = decision
            ep["reward"][t] = float(acc[i])
            ep["cost"][t] = float(info["cost"][i])
            ep["set_size"][t] = float(np.mean(info["set_size"][i, :k_e]))
            for key in VIOLATION_KEYS:
                ep[key][t] = info[key][i]
        if record:
            pos.append(batch.state.swarm.uav_pos.copy())
            emitter.append(_emitters(batch))
            selected.append(np.stack([o.selected for o in step.emitters], axis=1))
    for i, ep in enumerate(out):
        _team_means(ep)
        if record:
            ep.update(uav_pos=np.array([p[i] for p in pos]), emitter=np.array([e[i] for e in emitter]),
                      selected=np.array([s[i] for s in selected]))
    return out


def _emitters(batch: EmitterBatch) -> np.ndarray:
    """(B, K, 3) the true emitters."""
    assert batch.state is not None
    return np.stack([s.emitter_pos for s in batch.state.emitters], axis=1)


def _team_means(ep: dict[str, Any]) -> None:
    """The team-wide per-step values of an episode from its per-emitter ones: the mean over
    emitters (NaN where some emitter has none: a step is scored on every emitter or not at all)."""
    for team, per in (("error", "emitter_error"), ("track_error", "emitter_track_error"), ("gdop", "emitter_gdop"),
                      ("h_error", "emitter_h_error"), ("v_error", "emitter_v_error")):
        ep[team] = np.mean(ep[per], axis=1)


def emitter_lower_bound_episode(cfg: ScenarioConfig, seed: int) -> dict[str, Any]:
    """The reachable-set bound per emitter for the start of episode ``seed`` (GDOP only, m):
    :func:`~baselines.planner.reachable_lower_bound` of each emitter on its own (any 4 UAVs of the
    reachable sets, every emitter free to take the same UAVs: a bound for both channel modes,
    looser for single-channel receivers). The emitters' paths are the simulation's (episode
    ``seed`` flown with zero actions)."""
    # the paths do not depend on the sets: the multi-channel simulation (no allocation) draws them
    batch = EmitterBatch(cfg.replace(channel="multi"), 1)
    batch.seed(0, seed)
    batch.reset(np.array([0]))
    assert batch.state is not None
    start = batch.state.swarm.uav_pos[0]
    hold = np.zeros((1, cfg.n_uavs, 3))
    path = []
    for _ in range(cfg.n_steps):
        batch.step(np.array([0]), hold)
        path.append(_emitters(batch)[0])
    rng = np.random.default_rng([seed, 2])
    gd = np.array([[reachable_lower_bound(c, start, e[j], t + 1, rng) for j, c in enumerate(cfg.emitter_configs)]
                   for t, e in enumerate(path)])
    n, k_e = gd.shape
    nan, nan_k = np.full(n, math.nan), np.full((n, k_e), math.nan)
    ep = {"emitter_gdop": gd, "emitter_error": nan_k, "emitter_track_error": nan_k, "emitter_h_error": nan_k,
          "emitter_v_error": nan_k, "decision_s": nan, "reward": nan, "cost": nan, "set_size": nan}
    ep |= {key: nan for key in VIOLATION_KEYS}
    _team_means(ep)
    return ep
