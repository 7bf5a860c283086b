"""Tutorial: train a swarm policy, evaluate it against the baselines, watch it fly.

    python examples/tutorial.py --out tutorial          # the full run, 4 min 21 s here (make tutorial)
    python examples/tutorial.py --out /tmp/t --quick    # the same steps in seconds (the test suite runs it)

1. **Train.** DAgger imitates the ``substitute`` rule: the set's members step down the GDOP
   gradient, and every other UAV steps down the GDOP of the best set it could join. The learner
   is one network shared by every UAV (``--env parallel``) on the size-agnostic relative
   observation, so the same model flies any swarm size. This is
   ``tdoa-swarm train --algo dagger --expert substitute --env parallel --observation relative``.
2. **Evaluate.** The harness flies the model, the expert, greedy-gradient and random on the
   same seeded episodes and reports the mean return and fix error of each
   (``tdoa-swarm evaluate --model ... --with ...``).
3. **Watch.** ``tdoa_env.record_episode_gif`` renders one episode of the model as a GIF.

Needs the ``rl`` extra. A rerun with the same ``--out`` reuses the model it trained (the quick
form keeps its own in ``runs-quick/``) and writes ``episode.gif`` (and the quick form's
``short.toml``) again.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="tutorial", help="folder for the run, the table and the GIF")
    parser.add_argument("--quick", action="store_true",
                        help="a 5-step mission, 2 DAgger rounds, 2 evaluation episodes: seconds, not minutes")
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)  # PPO and the imitation fits run several times slower with 2 threads here

    import gymnasium as gym

    import tdoa_env
    from agents.policy import ModelPolicy, model_method
    from agents.train import TrainConfig, train
    from baselines import harness

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.quick:  # the paper's mission cut to 5 steps
        scenario = out / "short.toml"
        tdoa_env.ScenarioConfig(duration=300.0).to_toml(scenario)
        spec, timesteps, rounds, episodes = str(scenario), 80, 2, 2
    else:
        spec, timesteps, rounds, episodes = "paper", 12_800, 8, 10
    cfg = tdoa_env.ScenarioConfig.from_spec(spec)

    # 1. train (or reuse the model a previous run of this tutorial left in --out)
    runs = out / ("runs-quick" if args.quick else "runs")  # the quick model never stands in for the full one
    run = TrainConfig(algo="dagger", expert="substitute", env="parallel", observation="relative",
                      timesteps=timesteps, rounds=rounds, scenario=spec, out=str(runs), progress_bar=False)
    model = run.run_dir / "model.zip"
    if model.is_file() and (run.run_dir / "model.tdoa.json").is_file():
        print(f"1. reusing {model}")
    else:
        # a run folder without its model is a killed run of this tutorial: DAgger starts it again
        print(f"1. training {run.run_name}: {timesteps} expert-labelled steps in {rounds} rounds")
        model = Path(train(run, overwrite=run.run_dir.exists()))
        print(f"   model: {model}")

    # 2. evaluate on the same seeded episodes as the baselines
    methods = [model_method(model), "substitute", "greedy-gradient", "random"]  # a trained model as a Method
    res = harness.compare(methods, cfg, runs=episodes, seed=10_000, progress=False)
    print(f"2. {episodes} episodes each (env seeds 10000..):")
    for name, m in res["methods"].items():
        label = "dagger (ours)" if name.startswith("model:") else name
        print(f"   {label:<16} return {m['mean_return']:8.1f}   mean fix error {m['mean_error_m'] / 1e3:6.3f} km")

    # 3. watch it fly
    env = gym.make(tdoa_env.ENV_ID, config=spec, render_mode="rgb_array")
    gif = tdoa_env.record_episode_gif(env, ModelPolicy(model), out / "episode.gif", seed=10_000)
    env.close()
    print(f"3. episode GIF: {gif}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
