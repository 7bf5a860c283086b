"""Behaviour cloning and DAgger on stable-baselines3's policy classes.

The ``imitation`` library (1.0.1) pins gymnasium~=0.29 and SB3~=2.2.1, so it cannot serve this
stack; the little needed is here. The learner is an SB3 ``ActorCriticPolicy`` (PPO's
``MlpPolicy``), so the result is a PPO ``model.zip`` that ``evaluate`` loads and that
``train --algo ppo --init-from`` fine-tunes.

- The expert is any harness method that flies with the env's re-selection of the best set
  (``selection`` "best", or "action", of which the motion part is taken): ``greedy-gradient``,
  ``substitute``, ``screening``, ``screening+``, ``model:PATH``... Methods that keep a fixed set
  cannot label states of an env that re-selects. An "action" expert (the screening planners)
  plans its motion for the set it scores; the learner's env flies the best set at the estimate
  instead (mostly the same set), so what is imitated is the expert's motion under best-set
  selection, not exactly its row of the harness tables.
- Data: episodes flown in waves of ``n_copies`` by the harness's batched rollout
  (:func:`baselines.rollout.fly`, selection "best"), each step labelled with the expert's action on what the swarm knows
  (``policy.act(view)``), as rows of the learner's observation: one row per copy (central) or
  per UAV (parallel, parameter sharing).
- Bids (the learner's env has ``selection="action"``, as the partially observed task): each
  label also carries the expert's bid for the set, graded from the step's ranking so that the
  k highest bids are the set the expert's "best" selection takes (:func:`bid_targets`), and the
  episodes fly on the flown bids: decentralised set choice learned as the imitation of the
  centralised best set.
- BC: one round of expert-flown episodes. DAgger: ``rounds`` rounds; in round i a copy's step is
  flown by the expert with probability beta_i = 1 - i / (rounds - 1) (1 in the first round, 0 in
  the last), else by the current learner, and every state is labelled by the expert; the
  learner is refitted on everything gathered so far after each round (Ross et al., 2011).
- Fit: mean squared error between the policy's deterministic action (PPO's Gaussian mean) and
  the expert's, Adam, minibatches; the value head is fitted at the same time to the discounted
  returns of the flown trajectories (the reward the RL run will see, ``gamma`` of the run;
  expert-flown in the first round, mixed with the learner's later; cut at the mission end,
  where PPO bootstraps, so the last ~1 / (1 - gamma) steps' targets are low), a warm start for
  the critic of a PPO fine-tuning rather than an untrained one. The Gaussian's log
  std is then set to ``log_std_init`` (default -1: std 0.37, exploration around the expert's
  mostly saturated actions, not the unit noise that buries them).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines import harness
from baselines.rollout import fly
from tdoa_env import ScenarioConfig, ScenarioDistribution
from tdoa_env.core import SubsetTable, SwarmView, kf_predict, scenario_best_subsets, uav_step
from tdoa_env.envs import interface as api

from .policy import as_method

__all__ = ["check_expert", "Demonstrations", "bid_targets", "collect", "fit", "imitate"]

EXPERT_SELECTIONS = ("best", "action")
BID_POOL = 32
"""The sets ranked for the graded bid targets (:func:`bid_targets`)."""


def bid_targets(cfg: ScenarioConfig, table: SubsetTable, view: SwarmView, motion: np.ndarray,
                pool: int = BID_POOL) -> np.ndarray:
    """(B, M) bids in [-1, 1] for the swarms of ``view`` under ``motion`` (B, M, 3): the labels of
    decentralised set choice (``selection="action"``). The step's best sets are ranked as the
    env's ``"best"`` selection ranks them (the UAVs moved, the tracker predicted to the step, the
    scenario's GDOP at the prediction), the top P = min(``pool``, C(M, k)); UAV i bids
    1 - 2 r_i / P, r_i the rank (0 = best) of the best of those sets that holds it (P where none
    does). The best set's k members bid 1 and every other UAV less, so the env's bid selection
    (the k highest bids) chooses exactly the set ``"best"`` would, and a UAV of the runner-up sets
    bids more than one of no good set: a graded target, not a bare membership."""
    pos, *_ = uav_step(cfg, view.uav_pos, view.uav_speed, view.uav_heading, view.uav_climb, motion)
    mean, _ = kf_predict(view.track_mean, view.track_cov, cfg.dt, cfg.tracker.accel_std)
    b, m = pos.shape[:2]
    top = min(pool, math.comb(m, cfg.n_select))
    sets, _ = scenario_best_subsets(cfg, pos, mean[:, :3], top, table, view.step + 1)
    rank = np.full((b, m), top)
    for r in range(top - 1, -1, -1):  # the better sets overwrite
        np.put_along_axis(rank, sets[:, r], r, -1)
    return 1.0 - 2.0 * rank / top


def check_expert(name: Any, cfg: ScenarioConfig | None = None) -> str:
    """``name`` if it names a harness method that can label states of the learner's env (see the
    module doc), else ``ValueError`` saying which can."""
    def usable() -> str:  # only for the messages: building every method is not free
        return ", ".join(m for m, f in harness.METHODS.items() if f is not None and f().selection in EXPERT_SELECTIONS)

    if not isinstance(name, str) or not name:
        raise ValueError(f"--expert must name a method: one of {usable()} or model:PATH")
    try:
        method = as_method(name)
        harness.check_methods([method], cfg)
    except ValueError as exc:
        raise ValueError(f"--expert {name!r}: {exc}") from None
    if name == harness.LOWER_BOUND:
        raise ValueError(f"--expert {name!r} is a bound, not a policy; experts: {usable()} or model:PATH")
    policy = harness.make_policy(method)
    if policy.selection not in EXPERT_SELECTIONS:
        raise ValueError(f"--expert {name!r} keeps its set (selection {policy.selection!r}); the learner's env "
                         f"re-selects the best set every step, so it cannot be imitated there. Experts: "
                         f"{usable()} or model:PATH")
    return name


@dataclass
class Demonstrations:
    """Rows of (observation, expert action (A,), discounted return): the learner's training set."""

    obs: np.ndarray
    actions: np.ndarray
    returns: np.ndarray

    def __len__(self) -> int:
        return len(self.obs)

    def extend(self, other: Demonstrations) -> Demonstrations:
        if len(self) == 0:
            return other
        return Demonstrations(np.concatenate([self.obs, other.obs]), np.concatenate([self.actions, other.actions]),
                              np.concatenate([self.returns, other.returns]))


