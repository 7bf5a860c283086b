"""One episode of one method, the harness's unit of work: every method through the same loop."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from tdoa_env import ScenarioConfig, TdoaSwarmEnv

from .methods import LOWER_BOUND, make_policy
from .planner import reachable_lower_bound
from .policy import Policy

__all__ = ["VIOLATION_KEYS", "run_episode", "lower_bound_episode"]

VIOLATION_KEYS = ("violations_comm", "violations_separation", "violations_no_fly")
"""Per-step constraint counts of :func:`run_episode` (the env's infos of the same names)."""


def run_episode(method: str | Policy, cfg: ScenarioConfig, seed: int, record: bool = False) -> dict[str, Any]:
    """Fly one episode of ``method`` (a name or a :class:`~baselines.policy.Policy`) with env
    seed ``seed``: every method through this one loop, ``policy.act(view)`` on what the swarm
    knows.

    Returns per-step arrays: ``error`` (fix error, m; NaN where no fix), ``track_error`` (m),
    ``gdop`` (m), ``decision_s``, the fix error's horizontal and vertical parts ``h_error`` and
    ``v_error`` (m; NaN where no fix), ``reward`` (the accuracy term, the v1 ids' team reward,
    ``reward="accuracy"`` of :func:`tdoa_env.envs.interface.rewards`), ``cost`` (the step's
    ``info["cost"]``), and the UAVs violating each constraint after the step,
    ``violations_comm``, ``violations_separation``, ``violations_no_fly`` (counts); with
    ``record`` also ``uav_pos`` (T + 1, M, 3), ``emitter``
    (T + 1, 3), ``selected`` (T, k) for the trajectory plot.
    """
    policy = make_policy(method)
    env = TdoaSwarmEnv(cfg, selection=policy.selection, reward="accuracy")
    obs, info = env.reset(seed=seed)
    policy.reset(cfg, env.subset_table, np.random.default_rng([seed, 1]))
    n = cfg.n_steps
    out = {key: np.empty(n) for key in ("error", "track_error", "gdop", "decision_s", "h_error", "v_error", "reward",
                                        "cost") + VIOLATION_KEYS}
    pos, emitter, selected = [env.swarm_view().uav_pos[0]], [info["emitter_true"]], []
    for t in range(n):
        t0 = time.perf_counter()
        action = policy.act(env.swarm_view())[0]
        out["decision_s"][t] = time.perf_counter() - t0
        obs, reward, _, _, info = env.step(action)
        out["reward"][t] = reward
        out["cost"][t] = info["cost"]
        err = info["fix_error_m"]
        out["error"][t] = err if math.isfinite(err) else np.nan
        miss = info["fix"] - info["emitter_true"]
        out["h_error"][t] = math.hypot(miss[0], miss[1]) if math.isfinite(err) else np.nan
        out["v_error"][t] = abs(miss[2]) if math.isfinite(err) else np.nan
        out["track_error"][t] = info["track_error_m"]
        out["gdop"][t] = info["gdop"]
        for key in VIOLATION_KEYS:
            out[key][t] = info[key]
        if record:
            pos.append(env.swarm_view().uav_pos[0])
            emitter.append(info["emitter_true"])
            selected.append(info["selected"])
    if record:
        out.update(uav_pos=np.array(pos), emitter=np.array(emitter), selected=np.array(selected))
    return out


def lower_bound_episode(cfg: ScenarioConfig, seed: int) -> dict[str, Any]:
    """The per-step reachable-set bound for the start of episode ``seed`` (GDOP only, m).

    The emitter's path is the simulation's own (its motion does not depend on the UAVs):
    episode ``seed`` flown with zero actions, its ``emitter_true`` read step by step."""
    env = TdoaSwarmEnv(cfg)
    env.reset(seed=seed)
    start = env.swarm_view().uav_pos[0]
    hold = np.zeros((cfg.n_uavs, 3))
    emitter = [env.step(hold)[4]["emitter_true"] for _ in range(cfg.n_steps)]
    rng = np.random.default_rng([seed, 2])
    gd = np.array([reachable_lower_bound(cfg, start, e, t + 1, rng) for t, e in enumerate(emitter)])
    nan = np.full(cfg.n_steps, np.nan)
    return {"error": nan, "track_error": nan, "gdop": gd, "decision_s": nan, "h_error": nan, "v_error": nan,
            "reward": nan, "cost": nan} | {key: nan for key in VIOLATION_KEYS}


def _task(args: tuple[str, ScenarioConfig, int, bool]) -> tuple[str, int, dict[str, Any]]:
    method, cfg, seed, record = args
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    if method == LOWER_BOUND:
        return method, seed, lower_bound_episode(cfg, seed)
    return method, seed, run_episode(method, cfg, seed, record)
