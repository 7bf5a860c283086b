"""stable-baselines3's PPO and SAC (``--backend sb3``, the default), central or parameter sharing.

Run folder ``OUT/{run_name}/``: ``config.json``, ``tb/`` (TensorBoard), ``checkpoints/step_N.*``
(exact: model and optimiser, the VecEnv's full state, SB3's last observation, torch/numpy/python
RNG states, SAC's replay buffer), ``progress.csv`` (timesteps, episode return),
``training_curve.png``, ``eval.csv`` and ``best_model.zip`` with ``--eval-every``, and the final
``model.zip`` with ``model.tdoa.json`` (what ``evaluate`` needs to rebuild the observation).
Checkpoints are taken at the start of a rollout, where nothing is half-collected, so ``--resume``
continues exactly as an uninterrupted run would (``tests/test_agents.py`` checks it); a resumed
run first drops the rows of ``progress.csv`` past its checkpoint (a killed run's).
"""

from __future__ import annotations

import pickle
import random
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from baselines.fileio import atomic_path, atomic_write
from tdoa_env import ScenarioConfig, ScenarioDistribution
from tdoa_env.envs.interface import CREDITS

from ..runs import model_meta, plot_training_curve, truncate_log, write_meta
from ..validation import EvalLog
from .base import Params, Plan, TrainerBase, option

if TYPE_CHECKING:
    from ..config import TrainConfig

__all__ = ["SB3Params", "PPOParams", "SACParams", "PPOTrainer", "SACTrainer", "Session", "make_vec_env",
           "make_model", "load_source", "save_checkpoint", "load_checkpoint", "latest_checkpoint", "SB3Trainer"]


EXTRACTORS = ("mlp", "set")
"""The policies' features extractors (``--extractor``): ``mlp`` (the observation flattened,
standardised for the imitation trainers and with ``--normalize-obs``) or ``set``
(:class:`agents.nets.SetEncoder`)."""


@dataclass(frozen=True)
class SB3Params(Params):
    """What every SB3-trained run takes (PPO, SAC and the imitation trainers)."""

    log_std_init: float | None = option(
        None, "initial log std of the Gaussian actions (default: 0 for ppo, SB3's state-dependent head for sac, -1 "
              "for bc/dagger; an --init-from run keeps its source's)", low=-20.0, high=20.0)
    eval_every: int = option(0, "timesteps between evaluations on validation episodes, logged to eval.csv, the "
                                "best kept as best_model.zip (0: none; bc/dagger: after every round)", low=0,
                             resumable=True)
    eval_runs: int = option(5, "validation episodes per evaluation", low=1, resumable=True)
    extractor: str = option("mlp", "the policy's features extractor: mlp (the flat observation) or set (a "
                                   "permutation-invariant deep-sets encoder over the set members and the neighbours; "
                                   "--env parallel --observation relative)", choices=EXTRACTORS)
    compiled: bool = option(False, "train on the compiled simulation step where it covers the scenario "
                                   "(tdoa_env.core.compiled_covers): the same episodes but the track's last bits "
                                   "(docs/performance.md), several times one env's steps/s (the env's share of a "
                                   "run: docs/learning.md)", resumable=True)

    def extractor_tag(self) -> str:
        """``-set`` for the set encoder (the run name's), else ``""``."""
        return "" if self.extractor == "mlp" else f"-{self.extractor}"


@dataclass(frozen=True)
class _FromSource(SB3Params):
    init_from: str | None = option(None, "a model.zip whose policy weights start this run (a bc/dagger or ppo run's; "
                                         "same spaces); its network layout is taken over; for ppo, unless given, "
                                         "--learning-rate 5e-5 --epochs 3 --batch-size 2000 then")
    normalize_obs: bool = option(False, "standardise observations inside the policy, statistics frozen from the "
                                        "first data")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.init_from is not None and self.normalize_obs:
            raise ValueError("--normalize-obs and --init-from exclude each other: the source's network (with its "
                             "standardiser, if it has one) is taken over")

    def tags(self) -> str:
        return ("-init" if self.init_from else "") + self.extractor_tag()


