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

ALGOS = ("ppo", "sac")
ENVS = ("central", "parallel")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (saved as ``config.json``).

    Attributes:
        algo: "ppo" or "sac". env: "central" (one controller, action (M, 3)) or "parallel"
        (parameter sharing: every UAV an agent, action (3,)). timesteps: the training budget in
        SB3 timesteps, one per sub-env step: for "central" env steps summed over the copies, for
        "parallel" agent steps (env steps x M x copies). SB3 trains on whole rollouts (PPO:
        ``n_steps`` x sub-envs timesteps; SAC: one step of every sub-env), so the budget is
        rounded up to whole rollouts (:meth:`budget`) and a run ends within one rollout of it.
        seed (>= 0). out: parent folder of the run folder. scenario: "paper" or a TOML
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
            check_int(name, getattr(self, name), 1)
        check_int("seed", self.seed, 0)
        check_int("learning_starts", self.learning_starts, 0)
        check_real("learning_rate", self.learning_rate, 0.0, math.inf, low_open=True)
        check_real("gamma", self.gamma, 0.0, 1.0, low_open=True)
        check_real("log_std_init", self.log_std_init, -20.0, 20.0)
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
        return f"{self.algo}-{self.env}-seed{self.seed}"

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

    def budget(self, n_uavs: int) -> int:
        """``timesteps`` rounded up to whole rollouts: the num_timesteps a run ends at."""
        r = self.rollout(n_uavs)
        return -(-self.timesteps // r) * r


RESUMABLE = ("timesteps", "out", "progress_bar", "checkpoint_every")
"""Fields a resumed run may change; every other one must match the run's config.json."""


def make_vec_env(cfg: TrainConfig, scen: ScenarioConfig | None = None):
    from .vec_env import CentralVecEnv, ParallelVecEnv

    scen = cfg.scenario_config() if scen is None else scen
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


@dataclass
class _Plan:
    scenario: ScenarioConfig
    replace_existing: bool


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
    if resume:
        if not holds_run or not (run / "config.json").is_file():
            raise _no_run(cfg)
        saved = _read_config(run)
        now = dataclasses.asdict(cfg)
        diff = [f"{k}={saved[k]!r} (not {now[k]!r})" for k in now
                if k in saved and k not in RESUMABLE and k != "scenario" and _jsonable(saved[k]) != _jsonable(now[k])]
        if "scenario_config" in saved:
            if _jsonable(saved["scenario_config"]) != _jsonable(scen.to_dict()):
                diff.append(f"scenario {saved.get('scenario')!r} with other values than {cfg.scenario!r}")
        elif saved.get("scenario") != cfg.scenario:
            diff.append(f"scenario={saved.get('scenario')!r} (not {cfg.scenario!r})")
        if diff:
            raise ValueError(f"cannot resume {run}: it was trained with {'; '.join(diff)}")
        latest_checkpoint(cfg, run / "checkpoints")
    elif holds_run and not overwrite:
        raise ValueError(f"run folder {run} already holds a run: pass --resume to continue it or --overwrite to "
                         "replace it")
    return _Plan(scen, holds_run and not resume)


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value))


def _truncate_progress(path: Path, timesteps: int) -> None:
    """Keep the rows of ``progress.csv`` up to ``timesteps`` (a killed run logged past its last
    checkpoint; the resumed run logs those steps again). Partial lines go too."""
    header = "timesteps,episode_return\n"
    rows = path.read_text().splitlines()[1:] if path.is_file() else []
    keep = []
    for line in rows:
        try:
            t, _ = (float(v) for v in line.split(","))
        except ValueError:
            continue
        if t <= timesteps:
            keep.append(line + "\n")
    atomic_write(path, (header + "".join(keep)).encode())


def train(cfg: TrainConfig, resume: bool = False, overwrite: bool = False) -> Path:
    """Train (or resume) and return the path of the final model. Everything is checked first
    (:func:`prepare`); the run folder is created when training starts."""
    import torch

    plan = prepare(cfg, resume, overwrite)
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


def _train(cfg: TrainConfig, plan: _Plan, resume: bool, torch: Any) -> Path:
    torch.set_num_threads(1)
    run = cfg.run_dir
    venv = make_vec_env(cfg, plan.scenario)
    budget = cfg.budget(venv.config.n_uavs)
    replaced = None
    if resume:
        model = load_checkpoint(cfg, run / "checkpoints", venv)
        _truncate_progress(run / "progress.csv", model.num_timesteps)
    else:
        model = make_model(cfg, venv)
        if plan.replace_existing:  # --overwrite: only now, and kept until the new run ends
            replaced = move_aside(run, "replaced")
            print(f"moved the previous run to {replaced} (deleted when this run ends)", file=sys.stderr)
        run.mkdir(parents=True, exist_ok=True)
        config = dataclasses.asdict(cfg) | {"scenario_config": plan.scenario.to_dict()}
        atomic_write(run / "config.json", json.dumps(config, indent=1).encode())
        atomic_write(run / "progress.csv", b"timesteps,episode_return\n")
    remaining = budget - model.num_timesteps
    if remaining > 0:
        if budget != cfg.timesteps:
            print(f"training to {budget} timesteps: {cfg.timesteps} rounded up to whole rollouts of "
                  f"{cfg.rollout(venv.config.n_uavs)} ({cfg.algo}/{cfg.env}, {venv.num_envs} sub-envs)",
                  file=sys.stderr)
        model.learn(total_timesteps=remaining, callback=_callbacks(cfg, venv), reset_num_timesteps=not resume,
                    tb_log_name="train", progress_bar=cfg.progress_bar)
    path = run / "model.zip"
    with atomic_path(path) as tmp:
        model.save(tmp)
    meta = {"algo": cfg.algo, "env": cfg.env, "name": cfg.run_name, "scenario": venv.config.to_dict(),
            "timesteps": int(model.num_timesteps), "seed": cfg.seed,
            "observation_shape": list(venv.observation_space.shape), "action_shape": list(venv.action_space.shape)}
    atomic_write(run / "model.tdoa.json", json.dumps(meta, indent=1).encode())
    plot_training_curve(run)
    if replaced is not None:
        shutil.rmtree(replaced, ignore_errors=True)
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
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    return path


def main_train(args: argparse.Namespace) -> int:
    explicit = {k: v for k, v in (("scenario", args.scenario), ("log_std_init", args.log_std_init)) if v is not None}
    cfg = TrainConfig(algo=args.algo, env=args.env, timesteps=args.timesteps, seed=args.seed, out=args.out, **explicit)
    if args.resume:
        cfg = resume_config(cfg, explicit)
    path = train(cfg, resume=args.resume, overwrite=args.overwrite)
    print(f"model: {path}\ntraining curve: {cfg.run_dir / 'training_curve.png'}\ntensorboard: {cfg.run_dir / 'tb'}")
    return 0
