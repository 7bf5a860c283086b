"""Decision time of the several-emitter planners at M = 40 UAVs, K = 3 emitters.

Run: ``python benchmarks/bench_emitters.py [--steps 20] [--uavs 40]``. The scenario is
``three-emitters`` (and its multi-channel twin) flown by 40 UAVs. For each planner it flies
``--steps`` steps and times, per step: the planner's decision (one improved-PSO optimisation per
emitter's set, :class:`baselines.emitters.PerEmitter`), the sets' allocation (the env's step,
:func:`tdoa_env.core.allocate_sets` for single-channel receivers, the K best sets for
multi-channel ones) and their sum, the time from the swarm's knowledge to its sets and commands.
The baseline, timed in the same process: the one-emitter screening planner's decision (its own
set choice included) on the one-emitter scenario of the same 40 UAVs (``swarm40``).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from baselines.emitters import make_emitter_policy
from baselines.planner import ScreeningPlanner
from tdoa_env import ScenarioConfig, TdoaSwarmEnv
from tdoa_env.envs.interface import EmitterBatch


def one_emitter(m: int, steps: int) -> float:
    cfg = ScenarioConfig(n_uavs=m)
    env = TdoaSwarmEnv(cfg, selection="action")
    env.reset(seed=0)
    planner = ScreeningPlanner("default")
    planner.reset(cfg, env.subset_table, np.random.default_rng(0))
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        act = planner.act(env.swarm_view())[0]
        times.append(time.perf_counter() - t0)
        env.step(act)
    return statistics.median(times)


def several(cfg: ScenarioConfig, method: str, steps: int) -> tuple[float, float, float, float]:
    batch = EmitterBatch(cfg, 1)
    batch.seed(0, 0)
    batch.reset(np.array([0]))
    policy = make_emitter_policy(method)
    policy.reset(cfg, batch.table, np.random.default_rng([0, 1]))
    decide, allocate, total = [], [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        act = policy.act(batch.views())
        t1 = time.perf_counter()
        batch.step(np.array([0]), act)
        t2 = time.perf_counter()
        decide.append(t1 - t0)
        allocate.append(t2 - t1)
        total.append(t2 - t0)
    return (statistics.median(decide), statistics.median(allocate), statistics.median(total), max(total))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--uavs", type=int, default=40)
    args = parser.parse_args()
    base = one_emitter(args.uavs, args.steps)
    print(f"baseline: one emitter, screening, M = {args.uavs}: median decision {base:.3f} s over {args.steps} steps")
    print(f"{'scenario':>22} {'method':>11} | decision  step (allocation)  sum: median  max | sum / baseline")
    for preset in ("three-emitters", "three-emitters-multi"):
        cfg = ScenarioConfig.from_spec(preset).replace(n_uavs=args.uavs)
        for method in ("screening", "screening+"):
            d, a, t, worst = several(cfg, method, args.steps)
            print(f"{preset:>22} {method:>11} | {d:8.3f} s {a:8.3f} s {t:16.3f} s {worst:5.3f} s | {t / base:6.2f}")


if __name__ == "__main__":
    main()
