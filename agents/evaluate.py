"""``tdoa-swarm evaluate``: a trained model through the same harness and JSON schema as compare."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from baselines import harness
from baselines.backends import check_backend
from baselines.checks import check_int, check_out_dir, load_scenario, parse_names
from tdoa_env import ScenarioConfig

from .policy import ModelPolicy, as_methods, model_method


def model_label(name: str, key: str, others: list[str]) -> str:
    """The model's row label: its metadata ``name``, or its ``model:PATH`` method when that name
    is also one of the ``--with`` methods (one row each, neither overwriting the other)."""
    return key if name in others else name


def check_evaluate(args: argparse.Namespace) -> tuple[ModelPolicy, ScenarioConfig, list[harness.MethodLike]]:
    """Every check of ``evaluate`` (nothing runs, nothing is written): the policy, the scenario
    (``--scenario``, else the model's own, else the paper's) and the methods to run, the
    model's ``model:PATH`` first."""
    explicit = load_scenario(args.scenario) if args.scenario is not None else None
    key = f"model:{Path(args.model)}"
    with_methods = [m for m in parse_names(args.with_methods, "--with") if m != key]
    for flag, value, low in (("--runs", args.runs, 1), ("--seed", args.seed, 0), ("--workers", args.workers, 1)):
        check_int(flag, value, low)  # before the model is looked for, as compare checks them
    model = model_method(args.model)  # ValueError: missing
    harness.check_compare_args([model, *as_methods(with_methods)], args.runs, args.seed, args.workers, prefix="--")
    check_backend(args.backend, args.address)
    check_out_dir(args.out)
    policy = ModelPolicy(args.model)  # ValueError: missing, not ours, unreadable
    cfg = explicit if explicit is not None else policy.scenario if policy.scenario is not None else ScenarioConfig()
    policy.check(cfg)  # ValueError: other observation space
    label = model_label(policy.name, key, with_methods)
    return policy, cfg, [model_method(args.model, label, shield=bool(getattr(args, "shield", False))),
                         *as_methods(with_methods)]


def main_evaluate(args: argparse.Namespace) -> int:
    policy, cfg, methods = check_evaluate(args)
    results = harness.compare(methods, cfg, args.runs, seed=args.seed, workers=args.workers, progress=not args.quiet,
                              backend=args.backend, address=args.address)
    written = harness.write_outputs(results, Path(args.out))
    print(harness.markdown_table(results))
    print("\nwrote " + ", ".join(str(p) for p in written))
    if notice := harness.plots_notice():
        print(f"tdoa-swarm: {notice}", file=sys.stderr)
    return 0
