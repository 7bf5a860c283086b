"""``tdoa-swarm``: compare policies on the paper scenario, train and evaluate agents.

    tdoa-swarm compare [--scenario paper|FILE.toml] [--runs N] [--methods a,b,...] [--out DIR] [--workers J]
    tdoa-swarm train --algo ppo|sac --env central|parallel --timesteps N --seed S --out DIR [--resume]
    tdoa-swarm evaluate --model PATH [--scenario ...] [--runs N] [--out DIR]

Bad input (an unknown method or scenario file, malformed TOML, runs < 1, a missing or
incompatible model) prints a message and exits with code 2, before anything is written.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from tdoa_env import ScenarioConfig


class UsageError(ValueError):
    """A bad command line: message and exit code 2."""


def load_scenario(spec: str) -> ScenarioConfig:
    if spec == "paper":
        return ScenarioConfig()
    path = Path(spec)
    if not path.is_file():
        raise UsageError(f"scenario file not found: {spec} (use 'paper' or a TOML file)")
    return ScenarioConfig.from_toml(path)


def _cmd_compare(args: argparse.Namespace) -> int:
    from . import harness

    cfg = load_scenario(args.scenario)
    if args.runs < 1:
        raise UsageError(f"--runs must be >= 1, got {args.runs}")
    methods = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else list(
        harness.DEFAULT_METHODS)
    harness.check_methods(methods)
    results = harness.compare(methods, cfg, args.runs, seed=args.seed, workers=args.workers,
                              progress=not args.quiet)
    written = harness.write_outputs(results, Path(args.out))
    print(harness.markdown_table(results))
    print("\nwrote " + ", ".join(str(p) for p in written))
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from agents.train import main_train

    return main_train(args)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from agents.evaluate import main_evaluate

    return main_evaluate(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tdoa-swarm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("compare", help="every method on the same seeded episodes: table, JSON, CSV and plots")
    p.add_argument("--scenario", default="paper", help="'paper' (default) or a TOML file")
    p.add_argument("--runs", type=int, default=50, help="Monte Carlo runs (the paper: 50)")
    p.add_argument("--methods", default=None, help="comma-separated; default: every method of the paper comparison")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)), help="worker processes")
    p.add_argument("--seed", type=int, default=0, help="episode r uses env seed SEED + r")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("train", help="train a stable-baselines3 agent (needs the rl extra)")
    p.add_argument("--algo", choices=["ppo", "sac"], default="ppo")
    p.add_argument("--env", choices=["central", "parallel"], default="central")
    p.add_argument("--timesteps", type=int, default=200_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs")
    p.add_argument("--scenario", default="paper")
    p.add_argument("--resume", action="store_true", help="continue from the run folder's last checkpoint")
    p.add_argument("--log-std-init", type=float, default=0.0, help="PPO's initial log std of its actions")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("evaluate", help="evaluate a trained model through the compare harness")
    p.add_argument("--model", required=True)
    p.add_argument("--scenario", default="paper")
    p.add_argument("--runs", type=int, default=50)
    p.add_argument("--out", default="results/model")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--seed", type=int, default=10_000, help="evaluation seeds start here (unseen in training)")
    p.add_argument("--with", dest="with_methods", default=None,
                   help="also run these methods (comma-separated) on the same episodes")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_evaluate)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (UsageError, ValueError, OSError) as exc:
        print(f"tdoa-swarm: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
