"""What each backend costs here: RLlib against SB3 for shared-policy PPO, Ray tasks against the
process pool for the harness's episodes. Run in .venv-ray (``make test-distributed`` builds it):

    OMP_NUM_THREADS=1 .venv-ray/bin/python benchmarks/bench_distributed.py [--quick]

- PPO with one shared policy on the paper scenario's PettingZoo env (relative observation):
  RLlib's new API stack (``--backend rllib``, sampling in the driver) and SB3 on the batched
  ``ParallelVecEnv`` (8 copies), each for a few iterations after one warm-up iteration; env
  steps/s and agent steps/s (env steps x 20) end to end, and their ratio.
- ``compare`` of ``greedy-gradient`` episodes with 2 workers: the process pool and Ray (a local
  Ray of 2 CPUs, started once and timed apart); the overhead per episode is the difference of
  the two wall times over the episodes.

Timings move 2-4x when the other core is busy: run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def bench_rllib(iterations: int) -> tuple[float, float]:
    import ray

    from agents.train import TrainConfig
    from agents.trainers import rllib
    from tdoa_env import ScenarioConfig

    scen = ScenarioConfig()
    cfg = TrainConfig(algo="ppo", env="parallel", observation="relative", backend="rllib", n_copies=8,
                      n_steps=100, batch_size=4000, epochs=10, out=tempfile.mkdtemp(), progress_bar=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        algo = rllib.algorithm_config(cfg, scen, 0).build_algo()
        algo.train()  # warm-up
        t0 = time.perf_counter()
        for _ in range(iterations):
            algo.train()
        wall = time.perf_counter() - t0
        algo.stop()
    finally:
        ray.shutdown()
    env_steps = iterations * cfg.get("n_steps") * cfg.n_copies
    return env_steps / wall, env_steps * scen.n_uavs / wall


def bench_sb3(rollouts: int) -> tuple[float, float]:
    import torch

    from agents.train import TrainConfig, make_model, make_vec_env

    torch.set_num_threads(1)
    cfg = TrainConfig(algo="ppo", env="parallel", observation="relative", n_copies=8, out=tempfile.mkdtemp(),
                      progress_bar=False, batch_size=4000)
    venv = make_vec_env(cfg)
    model = make_model(cfg, venv)
    rollout = cfg.rollout(20)
    model.learn(total_timesteps=rollout)  # warm-up
    t0 = time.perf_counter()
    model.learn(total_timesteps=rollout * rollouts, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    agent_steps = rollout * rollouts
    return agent_steps / 20 / wall, agent_steps / wall


def bench_backends(episodes: int) -> dict[str, float]:
    import ray

    from baselines import harness
    from tdoa_env import ScenarioConfig

    cfg = ScenarioConfig()
    t0 = time.perf_counter()
    harness.compare(["greedy-gradient"], cfg, episodes, seed=0, workers=2, progress=False)
    local = time.perf_counter() - t0
    t0 = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    start = time.perf_counter() - t0
    try:
        t0 = time.perf_counter()
        harness.compare(["greedy-gradient"], cfg, episodes, seed=0, workers=2, progress=False, backend="ray")
        remote = time.perf_counter() - t0
    finally:
        ray.shutdown()
    return {"local": local, "ray": remote, "start": start}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    n = 2 if args.quick else 5
    r_env, r_agent = bench_rllib(n)
    s_env, s_agent = bench_sb3(n)
    print("| shared-policy PPO, paper scenario, relative observation | env steps/s | agent steps/s |")
    print("|---|---|---|")
    print(f"| RLlib {__import__('ray').__version__} (new API stack, sampling in the driver) | {r_env:,.0f} | "
          f"{r_agent:,.0f} |")
    print(f"| SB3 ParallelVecEnv, 8 copies | {s_env:,.0f} | {s_agent:,.0f} |")
    print(f"| RLlib / SB3 | {r_env / s_env:.2f} | {r_agent / s_agent:.2f} |\n", flush=True)
    episodes = 8 if args.quick else 40
    b = bench_backends(episodes)
    print(f"compare, {episodes} greedy-gradient episodes, 2 workers: process pool {b['local']:.1f} s, Ray "
          f"{b['ray']:.1f} s (+ {b['start']:.1f} s to start it): overhead "
          f"{(b['ray'] - b['local']) / episodes * 1e3:+.0f} ms per episode, ratio {b['ray'] / b['local']:.2f}")


if __name__ == "__main__":
    main()
