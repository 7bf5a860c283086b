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
constants; a row whose mean cost exceeds the task's budget (1 UAV-step per episode) is marked
infeasible.

The rule here reads the local observation (``tdoa_env.envs.interface.local_features``): every
UAV slows to a stop, and the members of the localisation set (index 3) spread in altitude, those
that see the emitter estimate on their left (the unit vector at 4..6, in the UAV's own frame)
climbing, the others descending (a set at one altitude is nearly coplanar: its vertical error
is huge); a UAV with a valid neighbour (16 + 7 n + 6) nearer than about 1.5 km turns away from
it at full speed. Ten lines, no training: it beats random on the paper's task (0.15 +- 0.03
over the benchmark's 50 episodes) and stays far below the reference, whose members fly down
the GDOP gradient.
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
    left = obs[:, 5] >= 0  # the estimate lies to the UAV's left (its unit vector's y in the own frame)
    act = np.zeros((len(obs), 3))
    act[:, 0] = -1.0  # slow down: the start box already surrounds the emitter's approach
    act[:, 2] = np.where(member, np.where(left, 1.0, -1.0), 0.0)  # members spread in altitude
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