@dataclass(frozen=True)
class PPOParams(_FromSource):
    n_steps: int = option(100, "rollout length per sub-env", low=1)
    epochs: int = option(10, "passes over each rollout (SB3's n_epochs)", low=1)
    central_critic: bool = option(False, "a centralised critic (MAPPO-style, --env parallel: the critic also sees "
                                         "the swarm's state, the shared actor only each UAV's own observation)")
    credit: str = option("shared", "each agent's learning signal with --env parallel: shared (the team's accuracy "
                                   "term), difference (the term minus what it would have been had the UAV held "
                                   "its course) or bids (with --selection action: the shared term plus the term "
                                   "minus what it would have been had the UAV's bid flipped its membership of the "
                                   "set)", choices=CREDITS)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.central_critic and (self.init_from is not None or self.normalize_obs):
            raise ValueError("--central-critic trains from scratch (no --init-from or --normalize-obs)")

    def tags(self) -> str:
        return super().tags() + ("-cc" if self.central_critic else "") + (
            "" if self.credit == "shared" else f"-{self.credit}")


@dataclass(frozen=True)
class SACParams(_FromSource):
    learning_starts: int = option(1000, "steps of uniform random actions before learning", low=0)


FINE_TUNE_DEFAULTS = {"learning_rate": 5e-5, "epochs": 3, "batch_size": 2000}
"""PPO's settings for a run started ``--init-from`` a model, where not given: small, few, large
updates. With SB3's (3e-4, 10 epochs of minibatches of 200) the DAgger policy's validation error
grew 13% within 300k timesteps; with these it fell (docs/learning.md)."""


@dataclass
class Session:
    """An SB3 run in progress: its VecEnv, model, budget and validation log."""

    venv: Any
    model: Any
    budget: int
    evals: EvalLog | None = None


def make_vec_env(cfg: TrainConfig, scen: ScenarioConfig | ScenarioDistribution | None = None) -> Any:
    """The run's SB3 VecEnv (``n_copies`` episodes; parameter sharing with ``env="parallel"``), seeded."""
    from ..vec_env import CentralVecEnv, ParallelVecEnv

    scen = cfg.scenario_config() if scen is None else scen
    cls = CentralVecEnv if cfg.env == "central" else ParallelVecEnv
    extra: dict[str, Any] = {"central_critic": True} if cfg.get("central_critic") else {}
    if cfg.get("credit", "shared") != "shared":
        extra["credit"] = cfg.get("credit")
    if cfg.get("compiled", False):
        extra["compiled"] = True
    venv = cls(cfg.n_copies, scen, observation=cfg.observation, selection=cfg.selection, reward=cfg.reward, **extra)
    venv.seed(cfg.seed)
    return venv


def load_source(cfg: TrainConfig, venv: Any) -> Any:
    """The ``init_from`` model, loaded and checked against this run's spaces (``ValueError``
    naming the mismatch): before anything is created."""
    from ..policy import ModelPolicy, model_class

    init_from = cfg.get("init_from")
    assert init_from is not None
    source = ModelPolicy(init_from)  # ValueError: missing, not ours, unreadable
    want_obs, want_act = tuple(venv.observation_space.shape), tuple(venv.action_space.shape)
    have_obs, have_act = tuple(source.model.observation_space.shape), tuple(source.model.action_space.shape)
    if (have_obs, have_act) != (want_obs, want_act):
        raise ValueError(f"incompatible --init-from {init_from}: its observation/action spaces are {have_obs}/"
                         f"{have_act}, this run's ({cfg.env}, observation {cfg.observation}) {want_obs}/{want_act}")
    have, trainer = model_class(source.meta).__name__, _sb3(cfg)
    if trainer.on_policy and have != trainer.model_class:  # an on-policy run takes its own class's policy only
        raise ValueError(f"incompatible --init-from {init_from}: a {have} model cannot start a {trainer.model_class} "
                         "run")
    return source.model


def check_extractor(cfg: TrainConfig) -> None:
    """``--extractor set`` reads the relative observation of one agent (``ValueError`` otherwise)."""
    if cfg.get("extractor", "mlp") == "set":
        if cfg.env != "parallel" or cfg.observation != "relative":
            raise ValueError("--extractor set reads one agent's relative observation: --env parallel --observation "
                             f"relative (got --env {cfg.env} --observation {cfg.observation})")
        if cfg.get("central_critic") or cfg.get("init_from") is not None:
            raise ValueError("--extractor set trains from scratch with the actor-critic's own critic (no "
                             "--central-critic or --init-from: an --init-from run takes its source's extractor)")


