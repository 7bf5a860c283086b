"""Write ``docs/emitters.gif``: one episode of the three-emitter task (single-channel receivers)
flown by the ``screening+`` reference per emitter, the sets coloured by their emitter.

    python docs/_scripts/emitters_gif.py [--scenario three-emitters] [--method screening+] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from baselines.emitters import fly_emitters  # noqa: E402
from baselines.plots import emitter_episode_gif  # noqa: E402
from tdoa_env import ScenarioConfig  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="three-emitters")
    parser.add_argument("--method", default="screening+")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(ROOT / "docs" / "emitters.gif"))
    args = parser.parse_args()
    cfg = ScenarioConfig.from_spec(args.scenario)
    ep = fly_emitters(args.method, cfg, [args.seed], record=True)[0]
    path = emitter_episode_gif(ep, args.out, title=f"{args.scenario}, {args.method}, seed {args.seed}:")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
