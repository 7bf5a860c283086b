"""Training throughput: the env alone, the learner alone and the two end to end, per setup.

    python benchmarks/bench_train.py [--quick]

For PPO on the central env (fixed-slot observation) and PPO with parameter sharing on the
relative observation, in one process, one torch thread:

- env alone: the SB3 VecEnv stepped with random actions (timesteps/s);
- learner alone: PPO's update (``model.train()``: ``n_epochs`` passes of minibatches) over one
  full rollout buffer, and the policy's forward pass for one rollout (what collection adds);
- end to end: ``model.learn`` over whole rollouts (timesteps/s), with the shares of the wall
  time the two parts account for;

and for DAgger (substitute expert) the labelling (expert + env) and the fitting per round.
Ratios are against the env alone measured in the same process. Timings move 2-4x when the
other core is busy: run on a quiet machine.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _setup(env: str, observation: str, n_copies: int):
    import torch

    from agents.train import TrainConfig, make_model, make_vec_env

    torch.set_num_threads(1)
    cfg = TrainConfig(algo="ppo", env=env, observation=observation, n_copies=n_copies, progress_bar=False,
                      out="/tmp/bench_train")
    venv = make_vec_env(cfg)
    return cfg, venv, make_model(cfg, venv)


def bench_ppo(env: str, observation: str, n_copies: int, rollouts: int) -> dict[str, float]:
    cfg, venv, model = _setup(env, observation, n_copies)
    n = venv.num_envs
    rng = np.random.default_rng(0)
    venv.reset()
    steps = cfg.get("n_steps") * rollouts
    acts = rng.uniform(-1, 1, (steps, n, *venv.action_space.shape)).astype(np.float32)
    t0 = time.perf_counter()
    for a in acts:
        venv.step(a)
    env_rate = steps * n / (time.perf_counter() - t0)

    obs = venv.reset()
    t0 = time.perf_counter()
    for _ in range(cfg.get("n_steps")):
        model.policy.predict(obs, deterministic=False)
    forward = time.perf_counter() - t0
    model.learn(total_timesteps=cfg.get("n_steps") * n)  # fills the rollout buffer (and trains once)
    t0 = time.perf_counter()
    model.train()
    update = time.perf_counter() - t0
    rollout = cfg.get("n_steps") * n

    t0 = time.perf_counter()
    model.learn(total_timesteps=rollout * rollouts, reset_num_timesteps=False)
    e2e = rollout * rollouts / (time.perf_counter() - t0)
    per_rollout = rollout / e2e
    return {"env_rate": env_rate, "update_s": update, "forward_s": forward, "e2e_rate": e2e,
            "env_share": (rollout / env_rate) / per_rollout, "update_share": update / per_rollout,
            "forward_share": forward / per_rollout, "rollout": rollout}


def bench_dagger(waves: int) -> dict[str, float]:
    import torch

    from agents.imitation import collect, fit
    from agents.train import TrainConfig, make_model, make_vec_env

    torch.set_num_threads(1)
    cfg = TrainConfig(algo="dagger", expert="substitute", env="parallel", observation="relative",
                      progress_bar=False, out="/tmp/bench_train")
    venv = make_vec_env(cfg)
    model = make_model(cfg, venv)
    t0 = time.perf_counter()
    data, labelled = collect("substitute", venv.config, cfg.n_copies, waves, 0, "relative", True, cfg.gamma)
    label = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit(model.policy, data, 1, cfg.batch_size, cfg.learning_rate, 0)
    epoch = time.perf_counter() - t0
    return {"labelled": labelled, "label_rate": labelled / label, "rows": len(data), "epoch_s": epoch}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rollouts (a smoke run, noisier figures)")
    args = parser.parse_args()
    rollouts = 1 if args.quick else 3
    print("| setup | sub-envs | env alone (timesteps/s) | end to end (timesteps/s) | end to end / env alone | "
          "env share | update share | forward share |")
    print("|---|---|---|---|---|---|---|---|")
    for env, obs, copies in (("central", "slots", 8), ("parallel", "relative", 8)):
        r = bench_ppo(env, obs, copies, rollouts)
        subs = copies * (20 if env == "parallel" else 1)
        print(f"| PPO {env} {obs} | {subs} | {r['env_rate']:,.0f} | {r['e2e_rate']:,.0f} | "
              f"{r['e2e_rate'] / r['env_rate']:.2f} | {r['env_share']:.0%} | {r['update_share']:.0%} | "
              f"{r['forward_share']:.0%} |", flush=True)
    d = bench_dagger(1 if args.quick else 2)
    print(f"\nDAgger (substitute expert, 8 copies): labelling {d['label_rate']:,.0f} env steps/s "
          f"({d['labelled']} steps, {d['rows']} rows); fitting {d['rows'] / d['epoch_s']:,.0f} rows/s per epoch")


if __name__ == "__main__":
    main()