def std_init(cfg: TrainConfig) -> float | None:
    """The log std to start with (None: keep the ``init_from`` source's, or SAC's own head)."""
    given = cfg.get("log_std_init")
    if given is not None:
        return float(given)
    if cfg.get("init_from") is not None:
        return None
    trainer = cfg.trainer
    return trainer.default_log_std if isinstance(trainer, SB3Trainer) else None


def make_model(cfg: TrainConfig, venv: Any, source: Any = None) -> Any:
    """A fresh SB3 model for the run (PPO for ppo/bc/dagger, SAC for sac); with ``source`` (the
    ``init_from`` model) its network layout and then its weights."""
    import stable_baselines3
    from torch import nn

    from ..nets import SetEncoder, Standardize, set_log_std, transfer_weights

    trainer = cfg.trainer
    if not isinstance(trainer, SB3Trainer):
        raise ValueError(f"make_model builds stable-baselines3 models, not --backend {cfg.backend}")
    standardized = bool(cfg.get("normalize_obs")) or trainer.standardized
    policy_kwargs: dict[str, Any] = {"net_arch": list(cfg.net_arch)}
    if cfg.get("extractor", "mlp") == "set":  # standardising inside it, identity until set
        policy_kwargs["features_extractor_class"] = SetEncoder
    elif standardized:
        policy_kwargs["features_extractor_class"] = Standardize
    if source is not None:
        skw = dict(source.policy_kwargs)
        keep = ("net_arch", "features_extractor_class", "activation_fn")
        policy_kwargs = {k: skw[k] for k in keep if k in skw}
        if not trainer.on_policy and not hasattr(source.policy, "actor"):  # a PPO-format actor into SAC
            policy_kwargs["activation_fn"] = skw.get("activation_fn", nn.Tanh)  # the source's (PPO's default)
            arch = skw.get("net_arch", [64, 64])
            pi = list(arch.get("pi", [])) if isinstance(arch, dict) else list(arch)
            policy_kwargs["net_arch"] = {"pi": pi, "qf": pi}  # the critics start afresh, as wide
    policy: Any = "MlpPolicy"
    if cfg.get("central_critic"):
        from tdoa_env.envs.interface import per_agent_dim

        from ..nets import CentralCriticPolicy

        policy = CentralCriticPolicy
        policy_kwargs["actor_dim"] = per_agent_dim(venv.config, cfg.observation)
    kwargs = dict(policy=policy, env=venv, learning_rate=cfg.learning_rate, gamma=cfg.gamma, seed=cfg.seed,
                  device="cpu", verbose=0, tensorboard_log=str(cfg.run_dir / "tb"), policy_kwargs=policy_kwargs)
    std = std_init(cfg)
    if trainer.on_policy and std is not None:
        policy_kwargs["log_std_init"] = std
    model = getattr(stable_baselines3, trainer.model_class)(**trainer.model_kwargs(cfg), **kwargs)
    if source is not None:
        transfer_weights(source, model, std)
    elif std is not None and not trainer.on_policy:
        set_log_std(model.policy, std)
    elif cfg.get("normalize_obs"):
        from ..nets import set_standardizer

        set_standardizer(model.policy, _warmup_observations(cfg, venv))
    return model


def _warmup_observations(cfg: TrainConfig, venv: Any) -> np.ndarray:
    """The observations of one mission flown with zero actions on fresh copies (the
    standardiser's statistics for an RL run from scratch); ``venv`` is left untouched."""
    probe = make_vec_env(cfg, venv.scenario)
    obs = [probe.reset()]
    zero = np.zeros((probe.num_envs, *probe.action_space.shape), dtype=np.float32)
    for _ in range(venv.config.n_steps - 1):
        o, *_ = probe.step(zero)
        obs.append(o)
    rows = np.concatenate(obs)
    if probe.distribution and probe.per_agent:  # not a smaller swarm's padded sub-envs
        rows = rows[np.any(rows != 0, axis=tuple(range(1, rows.ndim)))]
    return rows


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
    if _off_policy(cfg):
        with atomic_path(stem.with_suffix(".buffer.pkl")) as tmp:
            model.save_replay_buffer(tmp)
    atomic_write(directory / "latest.txt", stem.name.encode())  # last: it names only complete checkpoints
    return stem


