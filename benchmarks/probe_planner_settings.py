"""Does the screening planner gain from another horizon or more iterations? A short probe.

Run: ``python benchmarks/probe_planner_settings.py [--runs 4]``: mean GDOP and mean fix error (m)
of the default preset and three variants on the paper scenario, episodes seeded 0..runs-1.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from baselines.planner import PRESETS, ScreeningPlanner
from tdoa_env import ScenarioConfig, TdoaSwarmEnv

VARIANTS = [{}, {"horizon": 1}, {"horizon": 5}, {"max_iter": 80, "q": 12}]


def run(args: tuple[dict, int]) -> tuple[float, float]:
    kw, seed = args
    cfg = ScenarioConfig()
    pol = ScreeningPlanner(config=replace(PRESETS["default"], **kw))
    env = TdoaSwarmEnv(cfg, selection=pol.selection)
    env.reset(seed=seed)
    pol.reset(cfg, env.subset_table, np.random.default_rng([seed, 1]))
    g, e = [], []
    for _ in range(cfg.n_steps):
        _, _, _, _, info = env.step(pol.act(env.swarm_view())[0])
        g.append(info["gdop"])
        e.append(info["fix_error_m"])
    return float(np.mean(g)), float(np.mean(e))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    with ProcessPoolExecutor(args.workers) as ex:
        for kw in VARIANTS:
            res = np.array(list(ex.map(run, [(kw, s) for s in range(args.runs)])))
            print(f"{kw or 'default'}: mean GDOP {res[:, 0].mean():.0f} m, mean fix error {res[:, 1].mean():.0f} m")


if __name__ == "__main__":
    main()
