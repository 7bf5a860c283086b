"""``tdoa-swarm``: compare policies on the paper scenario, train and evaluate agents.

The command line sits in the top layer (it reaches ``baselines`` and ``agents``); ``compare``
needs only the core install, ``train`` and ``evaluate`` the ``rl`` extra (imported when run).

    tdoa-swarm compare [--scenario PRESET|FILE.toml] [--runs N] [--methods a,b,...] [--out DIR] [--workers J]
                       [--backend local|ray [--address ADDR]]
    tdoa-swarm train --algo ppo|sac|bc|dagger --env central|parallel [--observation slots|relative|local]
                     [--selection best|screened|action] [--reward penalised|accuracy] [--central-critic]
                     [--expert METHOD] [--init-from MODEL] --timesteps N --seed S --out DIR [--resume|--overwrite]
                     [--backend sb3|rllib [--address ADDR] [--num-env-runners N]]
    tdoa-swarm evaluate --model PATH|RLLIB_RUN_FOLDER [--scenario ...] [--runs N] [--out DIR] [--backend ...]
    tdoa-swarm benchmark [--variants paper,small,...] [--methods ...] [--learned ppo,mappo|none] [--seeds 3]
                         [--timesteps N] [--runs N] --out DIR

``--backend ray`` and ``--backend rllib`` need the ``distributed`` extra (its own venv:
``make test-distributed`` builds ``.venv-ray``).

Bad input (an unknown method or scenario file, malformed TOML, runs < 1, a negative seed,
workers < 1, an output folder that is a file, a missing or incompatible model, a run folder
that already holds a run) prints a one-line message and exits with code 2, before any work
starts and before anything is written.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from baselines import harness
from baselines.backends import BACKENDS, check_backend
from baselines.checks import UsageError, check_out_dir, load_scenario, parse_names
from baselines.emitters import DEFAULT_EMITTER_METHODS, EMITTER_METHOD_DESCRIPTIONS
from tdoa_env import SCENARIO_PRESETS

from .config import add_train_flags
from .policy import as_methods

__all__ = ["UsageError", "load_scenario", "build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    """argparse with our error format: one line, exit code 2 (through :func:`main`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _cmd_compare(args: argparse.Namespace) -> int:
    # every check first: nothing runs and nothing is written on bad input
    cfg = load_scenario(args.scenario)
    several = cfg.space_config.n_emitters > 1  # the several-emitter references (docs/emitters.md)
    default = DEFAULT_EMITTER_METHODS if several else harness.DEFAULT_METHODS
    methods = as_methods(parse_names(args.methods, "--methods", default))
    harness.check_compare_args(methods, args.runs, args.seed, args.workers, prefix="--", cfg=cfg)
    check_backend(args.backend, args.address)
    check_out_dir(args.out)
    results = harness.compare(methods, cfg, args.runs, seed=args.seed, workers=args.workers,
                              progress=not args.quiet, backend=args.backend, address=args.address)
    written = harness.write_outputs(results, Path(args.out))
    print(harness.markdown_table(results))
    print("\nwrote " + ", ".join(str(p) for p in written))
    if notice := harness.plots_notice():
        print(f"tdoa-swarm: {notice}", file=sys.stderr)
    return 0


RL_INSTALL = "pip install torch==2.13.0 && pip install -e '.[rl]'"
"""The install line of the ``rl`` extra (torch's CPU wheel first)."""


def _needs_rl(what: str, otherwise: str = "") -> None:
    """A one-line refusal naming the extra when stable-baselines3 is missing (the core install)."""
    import importlib.util

    if importlib.util.find_spec("stable_baselines3") is None or importlib.util.find_spec("torch") is None:
        raise UsageError(f"{what} needs the rl extra (torch, stable-baselines3): {RL_INSTALL}{otherwise}")


def _cmd_train(args: argparse.Namespace) -> int:
    _needs_rl("train")
    from .train import main_train  # needs the rl extra (torch, stable-baselines3)

    return main_train(args)


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from .benchmark import BenchmarkConfig, parse_policy, run_benchmark

    methods = () if args.methods == "none" else tuple(parse_names(args.methods, "--methods", ()))
    if args.policy and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())  # --policy modules of the working directory, as uvicorn's --app-dir "."
    cfg = BenchmarkConfig(variants=tuple(parse_names(args.variants, "--variants", ())), methods=methods,
                          learned=tuple(n for n in parse_names(args.learned, "--learned", ()) if n != "none"),
                          seeds=args.seeds, timesteps=args.timesteps, runs=args.runs, seed=args.seed,
                          workers=args.workers, out=args.out,
                          policies=tuple(parse_policy(text) for text in args.policy or ()))
    if cfg.learned:
        _needs_rl("--learned", ", or --learned none")
    run_benchmark(cfg, log=lambda line: print(line, file=sys.stderr))
    print((Path(args.out) / "scores.md").read_text(), end="")
    print(f"\nwrote {Path(args.out) / 'scores.md'} (the variants, the rows and the aggregate), scores.csv, "
          "scores.json" + ("" if (notice := harness.plots_notice()) else ", profiles.png"))
    if notice:
        print(f"tdoa-swarm: {notice}", file=sys.stderr)
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    _needs_rl("evaluate")
    from .evaluate import main_evaluate  # needs the rl extra

    return main_evaluate(args)


_PRESETS = ", ".join(SCENARIO_PRESETS)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("tdoa-swarm")
    except PackageNotFoundError:  # a source tree on sys.path, not installed
        import tdoa_env

        return tdoa_env.__version__


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Epilogs as written, and every flag's default shown unless its help already states it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (action.default is not None and action.default is not False and action.default != argparse.SUPPRESS
                and "default" not in text
                and action.option_strings and not isinstance(action, argparse._VersionAction)):
            text += " (default: %(default)s)"
        return text