def load_checkpoint(cfg: TrainConfig, directory: Path, venv: Any) -> Any:
    """The model of the latest checkpoint with every saved state restored."""
    import torch

    from ..policy import model_class

    stem = latest_checkpoint(cfg, directory)
    try:
        model = model_class({"sb3_class": _sb3(cfg).model_class}).load(stem.with_suffix(".zip"), env=venv, device="cpu",
                                                     tensorboard_log=str(cfg.run_dir / "tb"))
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
    if _off_policy(cfg):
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
    need = [".zip", ".state.pkl"] + ([".buffer.pkl"] if _off_policy(cfg) else [])
    missing = [stem.with_suffix(s).name for s in need if not stem.with_suffix(s).is_file()]
    if not stem.name.startswith("step_") or missing:
        raise ValueError(f"broken checkpoint {stem} in {directory}: missing {', '.join(missing) or 'its name'}")
    return stem


def _sb3(cfg: TrainConfig) -> SB3Trainer:
    trainer = cfg.trainer
    if not isinstance(trainer, SB3Trainer):
        raise ValueError(f"stable-baselines3 checkpoints are for --backend sb3, not --backend {cfg.backend}")
    return trainer


def _off_policy(cfg: TrainConfig) -> bool:
    """Whether the run's checkpoints carry a replay buffer."""
    return not _sb3(cfg).on_policy


def _callbacks(cfg: TrainConfig, venv: Any, evals: Any = None) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    eval_every = cfg.get("eval_every", 0)

    class ExactCheckpoint(BaseCallback):
        """Checkpoint at the start of a rollout once ``checkpoint_every`` timesteps have passed;
        append finished episodes to ``progress.csv``."""

        def __init__(self) -> None:
            super().__init__()
            self.last = 0

        def _on_training_start(self) -> None:
            self.last = self.model.num_timesteps
            self.last_eval = self.model.num_timesteps if self.model.num_timesteps else -eval_every
            self.csv = open(cfg.run_dir / "progress.csv", "a")  # noqa: SIM115 - closed at training end

        def _on_rollout_start(self) -> None:
            if self.model.num_timesteps - self.last >= cfg.checkpoint_every:
                save_checkpoint(self.model, venv, cfg, cfg.run_dir / "checkpoints")
                self.last = self.model.num_timesteps
            if evals is not None and self.model.num_timesteps - self.last_eval >= eval_every:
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


