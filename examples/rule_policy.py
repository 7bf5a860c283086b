"""Your algorithm's row: a hand-written rule on the local observation, scored by the benchmark.

    python examples/rule_policy.py --task paper --runs 5      # score it here (Python API)
    tdoa-swarm benchmark --variants paper,relay --methods none --learned none \\
        --policy rule-local=examples.rule_policy:make_policy --out results/mine   # a row in the table

Any policy enters the benchmark the same way: a factory that returns a
:class:`baselines.Policy`. The easiest for a learner or a rule of your own is
:class:`baselines.ObservationPolicy`: a function from one episode's per-agent observations
(an (M, P) array, row i what the PettingZoo env gives agent ``uav_i``) to actions (an (M, 3)
array: speed, heading and climb-rate changes in [-1, 1]); ``dict_form=True`` takes and returns
PettingZoo's dicts instead. The benchmark flies it on the tasks' fixed episodes, reports its
return (the summed accuracy term, the v1 reward: what a PettingZoo agent's return is on a v1
id) and its cost (``info["cost"]`` summed over the episode) and scores it against the shipped
constants; a row whose mean cost exceeds the task's budget (0) is marked infeasible.

The rule here reads the local observation (``tdoa_env.envs.interface.local_features``):
members of the localisation set (index 3) turn towards the emitter estimate (the unit vector
at 4..6, in the UAV's own frame) at full speed and spread in altitude (climbing if above the
middle of the altitude band, index 0 > 0, descending below it); every other UAV slows down,
and any UAV with a valid neighbour (16 + 7 n + 6) nearer than about 1.5 km turns away from it.
It keeps no relays, so where the members leave the network (``relay``) it is infeasible.
"""

from __future__ import annotations

import argparse

import numpy as np

from baselines import ObservationPolicy
from tdoa_env.envs.interface import LOCAL_NEIGHBOURS

TURN = np.pi / 2  # the paper's dtheta_max: a heading command of 1 turns this far in one step


def rule(obs: np.ndarray) -> np.ndarray:
    """(M, 58) local observations -> (M, 3) actions."""
    member = obs[:, 3] > 0.5
    ux, uy = obs[:, 4], obs[:, 5]
    to_estimate = np.arctan2(uy, ux)  # bearing of the estimate relative to the heading
    act = np.zeros((len(obs), 3))
    act[:, 0] = np.where(member, 1.0, -1.0)
    act[:, 1] = np.where(member, np.clip(to_estimate / TURN, -1.0, 1.0), 0.0)
    act[:, 2] = np.where(member, np.where(obs[:, 0] > 0, 1.0, -1.0), 0.0)
    for n in range(LOCAL_NEIGHBOURS):
        block = obs[:, 16 + 7 * n: 16 + 7 * n + 7]
        close = (block[:, 6] > 0.5) & (np.abs(block[:, 0]) + np.abs(block[:, 1]) < 0.3)  # symlog units: ~1.5 km
        away = np.arctan2(-block[:, 1], -block[:, 0])
        act[close, 1] = np.clip(away[close] / TURN, -1.0, 1.0)
        act[close, 0] = 1.0
    return act


def make_policy() -> ObservationPolicy:
    """The factory ``tdoa-swarm benchmark --policy NAME=examples.rule_policy:make_policy`` calls."""
    return ObservationPolicy(rule, observation="local", selection="best", name="rule-local")


def main(argv: list[str] | None = None) -> int:
    from baselines.scoring import evaluate

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="paper", help="a v1 task's short name (default paper)")
    p.add_argument("--runs", type=int, default=5, help="episodes, from env seed 10000 (default 5)")
    args = p.parse_args(argv)
    res = evaluate(make_policy(), args.task, runs=args.runs)
    print(f"{args.task}: return {res['mean_return']:.2f}, cost {res['mean_cost']:.2f} per episode, "
          f"{'feasible' if res['feasible'] else 'infeasible'}, normalised score {res['normalised_score']:.2f}, "
          f"mean fix error {res['mean_error_m']:.0f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
