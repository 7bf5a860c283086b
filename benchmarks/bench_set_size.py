"""The set size chosen per step (docs/errors.md): what a receiver is worth, the greedy support's gap
to the exhaustive one, and what the choice costs a step.

Run: ``python benchmarks/bench_set_size.py [--swarms 20]``. On swarms of the paper's kind (the
start line scattered by 3 km horizontally and 600 m vertically, the emitter within 5 km of its
first waypoint, ``receiver_cost`` 0, sets of 4 growing to 8), prints per scenario:

- the value (decades of m, ``tdoa_env.core.set_value``) of the core (the best set of 4) and of
  each receiver the greedy chain of ``augment_sets`` adds (median, min, max over the swarms);
- the gap of the greedy choice to the best of every superset of the core up to 8 receivers
  (2,516 sets a swarm at M = 20), in decades (0 = equal), at a price of 0.03 decades;
- the time of ``augment_sets`` against one ``step_state`` of sets of 4 (this machine, one
  process), as a ratio.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from tdoa_env import (
    ScenarioConfig,
    augment_sets,
    draw_reset,
    draw_step,
    reset_state,
    scenario_best_subsets,
    scenario_set_values,
    stack_draws,
    step_state,
    subset_table,
)


def swarms(cfg: ScenarioConfig, n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    pos = np.stack([np.asarray(draw_reset(cfg, rng)["uav_pos"]) for _ in range(n)])
    pos = pos + rng.normal(0, 1, pos.shape) * [3000.0, 3000.0, 600.0]
    em = np.asarray(cfg.emitter_waypoints[0]) + rng.normal(0, 5000, (n, 3)) * [1, 1, 0]
    return pos, em


def value(cfg: ScenarioConfig, pos: np.ndarray, em: np.ndarray, sets: np.ndarray) -> np.ndarray:
    """(C,) the value of sets (C, n) of one swarm (M, 3) at ``em`` (3,)."""
    return scenario_set_values(cfg, pos[None], em[None], sets[None], np.zeros(1, dtype=np.int64))[0]


def chain(cfg: ScenarioConfig, pos: np.ndarray, em: np.ndarray, core: np.ndarray) -> list[float]:
    members, out = list(core), [float(value(cfg, pos, em, core[None])[0])]
    for _ in range(cfg.n_support):
        outside = [u for u in range(cfg.n_uavs) if u not in members]
        v = value(cfg, pos, em, np.array([members + [u] for u in outside]))
        j = int(np.argmin(v))
        members.append(outside[j])
        out.append(float(v[j]))
    return out


def exhaustive(cfg: ScenarioConfig, pos: np.ndarray, em: np.ndarray, core: np.ndarray) -> float:
    outside = [u for u in range(cfg.n_uavs) if u not in core]
    best = float(value(cfg, pos, em, core[None])[0])
    for extra in range(1, cfg.n_support + 1):
        adds = np.array(list(itertools.combinations(outside, extra)))
        sets = np.concatenate([np.broadcast_to(core, (len(adds), len(core))), adds], 1)
        best = min(best, float(value(cfg, pos, em, sets).min()))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--swarms", type=int, default=20)
    args = parser.parse_args()
    nlos = ScenarioConfig.from_spec("nlos").replace(n_select=4, n_select_max=8)
    cases = {"paper, ideal": ScenarioConfig(n_select_max=8), "nlos, robust": nlos,
             "nlos, ordinary": nlos.replace(locator="ordinary")}
    print(f"{'scenario':<16} | value of 4: median [min, max] | each receiver more, 5th..8th: median [min, max] "
          f"| greedy - exhaustive at 0.03/receiver: median, max")
    for name, cfg in cases.items():
        pos, em = swarms(cfg, args.swarms)
        steps = np.zeros(args.swarms, dtype=np.int64)
        core = scenario_best_subsets(cfg, pos, em, 1, subset_table(cfg), steps)[0][:, 0]
        values = np.array([chain(cfg, pos[b], em[b], core[b]) for b in range(args.swarms)])
        steps_more = np.diff(values, axis=1)
        priced = cfg.replace(receiver_cost=0.03)
        _, kept = augment_sets(priced, pos, em, core, steps)
        gaps = np.array([kept[b] - exhaustive(priced, pos[b], em[b], core[b]) for b in range(args.swarms)])
        more = ", ".join(f"{np.median(d):+.3f} [{d.min():+.3f}, {d.max():+.3f}]" for d in steps_more.T)
        print(f"{name:<16} | {np.median(values[:, 0]):.2f} [{values[:, 0].min():.2f}, {values[:, 0].max():.2f}] | "
              f"{more} | {np.median(gaps):.4f}, {gaps.max():.4f}")

    # What the choice costs: augment_sets against a step of sets of 4, batches of 1 and 64.
    for b in (1, 64):
        cfg = cases["nlos, robust"].replace(receiver_cost=0.03)
        base = cfg.replace(n_select_max=0, receiver_cost=0.0)
        rngs = [np.random.default_rng(i) for i in range(b)]
        table = subset_table(base)
        state, _ = reset_state(base, stack_draws([draw_reset(base, r) for r in rngs]), table)
        draws = stack_draws([draw_step(base, r) for r in rngs])
        action = np.zeros((b, base.n_uavs, 3))
        reps = 20 if b == 1 else 3
        t0 = time.perf_counter()
        for _ in range(reps):
            step_state(base, state, action, draws, "best", None, table)
        t_step = (time.perf_counter() - t0) / reps
        t0 = time.perf_counter()
        for _ in range(reps):
            augment_sets(cfg, state.uav_pos, state.track_mean[:, :3], state.selected, state.step)
        t_aug = (time.perf_counter() - t0) / reps
        print(f"B = {b:>2}: augment_sets {t_aug * 1e3:.2f} ms, a step of sets of 4 {t_step * 1e3:.2f} ms "
              f"(ratio {t_aug / t_step:.2f})")


if __name__ == "__main__":
    main()
