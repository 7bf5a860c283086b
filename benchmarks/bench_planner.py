"""Decision time of the screening planner: the default preset measured, the paper preset
extrapolated from timed iterations (its full budget takes far too long to run per step).

Run: ``python benchmarks/bench_planner.py``. Both presets are timed in this process on the same
episode state (the paper scenario after 12 steps of the default planner).

``--lower-bound`` times the reachable lower bound instead (``lower-bound``, the comparison's and
the reference constants' bound): seconds per step over two episodes of 30 steps, and the sum of
its values, which a change that keeps them leaves equal to the last digit.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import numpy as np

from baselines.planner import PRESETS, ScreeningPlanner
from tdoa_env import ScenarioConfig, TdoaSwarmEnv


def lower_bound(cfg: ScenarioConfig, name: str) -> None:
    from baselines.harness import lower_bound_episode

    for seed in (0, 1):
        t0 = time.perf_counter()
        gdop = lower_bound_episode(cfg, seed)["gdop"]
        wall = time.perf_counter() - t0
        print(f"lower bound on {name}, episode {seed}: {wall / cfg.n_steps * 1e3:.1f} ms per step "
              f"({cfg.n_steps} steps), sum of its GDOP {float(gdop.sum())!r} m")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=None,
                        help="the default preset only, on this scenario preset (one not tuned on)")
    parser.add_argument("--lower-bound", action="store_true",
                        help="time the reachable lower bound per step instead (two 30-step episodes)")
    args = parser.parse_args()
    cfg = ScenarioConfig() if args.scenario is None else ScenarioConfig.from_spec(args.scenario)
    if args.lower_bound:
        lower_bound(cfg.replace(duration=30 * cfg.dt), args.scenario or "paper")
        return
    env = TdoaSwarmEnv(cfg, selection="action")
    env.reset(seed=0)
    planner = ScreeningPlanner("default")
    planner.reset(cfg, env.subset_table, np.random.default_rng(0))
    times = []
    for _ in range(12):
        t0 = time.perf_counter()
        act = planner.act(env.swarm_view())[0]
        times.append(time.perf_counter() - t0)
        env.step(act)
    view = env.swarm_view()
    where = "" if args.scenario is None else f" on {args.scenario}"
    print(f"default preset{where}: median decision {statistics.median(times):.3f} s over 12 steps "
          f"(global searches at steps 0 and 10 included)")
    if args.scenario is not None:
        return

    paper = PRESETS["paper"]
    timed: dict[int, float] = {}
    for iters in (2, 4):
        probe = ScreeningPlanner(config=replace(paper, max_iter=iters, q=iters + 1))
        probe.reset(cfg, env.subset_table, np.random.default_rng(0))
        probe._kept = [list(planner._kept[0])]  # the same inherited solutions: a screening step
        t0 = time.perf_counter()
        probe.act(view)
        dt = time.perf_counter() - t0
        timed[iters] = dt
        print(f"paper preset capped at P = {iters}: {dt:.2f} s for one decision")
        if iters == 4:
            per_iter = (dt - timed[2]) / 2
            full = dt + per_iter * (paper.max_iter - iters)
            print(f"  -> about {per_iter:.3f} s per iteration over its {paper.k_candidates} sets; the full "
                  f"P = {paper.max_iter} would take about {full / 60:.0f} min per decision (extrapolated, "
                  f"not run); eq 41 stopping at the paper's 0.68 P would still be about {0.68 * full / 60:.0f} min")


if __name__ == "__main__":
    main()
