"""Training stable-baselines3 agents on the TDOA swarm (PPO and SAC; central or parameter sharing).

Run folder ``OUT/{algo}-{env}-seed{seed}/``: ``config.json``, ``tb/`` (TensorBoard),
``checkpoints/step_N.*`` (exact: model and optimiser, the VecEnv's full state, SB3's last
observation, torch/numpy/python RNG states, SAC's replay buffer), ``progress.csv`` (timesteps,
episode return), ``training_curve.png``, and the final ``model.zip`` with ``model.tdoa.json``
(what ``evaluate`` needs to rebuild the observation). Checkpoints are taken at the start of a
rollout, where nothing is half-collected, so ``--resume`` continues exactly as an uninterrupted
run would (``tests/test_agents.py`` checks it); a resumed run first drops the rows of
``progress.csv`` past its checkpoint (a killed run's). Every file is written under a temporary
name and renamed into place, so a kill never leaves one half-written.

Every argument, the scenario and the run folder are checked (:func:`prepare`) before anything
is created: a new run refuses a folder that already holds a run (``resume`` continues it,
``overwrite`` moves it aside once training starts and deletes it when the new run ends).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import pickle
import random
import shutil
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.checks import check_int, check_out_dir, check_real, load_scenario
from baselines.fileio import atomic_path, atomic_write, move_aside
from tdoa_env import ScenarioConfig
from tdoa_env.envs.interface import OBSERVATIONS, check_reward

from .policy import MODEL_CLASSES, MODEL_SELECTIONS
from .runs import PROGRESS_HEADER, model_meta, truncate_log

ALGOS = tuple(MODEL_CLASSES)  # ppo, sac, bc, dagger: the algorithms a model can be trained with
IMITATION = ("bc", "dagger")
ENVS = ("central", "parallel")
TRAIN_SELECTIONS = MODEL_SELECTIONS
"""The env selections a run trains with: those a model may fly with (``agents.policy``)."""
VALIDATION_SEED = 20_000
"""Episodes of the in-training evaluations (``eval.csv``) start here: apart from the training
episodes (seed, seed + 1, ...) and from the evaluation seeds 10000-10049 of the docs' tables."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (saved as ``config.json``).

    Attributes:
        algo: "ppo", "sac", "bc" or "dagger" (imitation of ``expert``, :mod:`agents.imitation`).
        env: "central" (one controller, action (M, 3)) or "parallel" (parameter sharing: every
        UAV an agent, action (3,)). observation: "slots" (fixed per-UAV slots, 8 M + 11) or
        "relative" (size-agnostic per-UAV features; with "parallel" the model flies any M).
        timesteps: the training budget in SB3 timesteps, one per sub-env step: for "central" env
        steps summed over the copies, for "parallel" agent steps (env steps x M x copies). SB3
        trains on whole rollouts (PPO: ``n_steps`` x sub-envs timesteps; SAC: one step of every
        sub-env), so the budget is rounded up to whole rollouts (:meth:`budget`) and a run ends
        within one rollout of it. For "bc" and "dagger": expert-labelled env steps (summed over
        copies, whatever ``env``), rounded up to whole waves of ``n_copies`` episodes per round.
        expert: the harness method imitated (bc/dagger only). rounds: DAgger's rounds.
        epochs: passes over the demonstrations per round (bc/dagger) or PPO's ``n_epochs``.
        init_from: a model.zip whose policy weights start this PPO/SAC run
        (:func:`agents.nets.transfer_weights`); its network layout is taken over.
        normalize_obs: standardise observations inside the policy (:class:`agents.nets.Standardize`).
        eval_every: timesteps (bc/dagger: each round) between evaluations on ``eval_runs``
        validation episodes, logged to ``eval.csv`` with the wall time (0: none).
        seed (>= 0). out: parent folder of the run folder. scenario: "paper" or a TOML
        path. n_copies: simulated episode copies (central: sub-envs; parallel: each holds M).
        checkpoint_every: timesteps between checkpoints. learning_rate, gamma, n_steps (PPO
        rollout length per sub-env), batch_size, net_arch, learning_starts (SAC), log_std_init
        (the initial log std of the Gaussian actions; None: 0 for PPO from scratch, SB3's, std 1,
        mostly clipped noise over 60 action dimensions; SB3's initialisation of SAC's
        state-dependent log-std head; -1 for bc/dagger; an ``init_from`` run keeps its
        source's unless given; for SAC a given value is the head's bias, its weights zeroed).
        progress_bar: SB3's (tqdm + rich). selection: the env's set choice, "best" (default),
        "screened" (the large-swarm one) or "action" (every UAV's action has a fourth entry, its
        bid; the k highest bids form the set: the partially observed task's decentralised choice).
        central_critic: PPO with a centralised critic (``env="parallel"``; MAPPO-style,
        :class:`agents.nets.CentralCriticPolicy`): the critic also sees the centralised state,
        the shared actor only each agent's own observation.
        reward: the reward trained on, ``"penalised"`` (default: the accuracy term minus the
        constraint costs, for algorithms that cannot use costs; the v0 ids' reward) or
        ``"accuracy"`` (the v1 ids' reward, the costs only in the infos).
    """

    algo: str = "ppo"
    env: str = "central"
    timesteps: int = 200_000
    seed: int = 0
    out: str = "runs"
    scenario: str = "paper"
    n_copies: int = 8
    checkpoint_every: int = 20_000
    learning_rate: float = 3e-4
    gamma: float = 0.95
    n_steps: int = 100
    batch_size: int = 200
    net_arch: tuple[int, ...] = (256, 256)
    learning_starts: int = 1000
    log_std_init: float | None = None
    progress_bar: bool = True
    observation: str = "slots"
    expert: str | None = None
    rounds: int = 8
    epochs: int = 10
    init_from: str | None = None
    normalize_obs: bool = False
    eval_every: int = 0
    eval_runs: int = 5
    backend: str = "sb3"
    num_env_runners: int = 0
    selection: str = "best"
    central_critic: bool = False
    reward: str = "penalised"

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if self.env not in ENVS:
            raise ValueError(f"env must be one of {ENVS}, got {self.env!r}")
        for name in ("timesteps", "n_copies", "checkpoint_every", "n_steps", "batch_size", "rounds", "epochs",
                     "eval_runs"):
            check_int(name, getattr(self, name), 1)
        check_int("seed", self.seed, 0)
        check_int("learning_starts", self.learning_starts, 0)
        check_int("eval_every", self.eval_every, 0)
        check_real("learning_rate", self.learning_rate, 0.0, math.inf, low_open=True)
        check_real("gamma", self.gamma, 0.0, 1.0, low_open=True)
        if self.log_std_init is not None:
            check_real("log_std_init", self.log_std_init, -20.0, 20.0)
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {self.observation!r}")
        if (self.algo in IMITATION) != (self.expert is not None):
            raise ValueError(f"--expert is needed by bc and dagger and only by them (algo {self.algo!r}, "
                             f"expert {self.expert!r})")
        if self.init_from is not None and self.algo not in ("ppo", "sac"):
            raise ValueError(f"--init-from starts a PPO or SAC run, not {self.algo!r}")
        for name in ("expert", "init_from"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, str) or not v):
                raise ValueError(f"{name} must be a non-empty string or None, got {v!r}")
        if self.backend not in ("sb3", "rllib"):
            raise ValueError(f"backend must be 'sb3' or 'rllib', got {self.backend!r}")
        check_int("num_env_runners", self.num_env_runners, 0)
        if not isinstance(self.central_critic, bool):
            raise ValueError(f"central_critic must be a bool, got {self.central_critic!r}")
        if self.central_critic and (self.algo != "ppo" or self.env != "parallel" or self.backend != "sb3"
                                    or self.init_from is not None or self.normalize_obs):
            raise ValueError("--central-critic trains PPO with --env parallel on the sb3 backend, from scratch "
                             "(no --init-from or --normalize-obs)")
        check_reward(self.reward)
        if self.selection not in TRAIN_SELECTIONS:
            raise ValueError(f"selection must be one of {TRAIN_SELECTIONS}, got {self.selection!r}")
        if self.selection != "best" and (self.imitation or self.backend == "rllib"):
            raise ValueError(f"--selection {self.selection} trains with ppo or sac on the sb3 backend (the imitation "
                             "experts and the RLlib runner fly with the best set)")
        if not isinstance(self.normalize_obs, bool):
            raise ValueError(f"normalize_obs must be a bool, got {self.normalize_obs!r}")
        if not isinstance(self.net_arch, (tuple, list)):
            raise ValueError(f"net_arch must be a sequence of layer widths, got {self.net_arch!r}")
        for width in self.net_arch:
            check_int("net_arch width", width, 1)
        object.__setattr__(self, "net_arch", tuple(self.net_arch))  # lists from config.json
        for name in ("out", "scenario"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ValueError(f"{name} must be a non-empty string, got {getattr(self, name)!r}")
        if not isinstance(self.progress_bar, bool):
            raise ValueError(f"progress_bar must be a bool, got {self.progress_bar!r}")

    @property
    def run_name(self) -> str:
        """``ALGO[-rllib][-init][-cc][-EXPERT]-ENV[-OBSERVATION][-SELECTION][-accuracy]-seedS`` (an expert's
        ``model:PATH`` as ``model``; ``-init`` for a run started ``--init-from`` a model; ``-cc``
        with a centralised critic; the
        observation unless ``slots``, the selection unless ``best``)."""
        expert = f"-{self.expert.partition(':')[0]}" if self.expert else ""
        backend = "-rllib" if self.backend == "rllib" else "-init" if self.init_from else ""
        backend += "-cc" if self.central_critic else ""
        obs = "" if self.observation == "slots" else f"-{self.observation}"
        sel = "" if self.selection == "best" else f"-{self.selection}"
        sel += "" if self.reward == "penalised" else f"-{self.reward}"
        return f"{self.algo}{backend}{expert}-{self.env}{obs}{sel}-seed{self.seed}"

    @property
    def imitation(self) -> bool:
        return self.algo in IMITATION

    def std_init(self) -> float | None:
        """The log std to start with (None: keep the ``init_from`` source's)."""
        if self.log_std_init is not None:
            return self.log_std_init
        if self.init_from is not None:
            return None
        return -1.0 if self.imitation else 0.0 if self.algo == "ppo" else None  # SAC: SB3's state-dependent head

    @property
    def run_dir(self) -> Path:
        return Path(self.out) / self.run_name

    def scenario_config(self) -> ScenarioConfig:
        return load_scenario(self.scenario)

    def n_envs(self, n_uavs: int) -> int:
        """SB3 sub-envs: one per copy (central) or per agent of every copy (parallel)."""
        return self.n_copies * (n_uavs if self.env == "parallel" else 1)

    def rollout(self, n_uavs: int) -> int:
        """Timesteps SB3 collects between two updates (PPO: a rollout; SAC: one vec step)."""
        return self.n_envs(n_uavs) * (self.n_steps if self.algo == "ppo" else 1)

    def budget(self, n_uavs: int, n_steps: int = 100) -> int:
        """``timesteps`` rounded up to whole rollouts: the num_timesteps a run ends at (bc/dagger:
        to whole waves of ``n_copies`` episodes of ``n_steps`` per round)."""
        if self.imitation:
            wave = self.n_copies * n_steps * (1 if self.algo == "bc" else self.rounds)
            return -(-self.timesteps // wave) * wave
        r = self.rollout(n_uavs)
        return -(-self.timesteps // r) * r


RESUMABLE = ("timesteps", "out", "progress_bar", "checkpoint_every", "eval_every", "eval_runs")
"""Fields a resumed run may change; every other one must match the run's config.json."""


def make_vec_env(cfg: TrainConfig, scen: ScenarioConfig | None = None):
    from .vec_env import CentralVecEnv, ParallelVecEnv

    scen = cfg.scenario_config() if scen is None else scen
    cls = CentralVecEnv if cfg.env == "central" else ParallelVecEnv
    extra = {"central_critic": True} if cfg.central_critic else {}
    venv = cls(cfg.n_copies, scen, observation=cfg.observation, selection=cfg.selection, reward=cfg.reward, **extra)
    venv.seed(cfg.seed)
    return venv


def load_source(cfg: TrainConfig, venv: Any):
    """The ``init_from`` model, loaded and checked against this run's spaces (``ValueError``
    naming the mismatch): before anything is created."""
    from .policy import ModelPolicy, model_class

    assert cfg.init_from is not None
    source = ModelPolicy(cfg.init_from)  # ValueError: missing, not ours, unreadable
    want_obs, want_act = tuple(venv.observation_space.shape), tuple(venv.action_space.shape)
    have_obs, have_act = tuple(source.model.observation_space.shape), tuple(source.model.action_space.shape)
    if (have_obs, have_act) != (want_obs, want_act):
        raise ValueError(f"incompatible --init-from {cfg.init_from}: its observation/action spaces are {have_obs}/"
                         f"{have_act}, this run's ({cfg.env}, observation {cfg.observation}) {want_obs}/{want_act}")
    if model_class(source.meta.get("algo")).__name__ == "SAC" and cfg.algo == "ppo":
        raise ValueError(f"incompatible --init-from {cfg.init_from}: a SAC model cannot start a PPO run")
    return source.model


def make_model(cfg: TrainConfig, venv: Any, source: Any = None):
    """A fresh SB3 model for the run (PPO for ppo/bc/dagger, SAC for sac); with ``source`` (the
    ``init_from`` model) its network layout and then its weights."""
    from stable_baselines3 import PPO, SAC
    from torch import nn

    from .nets import Standardize, set_log_std, transfer_weights

    policy_kwargs: dict[str, Any] = {"net_arch": list(cfg.net_arch)}
    if cfg.normalize_obs or cfg.imitation:
        policy_kwargs["features_extractor_class"] = Standardize
    if source is not None:
        skw = dict(source.policy_kwargs)
        keep = ("net_arch", "features_extractor_class", "activation_fn")
        policy_kwargs = {k: skw[k] for k in keep if k in skw}
        if cfg.algo == "sac" and not hasattr(source.policy, "actor"):  # a PPO-format actor into SAC
            policy_kwargs["activation_fn"] = skw.get("activation_fn", nn.Tanh)  # the source's (PPO's default)
            arch = skw.get("net_arch", [64, 64])
            pi = list(arch.get("pi", [])) if isinstance(arch, dict) else list(arch)
            policy_kwargs["net_arch"] = {"pi": pi, "qf": pi}  # the critics start afresh, as wide
    policy: Any = "MlpPolicy"
    if cfg.central_critic:
        from tdoa_env.envs.interface import per_agent_dim

        from .nets import CentralCriticPolicy

        policy = CentralCriticPolicy
        policy_kwargs["actor_dim"] = per_agent_dim(venv.config, cfg.observation)
    kwargs = dict(policy=policy, env=venv, learning_rate=cfg.learning_rate, gamma=cfg.gamma, seed=cfg.seed,
                  device="cpu", verbose=0, tensorboard_log=str(cfg.run_dir / "tb"), policy_kwargs=policy_kwargs)
    std = cfg.std_init()
    model: Any
    if cfg.algo in ("ppo", "bc", "dagger"):
        if std is not None:
            policy_kwargs["log_std_init"] = std
        model = PPO(n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.epochs, **kwargs)
    else:
        model = SAC(batch_size=cfg.batch_size, learning_starts=cfg.learning_starts, buffer_size=200_000, **kwargs)
    if source is not None:
        transfer_weights(source, model, std)
    elif std is not None and cfg.algo == "sac":
        set_log_std(model.policy, std)
    elif cfg.normalize_obs and not cfg.imitation:
        from .nets import set_standardizer

        set_standardizer(model.policy, _warmup_observations(cfg, venv))
    return model


def _warmup_observations(cfg: TrainConfig, venv: Any) -> np.ndarray:
    """The observations of one mission flown with zero actions on fresh copies (the
    standardiser's statistics for an RL run from scratch); ``venv`` is left untouched."""
    probe = make_vec_env(cfg, venv.config)
    obs = [probe.reset()]
    zero = np.zeros((probe.num_envs, *probe.action_space.shape), dtype=np.float32)
    for _ in range(venv.config.n_steps - 1):
        o, *_ = probe.step(zero)
        obs.append(o)
    return np.concatenate(obs)


def _load_model(cfg: TrainConfig, path: Path, venv: Any):
    from .policy import model_class

    return model_class(cfg.algo).load(path, env=venv, device="cpu", tensorboard_log=str(cfg.run_dir / "tb"))


def save_checkpoint(model: Any, venv: Any, cfg: TrainConfig, directory: Path) -> Path:
    """Write an exact checkpoint ``step_N.zip`` + ``step_N.state.pkl`` (+ replay buffer)."""
    import torch

    directory.mkdir(parents=True, exist_ok=True)
    stem = directory / f"step_{model.num_timesteps}"
    with atomic_path(stem.with_suffix(".zip")) as tmp:
        model.save(tmp)
    extras = {
        "env": venv.get_state(),
        "last_obs": model._last_obs,
        "last_episode_starts": model._last_episode_starts,
        "num_timesteps": model.num_timesteps,
        "torch_rng": torch.get_rng_state(),
        "numpy_rng": np.random.get_state(),  # noqa: NPY002 - SB3 shuffles minibatches with the global one
        "python_rng": random.getstate(),
        "ep_info_buffer": list(model.ep_info_buffer or []),
    }
    atomic_write(stem.with_suffix(".state.pkl"), pickle.dumps(extras))
    if cfg.algo == "sac":
        with atomic_path(stem.with_suffix(".buffer.pkl")) as tmp:
            model.save_replay_buffer(tmp)
    atomic_write(directory / "latest.txt", stem.name.encode())  # last: it names only complete checkpoints
    return stem


def load_checkpoint(cfg: TrainConfig, directory: Path, venv: Any):
    """The model of the latest checkpoint with every saved state restored."""
    import torch

    stem = latest_checkpoint(cfg, directory)
    try:
        model = _load_model(cfg, stem.with_suffix(".zip"), venv)
        with open(stem.with_suffix(".state.pkl"), "rb") as fh:
            extras = pickle.load(fh)
    except Exception as exc:  # SB3 and pickle raise many kinds on a broken file
        raise ValueError(f"cannot load checkpoint {stem}: {exc}") from exc
    venv.set_state(extras["env"])
    model._last_obs = extras["last_obs"]
    model._last_episode_starts = extras["last_episode_starts"]
    model.num_timesteps = extras["num_timesteps"]
    torch.set_rng_state(extras["torch_rng"])
    np.random.set_state(extras["numpy_rng"])  # noqa: NPY002
    random.setstate(extras["python_rng"])
    if cfg.algo == "sac":
        model.load_replay_buffer(stem.with_suffix(".buffer.pkl"))
    from collections import deque

    model.ep_info_buffer = deque(extras["ep_info_buffer"], maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(maxlen=model._stats_window_size)
    return model


def latest_checkpoint(cfg: TrainConfig, directory: Path) -> Path:
    """The stem of the checkpoint ``latest.txt`` names, its files checked to exist."""
    latest = directory / "latest.txt"
    if not latest.is_file():
        raise ValueError(f"no checkpoint to resume in {directory} (the run stopped before its first one: "
                         "start it again with --overwrite)")
    stem = directory / latest.read_text().strip()
    need = [".zip", ".state.pkl"] + ([".buffer.pkl"] if cfg.algo == "sac" else [])
    missing = [stem.with_suffix(s).name for s in need if not stem.with_suffix(s).is_file()]
    if not stem.name.startswith("step_") or missing:
        raise ValueError(f"broken checkpoint {stem} in {directory}: missing {', '.join(missing) or 'its name'}")
    return stem


def _callbacks(cfg: TrainConfig, venv: Any, evals: Any = None):
    from stable_baselines3.common.callbacks import BaseCallback

    class ExactCheckpoint(BaseCallback):
        """Checkpoint at the start of a rollout once ``checkpoint_every`` timesteps have passed;
        append finished episodes to ``progress.csv``."""

        def __init__(self) -> None:
            super().__init__()
            self.last = 0

        def _on_training_start(self) -> None:
            self.last = self.model.num_timesteps
            self.last_eval = self.model.num_timesteps if self.model.num_timesteps else -cfg.eval_every
            self.csv = open(cfg.run_dir / "progress.csv", "a")  # noqa: SIM115 - closed at training end

        def _on_rollout_start(self) -> None:
            if self.model.num_timesteps - self.last >= cfg.checkpoint_every:
                save_checkpoint(self.model, venv, cfg, cfg.run_dir / "checkpoints")
                self.last = self.model.num_timesteps
            if evals is not None and self.model.num_timesteps - self.last_eval >= cfg.eval_every:
                evals(self.model, self.model.num_timesteps)
                self.last_eval = self.model.num_timesteps

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    self.csv.write(f"{self.num_timesteps},{info['episode']['r']:.6f}\n")
            return True

        def _on_training_end(self) -> None:
            # after the last update: as clean a boundary as a rollout start
            save_checkpoint(self.model, venv, cfg, cfg.run_dir / "checkpoints")
            if evals is not None:
                evals(self.model, self.model.num_timesteps)
            self.csv.close()

    return ExactCheckpoint()


_NOT_RESUMABLE = "{} runs are not resumable (minutes long, no checkpoints): start it again with --overwrite"


@dataclass
class _Plan:
    scenario: ScenarioConfig
    replace_existing: bool
    source: Any = None


def _read_config(run: Path) -> dict[str, Any]:
    try:
        saved = json.loads((run / "config.json").read_text())
        if not isinstance(saved, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot resume {run}: unreadable config.json ({exc})") from exc
    return saved


def _no_run(cfg: TrainConfig) -> ValueError:
    """The error for --resume without a run, naming the runs of the same seed that do exist."""
    out = Path(cfg.out)
    found = sorted(p.name for p in out.glob(f"*-seed{cfg.seed}") if (p / "config.json").is_file()) \
        if out.is_dir() else []
    others = f" (runs with seed {cfg.seed} in {out}: {', '.join(found)})" if found else ""
    return ValueError(f"no run to resume in {cfg.run_dir}: start it without --resume{others}")


def resume_config(cfg: TrainConfig, explicit: dict[str, Any] | None = None) -> TrainConfig:
    """The config to resume ``cfg``'s run with: the run's own (config.json), with ``cfg``'s
    :data:`RESUMABLE` fields and the ``explicit`` ones (given on the command line) over it."""
    run = cfg.run_dir
    if not (run / "config.json").is_file():
        raise _no_run(cfg)
    saved = _read_config(run)
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    merged = {k: v for k, v in saved.items() if k in fields}
    merged.update({k: getattr(cfg, k) for k in RESUMABLE})
    merged.update(explicit or {})
    try:
        return TrainConfig(**merged)
    except TypeError as exc:
        raise ValueError(f"cannot resume {run}: unreadable config.json ({exc})") from exc


def config_diff(cfg: TrainConfig, scen: ScenarioConfig | None = None) -> list[str]:
    """What differs between ``cfg`` and the config.json of its run folder (the fields a resume
    may not change, and the scenario's values), one ``field=saved (not now)`` per difference;
    ``ValueError`` for an unreadable config.json."""
    scen = cfg.scenario_config() if scen is None else scen
    saved = _read_config(cfg.run_dir)
    now = dataclasses.asdict(cfg)
    diff = [f"{k}={saved[k]!r} (not {now[k]!r})" for k in now
            if k in saved and k not in RESUMABLE and k != "scenario" and _jsonable(saved[k]) != _jsonable(now[k])]
    if "scenario_config" in saved:
        if _jsonable(saved["scenario_config"]) != _jsonable(scen.to_dict()):
            diff.append(f"scenario {saved.get('scenario')!r} with other values than {cfg.scenario!r}")
    elif saved.get("scenario") != cfg.scenario:
        diff.append(f"scenario={saved.get('scenario')!r} (not {cfg.scenario!r})")
    return diff


def prepare(cfg: TrainConfig, resume: bool = False, overwrite: bool = False) -> _Plan:
    """Every check of a training run, before anything is created: the run folder's place, the
    scenario, and the folder's state (a new run refuses one that holds a run unless
    ``overwrite``; ``resume`` needs its config to match and a complete checkpoint)."""
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other")
    run = cfg.run_dir
    check_out_dir(run, "run folder")
    scen = cfg.scenario_config()
    holds_run = run.is_dir() and any(run.iterdir())
    source = None
    if cfg.backend == "rllib":
        from . import rllib

        rllib.check(cfg, cfg.num_env_runners, scen)
    if cfg.imitation:
        from .imitation import check_expert

        check_expert(cfg.expert, scen)
        if resume:
            raise ValueError(_NOT_RESUMABLE.format(cfg.algo))
    if cfg.init_from is not None and not resume:
        source = load_source(cfg, make_vec_env(cfg, scen))
    if resume:
        if not holds_run or not (run / "config.json").is_file():
            raise _no_run(cfg)
        diff = config_diff(cfg, scen)
        if diff:
            raise ValueError(f"cannot resume {run}: it was trained with {'; '.join(diff)}")
        if cfg.backend == "rllib":
            rllib.latest(run / "checkpoints")
        else:
            latest_checkpoint(cfg, run / "checkpoints")
    elif holds_run and not overwrite:
        raise ValueError(f"run folder {run} already holds a run: pass --resume to continue it or --overwrite to "
                         "replace it")
    return _Plan(scen, holds_run and not resume, source)


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value))


def train(cfg: TrainConfig, resume: bool = False, overwrite: bool = False, address: str | None = None) -> Path:
    """Train (or resume) and return the path of the final model (an RLlib run: its folder).
    Everything is checked first (:func:`prepare`); the run folder is created when training
    starts. ``address``: the Ray cluster of an RLlib run (None: a local Ray for the run)."""
    import torch

    if address is not None:
        if cfg.backend != "rllib":
            raise ValueError("--address needs --backend rllib (or, for compare/evaluate, --backend ray)")
        from baselines.backends import check_backend

        check_backend("ray", address)
    plan = prepare(cfg, resume, overwrite)
    if cfg.backend == "rllib":
        from baselines.backends import ray_session

        from . import rllib

        with ray_session(address, cfg.num_env_runners + 1), _exclusive(cfg.run_dir):  # Ray first: nothing written
            return rllib.train(cfg, plan, resume, cfg.num_env_runners)
    with _exclusive(cfg.run_dir):
        return _train(cfg, plan, resume, torch)


@contextlib.contextmanager
def _exclusive(run: Path) -> Iterator[None]:
    """Hold ``.RUN.lock`` beside the run folder (created with O_EXCL, holding our pid) for the
    whole run: two trainings into one folder would otherwise both pass the checks and mix
    their files. A lock whose process is gone is taken over."""
    lock = run.parent / f".{run.name}.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            break
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or 0)
                os.kill(pid, 0)
            except (ValueError, ProcessLookupError, FileNotFoundError):
                lock.unlink(missing_ok=True)  # stale: its process is gone
                continue
            except PermissionError:
                pass
            raise ValueError(f"run folder {run} is in use by another training (pid {pid}, lock {lock})") from None
    else:
        raise ValueError(f"cannot lock run folder {run} ({lock})")
    try:
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        yield
    finally:
        lock.unlink(missing_ok=True)


def _venv_meta(cfg: TrainConfig, venv: Any, timesteps: int) -> dict[str, Any]:
    return model_meta(cfg, venv.config, venv.observation_space.shape, venv.action_space.shape, timesteps)


class EvalLog:
    """``eval.csv``: wall_s (training wall time, summed over resumes), timesteps, and the mean fix
    error and mean GDOP (steps 2..N) of the deterministic policy on ``eval_runs`` validation
    episodes (seeds from :data:`VALIDATION_SEED`): quality against wall time. The policy with
    the lowest validation error so far is kept as ``best_model.zip`` (with its
    ``best_model.tdoa.json``: ``evaluate --model RUN/best_model.zip``), as SB3's
    ``EvalCallback`` keeps its best model: early stopping on validation episodes, never on the
    evaluation seeds of the docs' tables."""

    header = "wall_s,timesteps,mean_error_m,mean_gdop_after_first_m\n"

    def __init__(self, cfg: TrainConfig, venv: Any, resume: bool, timesteps: int = 0) -> None:
        import time

        self.cfg, self.venv, self.path = cfg, venv, cfg.run_dir / "eval.csv"
        self.offset = 0.0
        self.best = math.inf
        # a killed run's rows past the checkpoint go (as progress.csv's); a new run starts empty
        rows = truncate_log(self.path, timesteps if resume else -1, self.header, column=1)
        if rows:
            self.offset = rows[-1][0]
            finite = [r[2] for r in rows if math.isfinite(r[2])]
            self.best = min(finite) if finite else math.inf
        best_meta = cfg.run_dir / "best_model.tdoa.json"
        if resume and best_meta.is_file():
            try:
                kept = json.loads(best_meta.read_text()).get("timesteps", math.inf) <= timesteps
            except (ValueError, UnicodeDecodeError):
                kept = False
            if not kept:  # from the discarded timeline: the resumed run finds its own
                for name in ("best_model.zip", "best_model.tdoa.json"):
                    (cfg.run_dir / name).unlink(missing_ok=True)
                self.best = math.inf
        self.start = time.perf_counter()

    def __call__(self, model: Any, timesteps: int) -> float:
        """Evaluate ``model`` now and append a row; the evaluation's own time is not counted."""
        import time

        from baselines.harness import run_episode, summarise

        from .policy import ModelPolicy

        t0 = time.perf_counter()
        wall = self.offset + t0 - self.start
        policy = ModelPolicy.from_model(model, _venv_meta(self.cfg, self.venv, timesteps))
        scen, runs = self.venv.config, self.cfg.eval_runs
        eps = {VALIDATION_SEED + r: run_episode(policy, scen, VALIDATION_SEED + r) for r in range(runs)}
        entry = summarise({"eval": eps}, scen, VALIDATION_SEED, runs)["methods"]["eval"]  # the harness's figures
        err, gdop = (math.nan if entry[k] is None else entry[k] for k in ("mean_error_m", "mean_gdop_after_first_m"))
        with open(self.path, "a") as fh:
            fh.write(f"{wall:.2f},{timesteps},{err:.3f},{gdop:.3f}\n")
        if math.isfinite(err) and err < self.best:  # the validation-best policy, as SB3's EvalCallback keeps it
            self.best = err
            best = self.cfg.run_dir / "best_model.zip"
            with atomic_path(best) as tmp:
                model.save(tmp)
            meta = _venv_meta(self.cfg, self.venv, timesteps) | {"name": self.cfg.run_name + "-best"}
            atomic_write(self.cfg.run_dir / "best_model.tdoa.json", json.dumps(meta, indent=1).encode())
        self.start += time.perf_counter() - t0
        return err


def _train(cfg: TrainConfig, plan: _Plan, resume: bool, torch: Any) -> Path:
    torch.set_num_threads(1)
    run = cfg.run_dir
    venv = make_vec_env(cfg, plan.scenario)
    budget = cfg.budget(venv.config.n_uavs, venv.config.n_steps)
    replaced = None
    if resume:
        model = load_checkpoint(cfg, run / "checkpoints", venv)
        truncate_log(run / "progress.csv", model.num_timesteps)
    else:
        model = make_model(cfg, venv, plan.source)
        if plan.replace_existing:  # --overwrite: only now, and kept until the new run ends
            replaced = move_aside(run, "replaced")
            print(f"moved the previous run to {replaced} (deleted when this run ends)", file=sys.stderr)
        run.mkdir(parents=True, exist_ok=True)
        config = dataclasses.asdict(cfg) | {"scenario_config": plan.scenario.to_dict()}
        atomic_write(run / "config.json", json.dumps(config, indent=1).encode())
        atomic_write(run / "progress.csv", PROGRESS_HEADER.encode())
    evals = EvalLog(cfg, venv, resume, model.num_timesteps) if cfg.eval_every or cfg.imitation else None
    if cfg.imitation:
        from .imitation import imitate

        timesteps = imitate(model, cfg, venv.config, cfg.env == "parallel",
                            on_round=lambda r, steps, loss: evals(model, steps) if evals else None)
    else:
        timesteps = _learn(cfg, model, venv, budget, resume, evals)
    path = run / "model.zip"
    with atomic_path(path) as tmp:
        model.save(tmp)
    atomic_write(run / "model.tdoa.json", json.dumps(_venv_meta(cfg, venv, timesteps), indent=1).encode())
    plot_training_curve(run)
    if replaced is not None:
        shutil.rmtree(replaced, ignore_errors=True)
    return path


def _learn(cfg: TrainConfig, model: Any, venv: Any, budget: int, resume: bool, evals: EvalLog | None) -> int:
    remaining = budget - model.num_timesteps
    if remaining > 0:
        if budget != cfg.timesteps:
            print(f"training to {budget} timesteps: {cfg.timesteps} rounded up to whole rollouts of "
                  f"{cfg.rollout(venv.config.n_uavs)} ({cfg.algo}/{cfg.env}, {venv.num_envs} sub-envs)",
                  file=sys.stderr)
        model.learn(total_timesteps=remaining, callback=_callbacks(cfg, venv, evals), reset_num_timesteps=not resume,
                    tb_log_name="train", progress_bar=cfg.progress_bar)
    return int(model.num_timesteps)


def plot_training_curve(run: Path) -> Path | None:
    """``training_curve.png``: episode return against timesteps (raw and a moving mean)."""
    lines = (run / "progress.csv").read_text().splitlines()[1:]
    if not lines:
        return None
    data = np.array([[float(v) for v in line.split(",")] for line in lines])
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(data[:, 0], data[:, 1], ".", ms=2, alpha=0.4, label="episodes")
    w = max(1, len(data) // 20)
    if len(data) >= w:
        smooth = np.convolve(data[:, 1], np.ones(w) / w, mode="valid")
        ax.plot(data[w - 1:, 0], smooth, lw=2, label=f"mean of {w}")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("episode return")
    ax.set_title(run.name)
    ax.legend()
    path = run / "training_curve.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    return path


OPTIONAL_FLAGS = ("scenario", "log_std_init", "observation", "expert", "rounds", "epochs", "init_from",
                  "eval_every", "eval_runs", "n_copies", "n_steps", "batch_size", "learning_rate", "num_env_runners",
                  "selection", "central_critic", "reward")
"""TrainConfig fields the command line sets only when given (on --resume the run's own otherwise)."""


FINE_TUNE_DEFAULTS = {"learning_rate": 5e-5, "epochs": 3, "batch_size": 2000}
"""PPO's settings for a run started ``--init-from`` an imitation model, where not given: small,
few, large updates. With SB3's (3e-4, 10 epochs of minibatches of 200) the DAgger policy's
validation error grew 13% within 300k timesteps; with these it fell (docs/learning.md)."""


_ONLY_FOR = {"rounds": ("dagger",), "n_steps": ("ppo",), "epochs": ("ppo", "bc", "dagger")}
"""Flags that mean something for some algorithms only: elsewhere they are refused, not ignored."""


def main_train(args: argparse.Namespace) -> int:
    explicit = {k: getattr(args, k) for k in OPTIONAL_FLAGS if getattr(args, k, None) is not None}
    for key, algos in _ONLY_FOR.items():
        if key in explicit and args.algo not in algos:
            raise ValueError(f"--{key.replace('_', '-')} applies to {' and '.join(algos)} only, not --algo {args.algo}")
    if getattr(args, "normalize_obs", False) and getattr(args, "init_from", None) is not None:
        raise ValueError("--normalize-obs and --init-from exclude each other: the source's network (with its "
                         "standardiser, if it has one) is taken over")
    if getattr(args, "normalize_obs", False):
        explicit["normalize_obs"] = True
    if getattr(args, "init_from", None) is not None and args.algo == "ppo" and not args.resume:
        for key, value in FINE_TUNE_DEFAULTS.items():
            explicit.setdefault(key, value)
    timesteps = args.timesteps if args.timesteps is not None else 12_800 if args.algo in IMITATION else 200_000
    backend = getattr(args, "backend", "sb3")
    if backend == "rllib":
        sb3_only = [k for k in ("log_std_init", "eval_every", "eval_runs") if k in explicit]
        if sb3_only:
            raise ValueError(f"--{sb3_only[0].replace('_', '-')} is for the SB3 backend (RLlib runs log progress.csv "
                             "and TensorBoard only)")
        explicit.setdefault("observation", "relative")  # the size-agnostic one, where it exists
    elif "num_env_runners" in explicit:
        raise ValueError("--num-env-runners applies to --backend rllib only")
    cfg = TrainConfig(algo=args.algo, env=args.env, timesteps=timesteps, seed=args.seed, out=args.out,
                      backend=backend, **explicit)
    if args.resume:
        if cfg.imitation:
            raise ValueError(_NOT_RESUMABLE.format(cfg.algo))
        cfg = resume_config(cfg, explicit)
    path = train(cfg, resume=args.resume, overwrite=args.overwrite, address=getattr(args, "address", None))
    curve = "" if cfg.backend == "rllib" else f"\ntraining curve: {cfg.run_dir / 'training_curve.png'}"
    print(f"model: {path}{curve}\ntensorboard: {cfg.run_dir / 'tb'}")
    return 0
