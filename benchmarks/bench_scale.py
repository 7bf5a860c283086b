"""Large swarms: time and peak memory of the set ranking, the env step and the planner at
M = 10 ... 200, each measured in a fresh process; and the screened selection's gap to the
exhaustive one at M = 20 ... 60.

Run: ``python benchmarks/bench_scale.py`` (a few minutes; ``--sizes 10,20,50`` for fewer).
Every row is a new Python process, so its peak RSS is that measurement's alone (the first row,
"imports", is a process that only imports the package and loads the compiled kernels).
Scenario: the paper's, with ``n_uavs`` = M (same start box, mission and noise).
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import median_time  # noqa: E402

MEASURES = ("imports", "best_subsets", "step best", "step screened", "step fixed", "planner decision")


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def child(measure: str, m: int) -> dict:
    """One measurement, in this (fresh) process."""
    from tdoa_env import ScenarioConfig, TdoaSwarmEnv, best_subsets

    cfg = ScenarioConfig(n_uavs=m)
    rng = np.random.default_rng(0)
    best_subsets(rng.uniform(0, 1e4, (6, 3)), np.zeros(3))  # load the compiled kernels
    repeats = 3 if m >= 150 else 10
    if measure == "imports":
        seconds = 0.0
    elif measure == "best_subsets":
        pos = np.c_[rng.uniform(0, 2e4, m), rng.uniform(0, 1e5, m), rng.uniform(500, 1e4, m)]
        x = np.asarray(cfg.emitter_waypoints[0])
        seconds = median_time(lambda: best_subsets(pos, x, sigma_toa=cfg.sigma_toa, sigma_pos=cfg.sigma_pos), repeats,
                              warmup=0)
    elif measure.startswith("step"):
        env = TdoaSwarmEnv(cfg, selection=measure.split()[1])
        env.reset(seed=0)
        acts = rng.uniform(-1, 1, (repeats,) + env.action_space.shape)
        it = iter(acts)
        seconds = median_time(lambda: env.step(next(it)), repeats, warmup=0)
    elif measure == "planner decision":
        from baselines.planner import ScreeningPlanner

        env = TdoaSwarmEnv(cfg, selection="action")
        env.reset(seed=0)
        planner = ScreeningPlanner()
        planner.reset(cfg, env.subset_table, np.random.default_rng(0))
        times = []
        for _ in range(12):  # global searches at steps 0 and 10, screened decisions between
            t0 = time.perf_counter()
            act = planner.act(env.swarm_view())[0]
            times.append(time.perf_counter() - t0)
            env.step(act)
        seconds = statistics.median(times)
    else:
        raise SystemExit(f"unknown measure {measure!r}")
    return {"seconds": seconds, "peak_mb": _peak_mb()}


def screened_gap(sizes: list[int], seeds: int, steps: int) -> list[tuple[int, float, float, float]]:
    """Greedy-gradient episodes under selection "screened": per M, the mean and the largest
    GDOP ratio of the screened set to the exhaustive best at the same prediction, and the share
    of steps where it is the best set."""
    from baselines.planner import GreedyGradientPlanner
    from tdoa_env import ScenarioConfig, best_subsets
    from tdoa_env.core import (
        draw_reset,
        draw_step,
        kf_predict,
        reset_state,
        sigma_toa_for,
        stack_draws,
        step_state,
        view_of,
    )

    rows = []
    for m in sizes:
        cfg = ScenarioConfig(n_uavs=m)
        ratios = []
        for seed in range(seeds):
            rng = np.random.default_rng(seed)
            state, _ = reset_state(cfg, stack_draws([draw_reset(cfg, rng)]))
            policy = GreedyGradientPlanner()
            policy.reset(cfg, None, rng)
            for _ in range(steps):
                action = policy.act(view_of(state))
                mean, _ = kf_predict(state.track_mean, state.track_cov, cfg.dt, cfg.tracker.accel_std)
                state, out = step_state(cfg, state, action, stack_draws([draw_step(cfg, rng)]), "screened")
                pred = mean[:, :3]
                _, best = best_subsets(state.uav_pos, pred, sigma_toa=sigma_toa_for(cfg, state.uav_pos, pred),
                                       sigma_pos=cfg.sigma_pos)
                ratios.append(out.gdop_estimate[0] / best[0, 0])
        r = np.array(ratios)
        # ratios below 1 are rounding (1e-16: two code paths compute the same GDOP), shown as 0
        rows.append((m, max(0.0, float(r.mean() - 1)), max(0.0, float(r.max() - 1)), float(np.mean(r <= 1 + 1e-9))))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="10,20,50,100,200")
    parser.add_argument("--gap-sizes", default="20,30,40,60")
    parser.add_argument("--child", nargs=2, metavar=("MEASURE", "M"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.child[0], int(args.child[1]))))
        return
    sizes = [int(s) for s in args.sizes.split(",")]
    results: dict[tuple[str, int], dict] = {}
    for measure in MEASURES:
        for m in sizes:
            out = subprocess.run([sys.executable, __file__, "--child", measure, str(m)], capture_output=True,
                                 text=True, check=False)
            if out.returncode != 0:
                results[measure, m] = {"error": out.stderr.strip().splitlines()[-1] if out.stderr else "failed"}
            else:
                results[measure, m] = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"  {measure} M={m}: {results[measure, m]}", file=sys.stderr, flush=True)

    def cell(r: dict) -> str:
        if "error" in r:
            return r["error"][:40]
        s = r["seconds"]
        t = "-" if s == 0 else (f"{s * 1e3:.2f} ms" if s < 1 else f"{s:.2f} s")
        return f"{t} / {r['peak_mb']:.0f} MB"

    print("time (median) / peak RSS of the process, each cell a fresh process")
    print("| M | sets C(M, 4) | " + " | ".join(MEASURES) + " |")
    print("|---|---|" + "---|" * len(MEASURES))
    from math import comb

    for m in sizes:
        print(f"| {m} | {comb(m, 4):,} | " + " | ".join(cell(results[me, m]) for me in MEASURES) + " |")

    gap_sizes = [int(s) for s in args.gap_sizes.split(",")]
    print()
    print("selection 'screened' against the exhaustive 'best' (greedy-gradient, 3 episodes x 50 steps; "
          "GDOP of the chosen set / GDOP of the best set at the same prediction)")
    print("| M | mean gap | largest gap | steps at the optimum |")
    print("|---|---|---|---|")
    for m, mean, worst, share in screened_gap(gap_sizes, seeds=3, steps=50):
        print(f"| {m} | {100 * mean:.3f}% | {100 * worst:.2f}% | {100 * share:.1f}% |")


if __name__ == "__main__":
    main()