def _returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted reward-to-go along axis 0 (steps) of ``rewards`` (T, ...)."""
    out = np.zeros_like(rewards)
    run = np.zeros(rewards.shape[1:])
    for t in range(len(rewards) - 1, -1, -1):
        run = rewards[t] + gamma * run
        out[t] = run
    return out


def collect(
    expert: Any,
    cfg: ScenarioConfig | ScenarioDistribution,
    n_copies: int,
    waves: int,
    seed: int,
    observation: str,
    per_agent: bool,
    gamma: float,
    beta: float = 1.0,
    learner: Callable[[np.ndarray], np.ndarray] | None = None,
    bids: bool = False,
) -> tuple[Demonstrations, int]:
    """Fly ``waves`` waves of ``n_copies`` whole episodes (episode j of the call: env seed
    ``seed + j``) and label every state with the expert's action (``expert``: a harness method
    name or a :class:`~baselines.policy.Policy`, made once and reset at every wave). Each copy's step is flown by
    the expert with probability ``beta``, else by ``learner`` (obs rows -> action rows). Returns
    the demonstrations and the labelled env steps (``waves * n_copies * n_steps``).

    ``bids``: the learner also bids for the set (``selection="action"``): every label gets a
    fourth entry, the expert's bid (:func:`bid_targets`, the set the expert's "best" selection
    takes), and the episodes fly on the flown bids (the expert's, or the learner's own where the
    learner flies the step), so DAgger also visits the states its own set choice leads to."""
    layout = api.observation_layout(observation, per_agent)
    if cfg.varies("n_uavs") and not (per_agent and api.OBSERVATION_SPECS[observation].size_agnostic):
        raise ValueError("n_uavs: a distribution over the swarm size is imitated per agent (--env parallel) with a "
                         f"size-agnostic observation (relative or local), not observation={observation!r}"
                         + ("" if per_agent else " with one central controller"))
    obs_rows, act_rows, ret_rows = [], [], []
    policy = harness.make_policy(as_method(expert) if isinstance(expert, str) else expert)  # once; reset every wave
    for w in range(waves):
        seeds = [seed + w * n_copies + i for i in range(n_copies)]
        # a distribution's episodes each draw their own scenario (and swarm size): one at a time
        groups = [([s], [seed, w, j]) for j, s in enumerate(seeds)] if isinstance(cfg, ScenarioDistribution) else [
            (seeds, [seed, w])]
        for group, key in groups:
            obs_w, act_w, rew_w = _wave(policy, cfg, group, key, layout, per_agent, beta, learner, bids)
            obs_rows.append(np.stack(obs_w))
            act_rows.append(np.stack(act_w))
            ret_rows.append(_returns(np.stack(rew_w), gamma))
    cat = lambda xs: np.concatenate([x.reshape(-1, *x.shape[2:]) for x in xs])  # noqa: E731
    return Demonstrations(cat(obs_rows).astype(np.float32), cat(act_rows).astype(np.float32),
                          cat(ret_rows).astype(np.float32)), waves * n_copies * cfg.n_steps


def _wave(policy: Any, cfg: ScenarioConfig | ScenarioDistribution, seeds: list[int], key: list[int], layout: str,
          per_agent: bool, beta: float, learner: Callable[[np.ndarray], np.ndarray] | None, bids: bool = False
          ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """One wave of whole episodes (env seeds ``seeds``; one seed of a distribution) through the
    harness's rollout: per step the learner's observation rows, the expert's actions and the
    rewards (per agent or the team's)."""
    b = len(seeds)
    width = 4 if bids else 3
    mix = np.random.default_rng([*key, 2])
    obs_w: list[np.ndarray] = []
    act_w: list[np.ndarray] = []
    rew_w: list[np.ndarray] = []
    flown_cfg: list[ScenarioConfig] = []  # the episodes' scenario (a distribution's draw), seen at step 0

    def label(t: int, batch: api.EpisodeBatch, action: np.ndarray) -> np.ndarray:
        if t == 0:
            flown_cfg[:] = [batch.cfg]
        m = batch.cfg.n_uavs
        target = np.clip(np.asarray(action, dtype=np.float64)[..., :3], -1.0, 1.0)  # (B, M, 3)
        if bids:
            target = np.concatenate([target, bid_targets(batch.cfg, batch.table, batch.view(), target)[..., None]], -1)
        obs = batch.observe(layout)  # (B, D) | (B, M, D) | (B, M, R)
        rows = obs.reshape(b * m, *obs.shape[2:]) if per_agent else obs  # the learner's obs rows
        flown = target
        if beta < 1.0:
            assert learner is not None
            own = np.asarray(learner(rows), dtype=np.float64).reshape(b, m, width)
            use_expert = mix.random(b) < beta
            flown = np.where(use_expert[:, None, None], target, own)
        obs_w.append(rows)
        act_w.append(target.reshape(b * m, width) if per_agent else target.reshape(b, m * width))
        return flown

    def reward(t: int, out: Any) -> None:
        r = api.rewards(flown_cfg[0], out)
        rew_w.append(r.agents.reshape(-1) if per_agent else r.team)

    fly(policy, cfg, seeds, selection="action" if bids else "best", policy_rng=np.random.default_rng([*key, 1]),
        before=label, after=reward)
    return obs_w, act_w, rew_w


def fit(policy: Any, data: Demonstrations, epochs: int, batch_size: int, lr: float, seed: int,
        value_weight: float = 0.5) -> float:
    """Fit ``policy`` (an SB3 ``ActorCriticPolicy``) to ``data`` in place: MSE of its
    deterministic action against the expert's plus ``value_weight`` x MSE of its value against
    the discounted return (scaled by the returns' std), ``epochs`` passes in shuffled minibatches.
    Returns the last epoch's mean action loss."""
    import torch

    from .nets import deterministic_actions

    gen = np.random.default_rng([seed, 3])
    params = [p for name, p in policy.named_parameters() if name != "log_std"]
    opt = torch.optim.Adam(params, lr=lr)
    obs = torch.as_tensor(data.obs)
    act = torch.as_tensor(data.actions).reshape(len(data), -1)
    ret = torch.as_tensor(data.returns)
    scale = float(ret.std()) if len(ret) > 1 and float(ret.std()) > 0 else 1.0
    policy.set_training_mode(True)
    last = math.nan
    for _ in range(epochs):
        order = gen.permutation(len(data))
        total, count = 0.0, 0
        for start in range(0, len(order), batch_size):
            idx = torch.as_tensor(order[start:start + batch_size])
            pred = deterministic_actions(policy, obs[idx])
            loss_a = ((pred - act[idx]) ** 2).mean()
            values = policy.predict_values(obs[idx]).reshape(-1)
            loss_v = (((values - ret[idx]) / scale) ** 2).mean()
            loss = loss_a + value_weight * loss_v
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss_a.detach()) * len(idx)
            count += len(idx)
        last = total / max(count, 1)
    policy.set_training_mode(False)
    return last


