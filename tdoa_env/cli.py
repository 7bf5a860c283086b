"""Command line: ``tdoa-swarm SUBCOMMAND``.

``tdoa-swarm fixed`` runs the paper scenario with the first best set held all mission (no motion)
and prints GDOP and fix error over time.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .core import ScenarioConfig, draw_reset, draw_step, reset_state, stack_draws, step_state, subset_table


def _load_scenario(spec: str) -> ScenarioConfig:
    if spec == "paper":
        return ScenarioConfig()
    return ScenarioConfig.from_toml(spec)


def _cmd_fixed(args: argparse.Namespace) -> int:
    cfg = _load_scenario(args.scenario)
    table = subset_table(cfg)
    errors, gdops = [], []
    for run in range(args.runs):
        rng = np.random.default_rng(args.seed + run)
        state, out = reset_state(cfg, stack_draws([draw_reset(cfg, rng)]), table)
        still = np.zeros((1, cfg.n_uavs, 3))
        e, g = [], []
        for _ in range(cfg.n_steps):
            state, out = step_state(cfg, state, still, stack_draws([draw_step(cfg, rng)]), "fixed", table=table)
            e.append(out.fix_error[0])
            g.append(out.gdop[0])
        errors.append(e)
        gdops.append(g)
    err = np.mean(errors, axis=0)
    gd = np.mean(gdops, axis=0)
    print(f"fixed selection, {args.runs} runs, scenario {args.scenario}")
    print(" minute   GDOP (km)   fix error (km)")
    for k in range(0, cfg.n_steps, max(1, cfg.n_steps // 10)):
        print(f"  {(k + 1) * cfg.dt / 60:5.0f}   {gd[k] / 1e3:9.2f}   {err[k] / 1e3:12.2f}")
    print(f" mean     {gd.mean() / 1e3:9.2f}   {err.mean() / 1e3:12.2f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tdoa-swarm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("fixed", help="paper scenario, fixed selection, GDOP and fix error over time")
    p.add_argument("--scenario", default="paper", help="'paper' or a TOML file")
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_fixed)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as exc:
        print(f"tdoa-swarm: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
