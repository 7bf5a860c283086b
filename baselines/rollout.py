"""The one rollout: episodes of one method flown as a batch (:func:`fly`), the harness's unit of
work (:func:`run_episode`, a batch of one), the validation log's and the imitation collector's."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tdoa_env import ScenarioConfig, ScenarioDistribution, StepOutput, TdoaSwarmEnv
from tdoa_env.envs.interface import (
    VIOLATION_INFO_KEYS,
    EpisodeBatch,
    action_width,
    check_env_action,
    check_scenario,
    check_selection,
    infos,
    rewards,
    split_action,
)

from .methods import LOWER_BOUND, MethodLike, make_policy, method_name
from .planner import reachable_lower_bound
from .policy import Policy

__all__ = ["VIOLATION_KEYS", "StepHook", "AfterHook", "fly", "run_episode", "lower_bound_episode"]

VIOLATION_KEYS = VIOLATION_INFO_KEYS
"""Per-step constraint counts of :func:`run_episode` (the env's infos of the same names)."""


StepHook = Callable[[int, EpisodeBatch, np.ndarray], np.ndarray]
"""``before(t, batch, action) -> flown``: sees step t's episodes and the policy's actions (B, M, A)
before the step and returns the actions flown (the imitation collector labels and mixes here)."""
AfterHook = Callable[[int, StepOutput], None]
"""``after(t, out)``: sees every step's :class:`~tdoa_env.core.sim.StepOutput` (B episodes)."""


def fly(
    method: MethodLike | Policy,
    cfg: ScenarioConfig | ScenarioDistribution,
    seeds: Sequence[int],
    record: bool = False,
    selection: str | None = None,
    policy_rng: np.random.Generator | None = None,
    before: StepHook | None = None,
    after: AfterHook | None = None,
) -> list[dict[str, Any]]:
    """Fly one whole episode per env seed of ``seeds`` at once, as one batch: the one rollout
    of the harness (:func:`run_episode` is its batch of one), the validation log of training
    and the imitation collector.

    The episodes run in one :class:`~tdoa_env.envs.interface.EpisodeBatch`, each drawing from its
    own generator (seeded as ``env.reset(seed=s)`` seeds it), so each equals its episode flown
    alone whenever the policy's actions for it do not depend on the others; ``policy.act`` is
    called once per step on the batch's view. The policy is reset once, with ``policy_rng``
    (default: ``np.random.default_rng([seeds[0], 1])``, the harness's for a batch of one): a
    randomised planner flown in a batch draws differently than alone. ``selection`` is the
    env's set choice (default: the policy's); with a selection other than ``"action"`` a
    policy's bids (a fourth action entry) are dropped. ``before`` / ``after`` see every step
    (:data:`StepHook`, :data:`AfterHook`).

    With a :class:`~tdoa_env.core.distribution.ScenarioDistribution` each episode draws its own
    scenario from its seed (as ``env.reset(seed=s)`` does) and flies alone, one after another.

    Returns one dict per episode, as :func:`run_episode` documents; ``decision_s`` is the step's
    decision time divided by the batch size."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must name at least one episode")
    policy = make_policy(method)
    scenario = check_scenario(cfg, sizes=True)
    if isinstance(scenario, ScenarioDistribution) and len(seeds) > 1:  # each episode draws its own scenario
        return [fly(policy, scenario, [s], record, selection, policy_rng, before, after)[0] for s in seeds]
    env_selection = check_selection(policy.selection if selection is None else selection)
    width = action_width(env_selection)
    b = len(seeds)
    batch = EpisodeBatch(scenario, b, env_selection)
    for i, s in enumerate(seeds):
        batch.seed(i, s)
    everyone = np.arange(b)
    batch.reset(everyone)
    cfg = batch.cfg  # the scenario (drawn from a distribution by the episode's seed)
    n, m = cfg.n_steps, cfg.n_uavs
    policy.reset(cfg, batch.table, np.random.default_rng([seeds[0], 1]) if policy_rng is None else policy_rng)
    keys = ("error", "track_error", "gdop", "decision_s", "h_error", "v_error", "reward", "cost",
            "set_size") + VIOLATION_KEYS
    out = [{key: np.empty(n) for key in keys} for _ in range(b)]
    assert batch.state is not None
    pos = [batch.state.uav_pos.copy()]
    emitter, selected, support = [batch.state.emitter_pos.copy()], [], []
    for t in range(n):
        t0 = time.perf_counter()
        action = np.asarray(policy.act(batch.view()))
        decision = (time.perf_counter() - t0) / b
        if before is not None:
            action = before(t, batch, action)
        elif width == 3 and action.shape[-1:] == (4,):
            action = action[..., :3]
        act = check_env_action(action, (b, m, width), env_selection, n_uavs=m)
        motion, scores = split_action(act, env_selection)
        step = batch.step(everyone, motion, scores)
        if after is not None:
            after(t, step)
        info = infos(cfg, batch.state, step)
        team = rewards(cfg, step, "accuracy").team
        for i, ep in enumerate(out):
            ep["decision_s"][t] = decision
            ep["reward"][t] = float(team[i])
            ep["cost"][t] = float(info["cost"][i])
            err = float(info["fix_error_m"][i])
            ep["error"][t] = err if math.isfinite(err) else np.nan
            miss = info["fix"][i] - info["emitter_true"][i]
            ep["h_error"][t] = math.hypot(miss[0], miss[1]) if math.isfinite(err) else np.nan
            ep["v_error"][t] = abs(miss[2]) if math.isfinite(err) else np.nan
            ep["track_error"][t] = float(info["track_error_m"][i])
            ep["gdop"][t] = float(info["gdop"][i])
            ep["set_size"][t] = info["set_size"][i]
            for key in VIOLATION_KEYS:
                ep[key][t] = info[key][i]
        if record:
            pos.append(batch.state.uav_pos.copy())
            emitter.append(batch.state.emitter_pos.copy())
            selected.append(np.array(step.selected))
            support.append(np.array(step.support))
    if record:
        for i, ep in enumerate(out):
            ep.update(uav_pos=np.array([p[i] for p in pos]), emitter=np.array([e[i] for e in emitter]),
                      selected=np.array([s[i] for s in selected]), support=np.array([s[i] for s in support]))
    return out


def run_episode(method: MethodLike | Policy, cfg: ScenarioConfig | ScenarioDistribution, seed: int,
                record: bool = False) -> dict[str, Any]:
    """Fly one episode of ``method`` (a name or a :class:`~baselines.policy.Policy`) with env
    seed ``seed``: every method through this one loop (:func:`fly`, a batch of one),
    ``policy.act(view)`` on what the swarm knows.

    Returns per-step arrays: ``error`` (fix error, m; NaN where no fix), ``track_error`` (m),
    ``gdop`` (m), ``decision_s``, the fix error's horizontal and vertical parts ``h_error`` and
    ``v_error`` (m; NaN where no fix), ``reward`` (the accuracy term, the v1 ids' team reward,
    ``reward="accuracy"`` of :func:`tdoa_env.envs.interface.rewards`), ``cost`` (the step's
    ``info["cost"]``), ``set_size`` (the receivers that measured), and the UAVs violating each
    constraint after the step,
    ``violations_comm``, ``violations_separation``, ``violations_no_fly`` (counts); with
    ``record`` also ``uav_pos`` (T + 1, M, 3), ``emitter``
    (T + 1, 3), ``selected`` (T, k) and ``support`` (T, E; -1 pads) for the trajectory plot.
    A scenario of several emitters flies :func:`~baselines.emitters.fly_emitters` (its methods
    are :data:`~baselines.emitters.EMITTER_METHODS`; the same keys, team-wide, and per emitter).
    """
    if cfg.space_config.n_emitters > 1:  # the several-emitter envs (docs/emitters.md); a distribution's draw
        from .emitters import fly_emitters

        return fly_emitters(method, cfg.for_seed(seed), [seed], record=record)[0]
    return fly(method, cfg, [seed], record=record)[0]


def lower_bound_episode(cfg: ScenarioConfig | ScenarioDistribution, seed: int) -> dict[str, Any]:
    """The per-step reachable-set bound for the start of episode ``seed`` (GDOP only, m).

    The emitter's path is the simulation's own (its motion does not depend on the UAVs):
    episode ``seed`` flown with zero actions, its ``emitter_true`` read step by step (of a
    distribution: the scenario the episode draws, whose path is the episode's). With several
    emitters, :func:`~baselines.emitters.emitter_lower_bound_episode`."""
    cfg = cfg.for_seed(seed)
    if cfg.n_emitters > 1:
        from .emitters import emitter_lower_bound_episode

        return emitter_lower_bound_episode(cfg, seed)
    env = TdoaSwarmEnv(cfg)
    env.reset(seed=seed)
    start = env.swarm_view().uav_pos[0]
    hold = np.zeros((cfg.n_uavs, 3))
    emitter = [env.step(hold)[4]["emitter_true"] for _ in range(cfg.n_steps)]
    rng = np.random.default_rng([seed, 2])
    gd = np.array([reachable_lower_bound(cfg, start, e, t + 1, rng) for t, e in enumerate(emitter)])
    nan = np.full(cfg.n_steps, np.nan)
    return {"error": nan, "track_error": nan, "gdop": gd, "decision_s": nan, "h_error": nan, "v_error": nan,
            "reward": nan, "cost": nan, "set_size": nan} | {key: nan for key in VIOLATION_KEYS}


def _task(args: tuple[MethodLike, ScenarioConfig, int, bool]) -> tuple[str, int, dict[str, Any]]:
    method, cfg, seed, record = args
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    if method == LOWER_BOUND:
        return LOWER_BOUND, seed, lower_bound_episode(cfg, seed)
    return method_name(method), seed, run_episode(method, cfg, seed, record)