class SB3Trainer(TrainerBase):
    """What PPO, SAC and the imitation trainers share: the VecEnv, the SB3 model, the final save."""

    backend: ClassVar[str] = "sb3"
    model_class: ClassVar[str] = "PPO"
    """The stable-baselines3 class of its models (built by :func:`make_model`, written into
    ``model.tdoa.json``)."""
    on_policy: ClassVar[bool] = True
    """On-policy (PPO, A2C: the Gaussian's log std a parameter, rollouts of ``n_steps``) or off
    (SAC, TD3: a replay buffer in every checkpoint)."""
    default_log_std: ClassVar[float | None] = 0.0
    standardized: ClassVar[bool] = False
    """Observations always standardised inside the policy (the imitation trainers)."""

    def validate(self, cfg: TrainConfig) -> None:
        check_extractor(cfg)

    def check(self, cfg: TrainConfig, scenario: ScenarioConfig, resume: bool) -> Any:
        if resume:
            latest_checkpoint(cfg, cfg.run_dir / "checkpoints")
            return None
        if cfg.get("init_from") is not None:
            return load_source(cfg, make_vec_env(cfg, scenario))
        return None

    def model_kwargs(self, cfg: TrainConfig) -> dict[str, Any]:
        """The algorithm's own arguments of its SB3 class (the shared ones are added)."""
        return {"n_steps": cfg.get("n_steps", 100), "batch_size": cfg.batch_size, "n_epochs": cfg.get("epochs", 10)}

    def rollout(self, cfg: TrainConfig, n_uavs: int) -> int:
        """Timesteps SB3 collects between two updates (on-policy: a rollout; off: one vec step)."""
        return cfg.n_envs(n_uavs) * (int(cfg.get("n_steps", 1)) if self.on_policy else 1)

    def budget(self, cfg: TrainConfig, n_uavs: int, n_steps: int) -> int:
        r = self.rollout(cfg, n_uavs)
        return -(-int(cfg.timesteps or 0) // r) * r

    def build(self, cfg: TrainConfig, plan: Plan) -> Session:
        import torch

        torch.set_num_threads(1)
        venv = make_vec_env(cfg, plan.scenario)
        return Session(venv, make_model(cfg, venv, plan.source), self.budget(cfg, venv.config.n_uavs,
                                                                            venv.config.n_steps))

    def resume(self, cfg: TrainConfig, plan: Plan) -> Session:
        import torch

        torch.set_num_threads(1)
        venv = make_vec_env(cfg, plan.scenario)
        model = load_checkpoint(cfg, cfg.run_dir / "checkpoints", venv)
        truncate_log(cfg.run_dir / "progress.csv", model.num_timesteps)
        return Session(venv, model, self.budget(cfg, venv.config.n_uavs, venv.config.n_steps))

    def _evals(self, cfg: TrainConfig, session: Session, resume: bool, always: bool = False) -> EvalLog | None:
        if cfg.get("eval_every", 0) or always:
            session.evals = EvalLog(cfg, session.venv, resume, session.model.num_timesteps)
        return session.evals

    def learn(self, cfg: TrainConfig, session: Session, resume: bool) -> int:
        model, venv = session.model, session.venv
        evals = self._evals(cfg, session, resume)
        remaining = session.budget - model.num_timesteps
        if remaining > 0:
            if session.budget != cfg.timesteps:
                print(f"training to {session.budget} timesteps: {cfg.timesteps} rounded up to whole rollouts of "
                      f"{self.rollout(cfg, venv.config.n_uavs)} ({cfg.algo}/{cfg.env}, {venv.num_envs} sub-envs)",
                      file=sys.stderr)
            model.learn(total_timesteps=remaining, callback=_callbacks(cfg, venv, evals),
                        reset_num_timesteps=not resume, tb_log_name="train", progress_bar=cfg.progress_bar)
        return int(model.num_timesteps)

    def save(self, cfg: TrainConfig, session: Session, timesteps: int) -> Path:
        run, venv = cfg.run_dir, session.venv
        path = run / "model.zip"
        with atomic_path(path) as tmp:
            session.model.save(tmp)
        write_meta(run / "model.tdoa.json", model_meta(cfg, venv.scenario, venv.observation_space.shape,
                                                       venv.action_space.shape, timesteps,
                                                       sb3_class=self.model_class))
        plot_training_curve(run)
        return path


class PPOTrainer(SB3Trainer):
    algo: ClassVar[str] = "ppo"
    params: ClassVar[type[Params]] = PPOParams
    default_timesteps: ClassVar[int] = 200_000
    description: ClassVar[str] = "(PPO)"

    def validate(self, cfg: TrainConfig) -> None:
        super().validate(cfg)
        if cfg.get("central_critic") and cfg.env != "parallel":
            raise ValueError("--central-critic trains PPO with --env parallel on the sb3 backend, from scratch "
                             "(no --init-from or --normalize-obs)")
        if cfg.get("credit") != "shared" and cfg.env != "parallel":
            raise ValueError(f"--credit {cfg.get('credit')} is a per-agent signal: it trains PPO with --env parallel")
        if cfg.get("credit") == "bids" and cfg.selection != "action":
            raise ValueError("--credit bids credits each UAV's bid for the set: it trains with --selection action")

    def cli_defaults(self, explicit: dict[str, Any], resume: bool) -> dict[str, Any]:
        return dict(FINE_TUNE_DEFAULTS) if explicit.get("init_from") is not None and not resume else {}


class SACTrainer(SB3Trainer):
    algo: ClassVar[str] = "sac"
    params: ClassVar[type[Params]] = SACParams
    default_timesteps: ClassVar[int] = 200_000
    description: ClassVar[str] = "(SAC)"
    model_class: ClassVar[str] = "SAC"
    on_policy: ClassVar[bool] = False
    default_log_std: ClassVar[float | None] = None  # SB3's state-dependent head

    def model_kwargs(self, cfg: TrainConfig) -> dict[str, Any]:
        return {"batch_size": cfg.batch_size, "learning_starts": cfg.get("learning_starts"), "buffer_size": 200_000}
