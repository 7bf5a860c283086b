"""Training stable-baselines3 agents on the TDOA swarm (PPO and SAC; central or parameter sharing).

Run folder ``OUT/{algo}-{env}-seed{seed}/``: ``config.json``, ``tb/`` (TensorBoard),
``checkpoints/step_N.*`` (exact: model and optimiser, the VecEnv's full state, SB3's last
observation, torch/numpy/python RNG states, SAC's replay buffer), ``progress.csv`` (timesteps,
episode return), ``training_curve.png``, and the final ``model.zip`` with ``model.tdoa.json``
(what ``evaluate`` needs to rebuild the observation). Checkpoints are taken at the start of a
rollout, where nothing is half-collected, so ``--resume`` continues exactly as an uninterrupted
run would (``tests/test_agents.py`` checks it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pickle
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tdoa_env import ScenarioConfig

ALGOS = ("ppo", "sac")
ENVS = ("central", "parallel")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (saved as ``config.json``).

    Attributes:
        algo: "ppo" or "sac". env: "central" (one controller, action (M, 3)) or "parallel"
        (parameter sharing: every UAV an agent, action (3,)). timesteps: SB3 timesteps (one per
        sub-env step). seed. out: parent folder of the run folder. scenario: "paper" or a TOML
        path. n_copies: simulated episode copies (central: sub-envs; parallel: each holds M).
        checkpoint_every: timesteps between checkpoints. learning_rate, gamma, n_steps (PPO
        rollout length per sub-env), batch_size, net_arch, learning_starts (SAC), log_std_init
        (PPO's initial log std of its Gaussian actions; SB3's 0 means std 1, mostly clipped noise
        over 60 action dimensions).
        progress_bar: SB3's (tqdm + rich).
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
    log_std_init: float = 0.0
    progress_bar: bool = True

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if self.env not in ENVS:
            raise ValueError(f"env must be one of {ENVS}, got {self.env!r}")
        for name in ("timesteps", "n_copies", "checkpoint_every", "n_steps", "batch_size"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")

    @property
    def run_name(self) -> str:
        return f"{self.algo}-{self.env}-seed{self.seed}"

    @property
    def run_dir(self) -> Path:
        return Path(self.out) / self.run_name

    def scenario_config(self) -> ScenarioConfig:
        return ScenarioConfig() if self.scenario == "paper" else ScenarioConfig.from_toml(self.scenario)


def make_vec_env(cfg: TrainConfig):
    from .vec_env import CentralVecEnv, ParallelVecEnv

    scen = cfg.scenario_config()
    venv = CentralVecEnv(cfg.n_copies, scen) if cfg.env == "central" else ParallelVecEnv(cfg.n_copies, scen)
    venv.seed(cfg.seed)
    return venv


def make_model(cfg: TrainConfig, venv: Any):
    from stable_baselines3 import PPO, SAC

    kwargs = dict(policy="MlpPolicy", env=venv, learning_rate=cfg.learning_rate, gamma=cfg.gamma, seed=cfg.seed,
                  device="cpu", verbose=0, tensorboard_log=str(cfg.run_dir / "tb"),
                  policy_kwargs={"net_arch": list(cfg.net_arch)})
    if cfg.algo == "ppo":
        kwargs["policy_kwargs"]["log_std_init"] = cfg.log_std_init
        return PPO(n_steps=cfg.n_steps, batch_size=cfg.batch_size, **kwargs)
    return SAC(batch_size=cfg.batch_size, learning_starts=cfg.learning_starts, buffer_size=200_000,
               **kwargs)


def _load_model(cfg: TrainConfig, path: Path, venv: Any):
    from stable_baselines3 import PPO, SAC

    cls = PPO if cfg.algo == "ppo" else SAC
    return cls.load(path, env=venv, device="cpu", tensorboard_log=str(cfg.run_dir / "tb"))


def save_checkpoint(model: Any, venv: Any, cfg: TrainConfig, directory: Path) -> Path:
    """Write an exact checkpoint ``step_N.zip`` + ``step_N.state.pkl`` (+ replay buffer)."""
    import torch

    directory.mkdir(parents=True, exist_ok=True)
    stem = directory / f"step_{model.num_timesteps}"
    model.save(stem.with_suffix(".zip"))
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
    with open(stem.with_suffix(".state.pkl"), "wb") as fh:
        pickle.dump(extras, fh)
    if cfg.algo == "sac":
        model.save_replay_buffer(stem.with_suffix(".buffer.pkl"))
    (directory / "latest.txt").write_text(stem.name)
    return stem


def load_checkpoint(cfg: TrainConfig, directory: Path, venv: Any):
    """The model of the latest checkpoint with every saved state restored."""
    import torch

    latest = directory / "latest.txt"
    if not latest.is_file():
        raise ValueError(f"no checkpoint to resume in {directory}")
    stem = directory / latest.read_text().strip()
    model = _load_model(cfg, stem.with_suffix(".zip"), venv)
    with open(stem.with_suffix(".state.pkl"), "rb") as fh:
        extras = pickle.load(fh)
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


def _callbacks(cfg: TrainConfig, venv: Any):
    from stable_baselines3.common.callbacks import BaseCallback

    class ExactCheckpoint(BaseCallback):
        """Checkpoint at the start of a rollout once ``checkpoint_every`` timesteps have passed;
        append finished episodes to ``progress.csv``."""

        def __init__(self) -> None:
            super().__init__()
            self.last = 0

        def _on_training_start(self) -> None:
            self.last = self.model.num_timesteps
            self.csv = open(cfg.run_dir / "progress.csv", "a")  # noqa: SIM115 - closed at training end

        def _on_rollout_start(self) -> None:
            if self.model.num_timesteps - self.last >= cfg.checkpoint_every:
                save_checkpoint(self.model, venv, cfg, cfg.run_dir / "checkpoints")
                self.last = self.model.num_timesteps

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    self.csv.write(f"{self.num_timesteps},{info['episode']['r']:.6f}\n")
            return True

        def _on_training_end(self) -> None:
            # after the last update: as clean a boundary as a rollout start
            save_checkpoint(self.model, venv, cfg, cfg.run_dir / "checkpoints")
            self.csv.close()

    return ExactCheckpoint()


def train(cfg: TrainConfig, resume: bool = False) -> Path:
    """Train (or resume) and return the path of the final model."""
    import torch

    torch.set_num_threads(1)
    run = cfg.run_dir
    run.mkdir(parents=True, exist_ok=True)
    venv = make_vec_env(cfg)
    if resume:
        saved = json.loads((run / "config.json").read_text())
        if saved["algo"] != cfg.algo or saved["env"] != cfg.env:
            raise ValueError(f"run folder {run} holds a {saved['algo']}/{saved['env']} run")
        model = load_checkpoint(cfg, run / "checkpoints", venv)
    else:
        (run / "progress.csv").write_text("timesteps,episode_return\n")
        (run / "config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=1))
        model = make_model(cfg, venv)
    remaining = cfg.timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=_callbacks(cfg, venv), reset_num_timesteps=not resume,
                    tb_log_name="train", progress_bar=cfg.progress_bar)
    path = run / "model.zip"
    model.save(path)
    meta = {"algo": cfg.algo, "env": cfg.env, "name": cfg.run_name, "scenario": venv.config.to_dict(),
            "timesteps": int(model.num_timesteps), "seed": cfg.seed,
            "observation_shape": list(venv.observation_space.shape), "action_shape": list(venv.action_space.shape)}
    (run / "model.tdoa.json").write_text(json.dumps(meta, indent=1))
    plot_training_curve(run)
    return path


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
    fig.savefig(path, bbox_inches="tight")
    return path


def main_train(args: argparse.Namespace) -> int:
    cfg = TrainConfig(algo=args.algo, env=args.env, timesteps=args.timesteps, seed=args.seed, out=args.out,
                      scenario=args.scenario, log_std_init=args.log_std_init)
    if args.scenario != "paper" and not Path(args.scenario).is_file():
        raise ValueError(f"scenario file not found: {args.scenario}")
    path = train(cfg, resume=args.resume)
    print(f"model: {path}\ntraining curve: {cfg.run_dir / 'training_curve.png'}\ntensorboard: {cfg.run_dir / 'tb'}")
    return 0