def _backend_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=list(BACKENDS), default="local",
                   help="local: this machine's processes (--workers); ray: every episode a Ray task, on a local "
                        "Ray of --workers CPUs or the cluster at --address (needs the distributed extra); the "
                        "results are the same for the same seeds")
    p.add_argument("--address", default=None, help="--backend ray: a running Ray cluster (HOST:PORT, "
                                                    "ray://HOST:PORT or auto)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tdoa-swarm", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    methods = "\n".join(f"  {name:<17} {harness.METHOD_DESCRIPTIONS[name]}" for name in harness.METHODS)
    emitter_methods = "\n".join(f"  {name:<20} {text}" for name, text in EMITTER_METHOD_DESCRIPTIONS.items())
    p = sub.add_parser("compare", help="every method on the same seeded episodes: table, JSON, CSV and plots",
                       formatter_class=_Formatter,
                       epilog=f"methods (--methods, default: {','.join(harness.DEFAULT_METHODS)}):\n{methods}\n"
                              "  model:PATH        a trained model (tdoa-swarm train), as any method\n"
                              "a scenario of several emitters (extra_emitters) takes these, per emitter (default: "
                              f"{','.join(DEFAULT_EMITTER_METHODS)}):\n{emitter_methods}")
    p.add_argument("--scenario", default="paper", help=f"a preset ({_PRESETS}; default paper) or a TOML file")
    p.add_argument("--runs", type=int, default=50, help="Monte Carlo runs (the paper: 50)")
    p.add_argument("--methods", default=None,
                   help="comma-separated names among " + ", ".join(harness.METHODS) + ", or model:PATH "
                        "(default: " + ",".join(harness.DEFAULT_METHODS) + ")")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)), help="worker processes")
    p.add_argument("--seed", type=int, default=0, help="episode r uses env seed SEED + r")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _backend_flags(p)
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("train", help="train an agent, or imitate a method (needs the rl extra)",
                       formatter_class=_Formatter,
                       description="Every flag below is a field of agents.config.TrainConfig or of a trainer's "
                                   "parameters (agents.trainers); a trainer's field is refused with another --algo "
                                   "or --backend. The run folder is OUT/ALGO[-rllib|-init][-cc][-EXPERT]-ENV"
                                   "[-OBSERVATION][-SELECTION][-accuracy]-seedSEED.")
    add_train_flags(p)
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="continue from the run folder's last checkpoint")
    mode.add_argument("--overwrite", action="store_true",
                      help="replace an existing run folder (it is moved away once training starts, deleted when "
                           "the new run ends)")
    p.add_argument("--address", default=None, help="--backend rllib: a running Ray cluster (HOST:PORT or auto)")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("evaluate", help="evaluate a trained model through the compare harness")
    p.add_argument("--model", required=True,
                   help="a model.zip of tdoa-swarm train (its model.tdoa.json beside it), or an RLlib run folder")
    p.add_argument("--scenario", default=None,
                   help=f"a preset ({_PRESETS}) or a TOML file (default: the scenario the model was trained on)")
    p.add_argument("--runs", type=int, default=50, help="evaluation episodes")
    p.add_argument("--out", default="results/model", help="output folder: the compare outputs")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--seed", type=int, default=10_000, help="evaluation seeds start here (unseen in training)")
    p.add_argument("--with", dest="with_methods", default=None,
                   help="also run these methods (comma-separated) on the same episodes")
    p.add_argument("--shield", action="store_true",
                   help="fly the model through the safety shield, as the -safe reference methods fly (relays keep "
                        "the network; separation and no-fly zones filtered); its row is labelled NAME-safe")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _backend_flags(p)
    p.set_defaults(func=_cmd_evaluate)

    from .benchmark import DEFAULT_METHODS, LEARNED, VARIANT_NAMES

    p = sub.add_parser("benchmark", help="the score table: methods and learned baselines on task variants, "
                                         "one resumable cell each",
                       formatter_class=_Formatter,
                       epilog="variants (the v1 tasks):\n" + "\n".join(f"  {k:<12} {v}"
                                                                         for k, v in VARIANT_NAMES.items()))
    p.add_argument("--variants", default=",".join(VARIANT_NAMES),
                   help="comma-separated variant names (default: %(default)s)")
    p.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                   help="comma-separated harness methods (see compare --help), or none (default: %(default)s)")
    p.add_argument("--policy", action="append", metavar="NAME=module:factory",
                   help="a row of your own: module.factory() returns a Policy (e.g. baselines.ObservationPolicy "
                        "over per-agent observations), flown on the same episodes under the label NAME; "
                        "repeatable (examples/rule_policy.py)")
    p.add_argument("--learned", default="ppo",
                   help=f"learned rows ({', '.join(LEARNED)}: parameter-sharing PPO on the local observation, "
                        "mappo with a centralised critic), or none (default: %(default)s; needs the rl extra)")
    p.add_argument("--seeds", type=int, default=3, help="training seeds per learned row (default 3)")
    p.add_argument("--timesteps", type=int, default=800_000,
                   help="agent steps per training (default 800000)")
    p.add_argument("--runs", type=int, default=50,
                   help="evaluation episodes per cell (default 50: the reference constants' own episodes)")
    p.add_argument("--seed", type=int, default=10_000, help="evaluation episodes use env seeds SEED.. (default 10000)")
    p.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 1)), help="worker processes")
    p.add_argument("--out", default="benchmark", help="the benchmark folder; a rerun continues it (default: benchmark)")
    p.set_defaults(func=_cmd_benchmark)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args))
    except (ValueError, OSError) as exc:  # UsageError is a ValueError
        print("tdoa-swarm: error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tdoa-swarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
