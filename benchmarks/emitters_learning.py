"""The learned row of the several-emitter tables: behaviour cloning of a reference, then the
harness's comparison on the training scenario and on the ones it was not trained on.

Run: ``python benchmarks/emitters_learning.py --out runs/emitters-bc [--train two-emitters]
[--expert substitute-safe] [--episodes 200] [--runs 50] [--ppo-timesteps N]``. Trains one shared per-UAV network
(:func:`agents.emitters.train_emitter_bc`, 3 emitter slots) on ``--train`` unless ``OUT/model.zip``
exists (a rerun reuses it, never overwrites it), then flies it, as it is and through the safety
shield (``-safe``); with ``--ppo-timesteps`` also the network PPO fine-tunes from it
(:func:`agents.emitters.finetune_emitter_ppo`, ``OUT/ppo.zip``, reused likewise), with ``tdoa-swarm compare``'s
seeds (0 .. runs - 1) on every several-emitter variant, each comparison written to
``OUT/VARIANT/`` (results.json, .md, .csv: the harness's outputs, the folder replaced
atomically). The expert's training episodes use other seeds (from 1,000,000).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from agents.emitters import emitter_model_method, finetune_emitter_ppo, train_emitter_bc
from baselines.harness import compare, markdown_table, write_outputs
from tdoa_env import ScenarioConfig

VARIANTS = ("two-emitters", "two-emitters-multi", "three-emitters", "three-emitters-multi")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--train", default="two-emitters")
    parser.add_argument("--expert", default="substitute-safe")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--ppo-timesteps", type=int, default=0,
                        help="then PPO from the cloned network for this many agent steps (OUT/ppo.zip; 0: none)")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = out / "model.zip"
    if not model.exists():
        t0 = time.perf_counter()
        info = train_emitter_bc(ScenarioConfig.from_spec(args.train), args.expert, args.episodes, model, slots=3,
                                epochs=args.epochs)
        info |= {"train": args.train, "seconds": time.perf_counter() - t0}
        (out / "training.json").write_text(json.dumps(info, indent=1))
        print(f"trained: {info}")
    methods = [emitter_model_method(model, f"bc({args.expert})"),
               emitter_model_method(model, f"bc({args.expert})-safe", shield=True)]
    if args.ppo_timesteps:
        tuned = out / "ppo.zip"
        if not tuned.exists():
            t0 = time.perf_counter()
            info = finetune_emitter_ppo(ScenarioConfig.from_spec(args.train), model, args.ppo_timesteps, tuned)
            info |= {"train": args.train, "seconds": time.perf_counter() - t0}
            (out / "ppo.json").write_text(json.dumps(info, indent=1))
            print(f"fine-tuned: {info}")
        methods += [emitter_model_method(tuned, "bc+ppo"), emitter_model_method(tuned, "bc+ppo-safe", shield=True)]
    for variant in args.variants.split(","):
        cfg = ScenarioConfig.from_spec(variant)
        t0 = time.perf_counter()
        results = compare(methods, cfg, args.runs, workers=args.workers, progress=False)
        write_outputs(results, out / variant)
        trained = "trained on" if variant == args.train else "not trained on"
        print(f"\n{variant} ({trained}; {time.perf_counter() - t0:.0f} s):\n{markdown_table(results)}")


if __name__ == "__main__":
    main()
