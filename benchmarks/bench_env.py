"""Environment throughput, measured in one process on this machine.

Run: ``python benchmarks/bench_env.py`` (``make bench``; MPE2 comes with the ``bench`` extra).

Prints steps/s of one TdoaSwarmEnv (M = 20, selection "best"), env-steps/s of the native
TdoaSwarmVectorEnv at N = 64 against Gymnasium's SyncVectorEnv of 64 single envs (ratio), and,
as an outside reference, steps/s of MPE2's simple_spread_v3 parallel env. Actions are uniform
random, drawn before timing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import rate  # noqa: E402

import tdoa_env  # noqa: E402


def single_env_rate(seconds: float) -> float:
    env = gym.make(tdoa_env.ENV_ID)
    acts = np.random.default_rng(0).uniform(-1, 1, (256,) + env.action_space.shape).astype(np.float32)
    env.reset(seed=0)
    state = {"k": 0}

    def run() -> int:
        for _ in range(50):
            _, _, term, trunc, _ = env.step(acts[state["k"] % 256])
            state["k"] += 1
            if term or trunc:
                env.reset()
        return 50

    return rate(run, seconds)


def vector_rate(vec: gym.vector.VectorEnv, seconds: float) -> float:
    n = vec.num_envs
    acts = np.random.default_rng(0).uniform(-1, 1, (16,) + vec.action_space.shape).astype(np.float32)
    vec.reset(seed=0)
    state = {"k": 0}

    def run() -> int:
        for _ in range(5):
            vec.step(acts[state["k"] % 16])
            state["k"] += 1
        return 5 * n

    return rate(run, seconds)


def mpe_rate(seconds: float) -> float | None:
    try:
        from mpe2 import simple_spread_v3
    except ImportError:
        return None
    env = simple_spread_v3.parallel_env(max_cycles=25)
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def run() -> int:
        done = 0
        for _ in range(50):
            if not env.agents:
                env.reset()
            env.step({a: env.action_space(a).sample() for a in env.agents})
            done += 1
        return done

    del rng
    return rate(run, seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="time per measurement")
    parser.add_argument("--num-envs", type=int, default=64)
    args = parser.parse_args()
    n = args.num_envs

    one = single_env_rate(args.seconds)
    native = vector_rate(gym.make_vec(tdoa_env.ENV_ID, num_envs=n), args.seconds)
    sync = vector_rate(gym.make_vec(tdoa_env.ENV_ID, num_envs=n, vectorization_mode="sync"), args.seconds)
    mpe = mpe_rate(args.seconds)

    print("environment throughput (this machine, one process)")
    print(f"  TdoaSwarmEnv, M = 20, selection 'best'            {one:9.0f} steps/s")
    print(f"  TdoaSwarmVectorEnv, N = {n} (native batch)         {native:9.0f} env-steps/s")
    print(f"  SyncVectorEnv of {n} TdoaSwarmEnv                  {sync:9.0f} env-steps/s")
    print(f"  native / sync                                     {native / sync:9.1f}x")
    if mpe is None:
        print("  MPE2 simple_spread_v3: not installed (pip install '.[bench]')")
    else:
        print(f"  MPE2 simple_spread_v3 parallel env (reference)    {mpe:9.0f} steps/s")
        print(f"  TdoaSwarmEnv / MPE2 simple_spread                 {one / mpe:9.2f}x")


if __name__ == "__main__":
    main()