def imitate(model: Any, cfg: Any, scen: ScenarioConfig | ScenarioDistribution, per_agent: bool,
            on_round: Callable[[int, int, float], None] | None = None) -> int:
    """Train ``model`` (a PPO model on the run's VecEnv) by BC (no ``rounds`` parameter: one round)
    or DAgger (its ``rounds``) on ``cfg.timesteps`` expert-labelled env steps, rounded up
    to whole waves of ``cfg.n_copies`` episodes per round. ``on_round(round, labelled steps so
    far, action loss)`` is called after every refit. Returns the labelled env steps."""
    import torch

    from .nets import set_standardizer

    rounds = int(cfg.get("rounds", 1))
    wave = cfg.n_copies * scen.n_steps
    waves = max(1, -(-cfg.timesteps // (rounds * wave)))
    if waves * rounds * wave != cfg.timesteps:
        print(f"labelling {waves * rounds * wave} env steps: {cfg.timesteps} rounded up to {rounds} round(s) of "
              f"{waves} whole wave(s) of {cfg.n_copies} episodes of {scen.n_steps} steps", file=sys.stderr)
    policy = model.policy

    def learner(rows: np.ndarray) -> np.ndarray:
        action, _ = policy.predict(rows, deterministic=True)
        return action

    data = Demonstrations(np.zeros((0,)), np.zeros((0,)), np.zeros((0,)))
    labelled = 0
    for r in range(rounds):
        beta = 1.0 if rounds == 1 else 1.0 - r / (rounds - 1)
        t0 = time.perf_counter()
        new, steps = collect(cfg.get("expert"), scen, cfg.n_copies, waves, cfg.seed + 1_000_000 * r, cfg.observation,
                             per_agent, cfg.gamma, beta, learner if beta < 1.0 else None, cfg.selection == "action")
        labelled += steps
        data = data.extend(new)
        if r == 0:
            with torch.no_grad():
                set_standardizer(policy, data.obs)
        t1 = time.perf_counter()
        loss = fit(policy, data, cfg.get("epochs"), cfg.batch_size, cfg.learning_rate, cfg.seed + r)
        print(f"round {r + 1}/{rounds}: beta {beta:.2f}, {len(data)} rows, labelled in {t1 - t0:.1f} s, "
              f"fitted in {time.perf_counter() - t1:.1f} s, action MSE {loss:.4f}", file=sys.stderr)
        if on_round is not None:
            on_round(r, labelled, loss)
    return labelled
