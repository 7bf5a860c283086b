"""How well one BC fit reproduces each action of an expert on held-out states.

    python benchmarks/probe_imitation.py [EXPERT]   # default substitute

Labels 4 waves of 8 paper episodes (seeds 0..31) with the expert on the relative observation
(one row per UAV), fits PPO's policy class by behaviour cloning (:func:`agents.imitation.fit`)
in a few network/epoch settings, and prints per action (speed, heading, climb change) the
held-out mean squared error on 8 fresh episodes (seeds 555..562) beside the actions' variance,
for set members and the others apart: R^2 = 1 - error / variance.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _r2(err: np.ndarray, actions: np.ndarray, rows: np.ndarray) -> str:
    return ", ".join(f"{v:.2f}" for v in 1 - err[rows].mean(0) / actions[rows].var(0))


def main() -> None:
    import torch

    from agents.imitation import collect, fit
    from agents.nets import set_standardizer
    from agents.train import TrainConfig, make_model, make_vec_env
    from tdoa_env import ScenarioConfig

    torch.set_num_threads(1)
    expert = sys.argv[1] if len(sys.argv) > 1 else "substitute"
    scen = ScenarioConfig()
    train, _ = collect(expert, scen, 8, 4, 0, "relative", True, 0.95)
    test, _ = collect(expert, scen, 8, 1, 555, "relative", True, 0.95)
    member = test.obs[:, 3] > 0.5
    print(f"{len(train)} training rows, {len(test)} held-out rows ({expert})")
    print("| network | epochs | lr | held-out MSE | R^2 members (speed, heading, climb) | "
          "R^2 others | fit s |")
    print("|---|---|---|---|---|---|---|")
    for arch, epochs, lr in [((256, 256), 10, 3e-4), ((256, 256), 30, 1e-3), ((512, 512), 30, 1e-3)]:
        cfg = TrainConfig(algo="bc", expert=expert, env="parallel", observation="relative", net_arch=arch,
                          progress_bar=False, out="/tmp/probe_imitation")
        model = make_model(cfg, make_vec_env(cfg, scen))
        with torch.no_grad():
            set_standardizer(model.policy, train.obs)
        t0 = time.perf_counter()
        fit(model.policy, train, epochs, 256, lr, 0)
        pred, _ = model.policy.predict(test.obs, deterministic=True)
        err = (pred - test.actions) ** 2

        print(f"| {arch} | {epochs} | {lr:g} | {err.mean():.4f} | {_r2(err, test.actions, member)} | "
              f"{_r2(err, test.actions, ~member)} | "
              f"{time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
