"""Single-channel allocation of several emitters' sets: the exact search against the greedy one.

Run: ``python benchmarks/bench_allocation.py [--trials 30]``. On random geometries of the paper's
kind (UAVs in the start box, K ground emitters 50-250 km ahead, their positions given), prints
per (M, K): the greedy allocation's gap to the exact one (the ratio of their geometric-mean GDOPs
for the "mean" objective, of the worst GDOPs for "worst"; 1.0 = equal), how often the exact one
is proven optimal, and the wall times (median; the exact one's largest too; this machine, one process).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from tdoa_env import ScenarioConfig
from tdoa_env.core import allocate_sets


def geometry(rng: np.random.Generator, m: int, k_e: int) -> tuple[np.ndarray, np.ndarray]:
    pos = np.column_stack([rng.uniform(0, 20e3, m), rng.uniform(0, 100e3, m), rng.uniform(2000, 6000, m)])
    em = np.column_stack([rng.uniform(-60e3, 80e3, k_e), rng.uniform(150e3, 250e3, k_e), np.zeros(k_e)])
    return pos, em


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    args = parser.parse_args()
    print(f"{'M':>4} {'K':>2} {'objective':>9} | greedy/exact gap: median  max | exact proven | "
          f"exact time: median  max | greedy: median")
    for m, k_e in ((12, 2), (12, 3), (20, 2), (20, 3), (40, 3)):
        cfg = ScenarioConfig(n_uavs=m)
        for objective in ("mean", "worst"):
            rng = np.random.default_rng(m * 10 + k_e)
            gaps, proven, t_exact, t_greedy = [], 0, [], []
            for _ in range(args.trials):
                pos, em = geometry(rng, m, k_e)
                t0 = time.perf_counter()
                ex = allocate_sets(cfg, pos, em, objective=objective)
                t1 = time.perf_counter()
                gr = allocate_sets(cfg, pos, em, objective=objective, method="greedy")
                t2 = time.perf_counter()
                t_exact.append(t1 - t0)
                t_greedy.append(t2 - t1)
                proven += bool(ex.optimal)
                d = float(gr.value - ex.value)
                gaps.append(10 ** d if objective == "mean" else float(gr.value / ex.value))
            print(f"{m:>4} {k_e:>2} {objective:>9} | {statistics.median(gaps):20.4f} {max(gaps):5.3f} | "
                  f"{proven:>5}/{args.trials:<6} | {statistics.median(t_exact) * 1e3:15.0f} ms "
                  f"{max(t_exact) * 1e3:5.0f} ms | "
                  f"{statistics.median(t_greedy) * 1e3:11.0f} ms")


if __name__ == "__main__":
    main()
