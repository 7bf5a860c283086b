"""Training a run: the same five steps for every trainer (:mod:`agents.trainers`), in its run
folder (:mod:`agents.runs`).

:func:`train` checks everything first (:func:`prepare`: the run folder's place, the scenario,
the folder's state, the trainer's own refusals) before anything is created: a new run refuses a
folder that already holds a run (``resume`` continues it, ``overwrite`` moves it aside once
training starts and deletes it when the new run ends). Then, holding the folder's lock, the
trainer builds (or resumes) its session, the folder is created, the trainer learns and saves.
Every file is written under a temporary name and renamed into place, so a kill never leaves one
half-written. The run folder of each trainer is described in its module.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from baselines.checks import check_out_dir

from .config import ENVS, VALIDATION_SEED, TrainConfig, config_from_args
from .runs import config_diff, exclusive, finish_run, no_run, resume_config, start_run
from .trainers import Plan
from .trainers.sb3 import FINE_TUNE_DEFAULTS, load_source, make_model, make_vec_env

__all__ = ["TrainConfig", "ENVS", "VALIDATION_SEED", "FINE_TUNE_DEFAULTS", "prepare", "train",
           "main_train", "make_vec_env", "make_model", "load_source", "config_diff", "resume_config"]

_exclusive = exclusive  # the name the tests of the lock use


def _not_resumable(cfg: TrainConfig) -> ValueError:
    return ValueError(f"{cfg.algo} runs are not resumable (minutes long, no checkpoints): start it again with "
                      "--overwrite")


def prepare(cfg: TrainConfig, resume: bool = False, overwrite: bool = False) -> Plan:
    """Every check of a training run, before anything is created: the run folder's place, the
    scenario, the folder's state (a new run refuses one that holds a run unless ``overwrite``;
    ``resume`` needs its config to match and a complete checkpoint) and the trainer's own."""
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other")
    trainer = cfg.trainer
    run = cfg.run_dir
    check_out_dir(run, "run folder")
    scen = cfg.scenario_config()
    holds_run = run.is_dir() and any(run.iterdir())
    if resume and not trainer.resumable:
        raise _not_resumable(cfg)
    if resume:
        if not holds_run or not (run / "config.json").is_file():
            raise no_run(cfg)
        diff = config_diff(cfg, scen)
        if diff:
            raise ValueError(f"cannot resume {run}: it was trained with {'; '.join(diff)}")
    elif holds_run and not overwrite:
        raise ValueError(f"run folder {run} already holds a run: pass --resume to continue it or --overwrite to "
                         "replace it")
    source = trainer.check(cfg, scen, resume)
    return Plan(scen, holds_run and not resume, source)


def train(cfg: TrainConfig, resume: bool = False, overwrite: bool = False, address: str | None = None) -> Path:
    """Train (or resume) and return the path of the final model (an RLlib run: its folder).
    Everything is checked first (:func:`prepare`); the run folder is created when training
    starts. ``address``: the Ray cluster of an RLlib run (None: a local Ray for the run)."""
    trainer = cfg.trainer
    if address is not None and not trainer.takes_address:
        raise ValueError("--address needs --backend rllib (or, for compare/evaluate, --backend ray)")
    trainer.check_address(address)
    plan = prepare(cfg, resume, overwrite)
    with trainer.context(cfg, address):  # RLlib: Ray first, nothing written yet
        with exclusive(cfg.run_dir):
            session = trainer.resume(cfg, plan) if resume else trainer.build(cfg, plan)
            replaced = None if resume else start_run(cfg, plan.scenario, plan.replace_existing)
            timesteps = trainer.learn(cfg, session, resume)
            path = trainer.save(cfg, session, timesteps)
            finish_run(replaced)
    return path


def main_train(args: argparse.Namespace) -> int:
    """``tdoa-swarm train``: the config from the generated flags (:func:`agents.config.config_from_args`),
    on ``--resume`` the run's own for every field not given."""
    cfg, explicit = config_from_args(args)
    if args.resume:
        if not cfg.trainer.resumable:
            raise _not_resumable(cfg)
        cfg = resume_config(cfg, explicit)
    path = train(cfg, resume=args.resume, overwrite=args.overwrite, address=getattr(args, "address", None))
    curve = "" if cfg.backend == "rllib" else f"\ntraining curve: {cfg.run_dir / 'training_curve.png'}"
    print(f"model: {path}{curve}\ntensorboard: {cfg.run_dir / 'tb'}")
    return 0
