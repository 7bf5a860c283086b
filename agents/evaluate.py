"""``tdoa-swarm evaluate``: a trained model through the same harness and JSON schema as compare."""

from __future__ import annotations

import argparse
from pathlib import Path

from baselines import harness
from baselines.cli import UsageError, load_scenario

from .policy import ModelPolicy


def main_evaluate(args: argparse.Namespace) -> int:
    cfg = load_scenario(args.scenario)
    if args.runs < 1:
        raise UsageError(f"--runs must be >= 1, got {args.runs}")
    policy = ModelPolicy(args.model)  # ValueError: missing, not ours, unreadable
    policy.check(cfg)  # ValueError: other observation space
    key = f"model:{Path(args.model)}"
    methods = [key] + [m.strip() for m in (args.with_methods or "").split(",") if m.strip()]
    harness.check_methods(methods)
    results = harness.compare(methods, cfg, args.runs, seed=args.seed, workers=args.workers, progress=not args.quiet)
    results["methods"] = {(policy.name if k == key else k): v for k, v in results["methods"].items()}
    traj = results.get("_trajectories", {})
    if key in traj:
        traj[policy.name] = traj.pop(key)
    written = harness.write_outputs(results, Path(args.out))
    print(harness.markdown_table(results))
    print("\nwrote " + ", ".join(str(p) for p in written))
    return 0
