"""The reward and the costs: one formula for the team and for each agent, every front-end's."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core import (
    MultiOutput,
    ScenarioConfig,
    StepOutput,
    SwarmState,
    check_bid_credit,
    flipped_bid_gdop,
    held_course_gdop,
)

__all__ = ["REWARDS", "COST_KEYS", "REWARD_FLOOR", "check_reward", "Rewards", "gdop_reward", "costs", "penalties",
           "rewards", "CREDITS", "check_credit", "credited_rewards", "difference_rewards", "bid_rewards",
           "emitter_accuracy", "emitter_rewards"]

REWARDS = ("penalised", "accuracy")
"""The envs' ``reward`` choices. ``"accuracy"`` (the v1 ids): the reward is the accuracy term
:func:`gdop_reward` alone and the constraints are costs beside it, ``info["cost"]`` (a
constrained MDP, in the convention of Safety-Gymnasium's Gymnasium bridge). ``"penalised"``
(the v0 ids, and the classes' default): the accuracy term minus the same costs, one reward for
algorithms that cannot use costs; the weights are the scenario's ``penalty_*`` fields."""
COST_KEYS = ("separation", "comm", "no_fly")
"""The constraints that cost, in the order of :func:`costs`' weights (``penalty_separation``,
``penalty_comm``, ``penalty_no_fly``) and of the ``violations_*`` infos."""
CREDITS = ("shared", "difference", "bids")
"""The per-agent learning signal (the envs' and trainers' ``credit``): ``"shared"``, every agent
gets the team's accuracy term; ``"difference"``, each agent gets the difference reward
(:func:`difference_rewards`): the accuracy term minus what it would have been had this UAV held
its course; ``"bids"`` (with the bids' set choice, ``selection="action"``), each agent gets the
team's term plus its bid credit (:func:`bid_rewards`): the term minus what it would have been
had the agent's bid flipped its membership of the set. The team reward is the task's in all."""
REWARD_FLOOR = -6.0
"""Reward of a degenerate set (GDOP = inf): six decades of unitless GDOP."""


def check_credit(credit: str, selection: str | None = None, scenario: Any = None) -> str:
    """``credit`` if it is one of :data:`CREDITS`, else ``ValueError``; ``"bids"`` only with the
    env's ``selection`` ``"action"`` and a ``scenario`` (config or distribution) the bid credit
    covers (:func:`~tdoa_env.core.sim.check_bid_credit`), where given."""
    if credit not in CREDITS:
        raise ValueError(f"credit must be one of {CREDITS}, got {credit!r}")
    if credit == "bids" and selection is not None and selection != "action":
        raise ValueError(f"credit='bids' credits each agent's bid for the set: it needs selection='action', got "
                         f"selection={selection!r}")
    if credit == "bids" and scenario is not None:
        check_bid_credit(scenario)
    return credit


def credited_rewards(cfg: ScenarioConfig, out: StepOutput, reward: str, credit: str, before: SwarmState,
                     after: SwarmState, scores: np.ndarray | None, compiled: bool = False) -> Rewards:
    """:func:`rewards` of a step with ``credit``'s counterfactual: ``"difference"`` the held
    course (:func:`~tdoa_env.core.sim.held_course_gdop` from ``before`` to ``after``), ``"bids"``
    the flipped bids (:func:`~tdoa_env.core.sim.flipped_bid_gdop` of ``scores`` (B, M), the
    step's bids), ``"shared"`` none. Every front-end's per-agent rewards (``compiled`` as
    :func:`rewards`')."""
    if credit == "difference":
        return rewards(cfg, out, reward, held=held_course_gdop(cfg, before, after), compiled=compiled)
    if credit == "bids":
        if scores is None:
            raise ValueError("credit='bids' needs the step's bids (selection='action')")
        return rewards(cfg, out, reward, flipped=flipped_bid_gdop(cfg, after, scores), compiled=compiled)
    return rewards(cfg, out, reward, compiled=compiled)


def difference_rewards(cfg: ScenarioConfig, out: StepOutput, held: np.ndarray) -> np.ndarray:
    """(B, M) each agent's difference reward: the step's accuracy term (:func:`gdop_reward` of
    ``out.gdop``) minus the term of ``held`` (B, M), the set's GDOP had the agent held its course
    (:func:`~tdoa_env.core.sim.held_course_gdop`). 0 for a UAV outside the set, whose motion this
    step's accuracy does not see; positive where the agent's own move improved the set. The
    receivers' price is the same on both sides and cancels."""
    return _gain_over(cfg, out, held)


def _gain_over(cfg: ScenarioConfig, out: StepOutput, counterfactual: np.ndarray) -> np.ndarray:
    """(B, M) the step's accuracy term minus the term of each agent's ``counterfactual`` GDOP
    (B, M): the one formula of the per-agent credits."""
    return gdop_reward(cfg, out.gdop)[:, None] - gdop_reward(cfg, counterfactual)


def bid_rewards(cfg: ScenarioConfig, out: StepOutput, flipped: np.ndarray) -> np.ndarray:
    """(B, M) each agent's bid credit: the step's accuracy term (:func:`gdop_reward` of
    ``out.gdop``) minus the term of ``flipped`` (B, M), the GDOP of the set its bids would have
    chosen had this agent's membership flipped (:func:`~tdoa_env.core.sim.flipped_bid_gdop`).
    Positive where the agent's bid put it where the set is better for it: in the set if it
    helps, out of it if taking the lowest bidder's place would have hurt."""
    return _gain_over(cfg, out, flipped)


def check_reward(reward: str) -> str:
    """``reward`` if it is one of :data:`REWARDS`, else ``ValueError``."""
    if reward not in REWARDS:
        raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
    return reward


@dataclass(frozen=True)
class Rewards:
    """team: (B,) the centralised reward; agents: (B, M) each agent's (PettingZoo, SB3 sharing);
    cost: (B,) the step's team cost; agent_costs: (B, M) each agent's own cost (:func:`costs`)."""

    team: np.ndarray
    agents: np.ndarray
    cost: np.ndarray
    agent_costs: np.ndarray


def gdop_reward(cfg: ScenarioConfig, gdop_m: np.ndarray) -> np.ndarray:
    """The shared accuracy term: -log10(GDOP / sigma_eff), minus decades of unitless GDOP.

    The free-placement optimum (GDOP 1.5 sigma) scores -0.18, the paper's start (~70) -1.85 (both
    for the unconstrained 3-D GDOP; with the scenario's altitude_constraint the GDOP, and so the
    score, is the constrained one, higher at the same geometry); a
    degenerate set scores :data:`REWARD_FLOOR`. Maximising its discounted sum minimises the
    discounted sum of log-GDOP, the scale-free form of the paper's objective (eq 32)."""
    with np.errstate(divide="ignore"):
        r = -np.log10(np.asarray(gdop_m) / cfg.sigma_eff)
    return np.maximum(np.where(np.isfinite(r), r, REWARD_FLOOR), REWARD_FLOOR)


def costs(cfg: ScenarioConfig, out: StepOutput) -> np.ndarray:
    """(B, M) each UAV's cost of a step: the scenario's weight (``penalty_separation``,
    ``penalty_comm``, ``penalty_no_fly``; 1 each by default, so that a cost counts UAV-steps) for
    every constraint of :data:`COST_KEYS` it violates after the step."""
    v = out.violations
    return (cfg.penalty_separation * v["separation"] + cfg.penalty_comm * v["comm"]
            + cfg.penalty_no_fly * v["no_fly"])


penalties = costs
"""The same per-UAV weights: what ``reward="penalised"`` subtracts (the name of the v0 docs)."""


def rewards(cfg: ScenarioConfig, out: StepOutput, reward: str = "penalised", held: np.ndarray | None = None,
            flipped: np.ndarray | None = None, compiled: bool = False) -> Rewards:
    """The rewards and costs of a step. ``reward="penalised"``: ``team`` = accuracy term minus
    every UAV's cost (the v0 central env's reward), ``agents`` = accuracy term minus the agent's
    own cost; ``reward="accuracy"``: both are the accuracy term alone (the v1 ids). ``cost`` and
    ``agent_costs`` are the same in both. With ``n_select_max`` and a ``receiver_cost``, the
    accuracy term pays ``receiver_cost`` for every receiver beyond ``n_select`` (the price the
    set-size choice weighs, docs/errors.md), down to :data:`REWARD_FLOOR`. With ``held`` (B, M)
    (``credit="difference"``, :func:`~tdoa_env.core.sim.held_course_gdop`), ``agents``' accuracy
    term is each agent's :func:`difference_rewards` instead of the shared one; with ``flipped``
    (B, M) (``credit="bids"``, :func:`~tdoa_env.core.sim.flipped_bid_gdop`), the shared term
    plus each agent's :func:`bid_rewards`; ``team`` is unchanged. ``compiled``: the accuracy
    term and the costs by one compiled call (:func:`~tdoa_env.envs._compiled.reward_terms`; the
    envs' ``compiled=True``) where ``out``'s GDOP is float64 and its flags bool and C-ordered,
    as the step makes them: the same bits, tested (``log10`` is the C library's in numpy and
    numba on this CPU; a numpy whose SIMD ``log10`` rounds otherwise, as on some AVX-512 hosts,
    would differ in the last bit, and the test would say so)."""
    shared, per_uav = _terms(cfg, out, compiled)
    if cfg.receiver_cost:  # the price of the support receivers (n_select_max): decades per receiver
        shared = np.maximum(shared - cfg.receiver_cost * (out.set_size - cfg.n_select), REWARD_FLOOR)
    team_cost = per_uav.sum(-1)
    if held is not None:
        own = difference_rewards(cfg, out, held)
    else:
        own = np.repeat(shared[:, None], per_uav.shape[-1], -1)
        if flipped is not None:
            own = own + bid_rewards(cfg, out, flipped)
    if check_reward(reward) == "accuracy":
        return Rewards(team=shared, agents=own, cost=team_cost, agent_costs=per_uav)
    return Rewards(team=shared - team_cost, agents=own - per_uav, cost=team_cost, agent_costs=per_uav)


def _terms(cfg: ScenarioConfig, out: StepOutput, compiled: bool) -> tuple[np.ndarray, np.ndarray]:
    """:func:`gdop_reward` of the step and its :func:`costs`, by the compiled kernel with
    ``compiled`` where the arrays are its types (float64 GDOP, C-ordered bool flags of one
    (B, M) shape: numpy's costs of Fortran-ordered flags keep that order, and their sum adds in
    another)."""
    v = out.violations
    gdop = out.gdop
    par = cfg.derived("reward_terms", _reward_params) if compiled else None
    if par is not None and gdop.dtype == np.float64 and gdop.ndim == 1 and all(
            v[key].dtype == np.bool_ and v[key].shape == (gdop.shape[0], v["separation"].shape[-1])
            and v[key].flags.c_contiguous for key in COST_KEYS):  # numpy's costs keep another layout
        from . import _compiled  # numba, loaded on first use

        return _compiled.reward_terms(gdop, v["separation"], v["comm"], v["no_fly"], par)
    return gdop_reward(cfg, gdop), costs(cfg, out)


def _reward_params(cfg: ScenarioConfig) -> np.ndarray | None:
    """The scalars of :func:`~tdoa_env.envs._compiled.reward_terms` (built once per config), or
    None where a weight is not a float (an int weight gives numpy's costs another dtype)."""
    weights = (cfg.penalty_separation, cfg.penalty_comm, cfg.penalty_no_fly)
    if not all(isinstance(w, float) for w in weights):
        return None
    return np.array([cfg.sigma_eff, REWARD_FLOOR, *weights], dtype=np.float64)


def emitter_accuracy(cfg: ScenarioConfig, out: MultiOutput) -> np.ndarray:
    """(B, K) each emitter's accuracy term (:func:`rewards` of its one-emitter scenario, the
    ``"accuracy"`` team reward: :func:`gdop_reward` of its set's GDOP)."""
    return np.stack([rewards(c, o, "accuracy").team for c, o in zip(cfg.emitter_configs, out.emitters, strict=True)],
                    axis=-1)


def emitter_rewards(cfg: ScenarioConfig, out: MultiOutput, reward: str = "penalised") -> Rewards:
    """The rewards and costs of a step of K emitters. The team's accuracy term is the scenario's
    ``team_objective`` over the emitters' (:func:`emitter_accuracy`): their mean (``"mean"``: a
    ratio measure, halving any emitter's GDOP is worth the same) or the worst (``"worst"``: the
    emitter located worst sets the team's accuracy). ``reward`` as :func:`rewards`': the costs
    are the swarm's (the same UAVs serve every emitter), every agent gets the team's term (minus
    its own cost with ``"penalised"``). With K = 1, :func:`rewards` itself."""
    if cfg.n_emitters == 1:
        return rewards(cfg, out.emitters[0], reward)
    acc = emitter_accuracy(cfg, out)
    team_acc = acc.mean(-1) if cfg.team_objective == "mean" else acc.min(-1)
    per_uav = costs(cfg, out.emitters[0])
    team_cost = per_uav.sum(-1)
    shared = np.repeat(team_acc[:, None], per_uav.shape[-1], -1)
    if check_reward(reward) == "accuracy":
        return Rewards(team=team_acc, agents=shared, cost=team_cost, agent_costs=per_uav)
    return Rewards(team=team_acc - team_cost, agents=shared - per_uav, cost=team_cost, agent_costs=per_uav)
