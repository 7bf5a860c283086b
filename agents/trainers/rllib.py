"""RLlib training: multi-agent PPO with one shared policy on the PettingZoo env (``--backend rllib``).

RLlib's new API stack, unchanged: ``ParallelPettingZooEnv`` over :class:`~tdoa_env.TdoaSwarmParallelEnv`
(the relative observation by default here: the size-agnostic one), every ``uav_i`` mapped to
the module ``shared``. Needs the ``distributed`` extra (Ray pins gymnasium 1.2.2, so it lives
in its own venv: ``make test-distributed`` builds ``.venv-ray``).

Run folder ``OUT/ppo-rllib-parallel[-relative]-seedS/``, the layout of SB3 runs: ``config.json``,
``progress.csv`` (agent timesteps, RLlib's mean episode return per agent, smoothed over its
last 100 episodes), ``tb/`` (TensorBoard scalars of every iteration), ``checkpoints/step_N/``
(RLlib algorithm checkpoints, renamed into place, ``latest.txt`` naming the last complete one),
``model-step_N/`` (the shared RLModule's checkpoint) and ``model.tdoa.json``, written last and
naming it, so that an interrupted run leaves the old model or the new one;
``tdoa-swarm evaluate --model RUN_FOLDER`` flies that module through the harness like any
policy (the Gaussian's mean, clipped to the box).

Budget: ``timesteps`` are agent steps, as for SB3's parallel runs (env steps x M); every
iteration samples ``n_steps x n_copies x M`` agent steps (``train_batch_size_per_learner``,
RLlib counting agent steps) and runs ``epochs`` passes of minibatches of ``batch_size`` agent
steps (at most the batch). ``--resume`` restores the algorithm from the last checkpoint
(weights, optimiser, counters, the env-runner count: a resume must keep the run's settings);
unlike the SB3 path it is not bit-exact, RLlib's env runners restart their episodes.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from baselines.fileio import atomic_write
from tdoa_env import ScenarioConfig, ScenarioDistribution
from tdoa_env.envs.interface import observation_space_of

from ..runs import model_meta, replace_folder, truncate_log, write_meta
from .base import Params, Plan, TrainerBase, option

if TYPE_CHECKING:
    from ..config import TrainConfig

__all__ = ["RLlibPPOParams", "RLlibPPOTrainer", "algorithm_config", "latest", "RLlibModel"]

ENV_NAME = "tdoa_swarm_parallel"
MODULE = "shared"


@dataclass(frozen=True)
class RLlibPPOParams(Params):
    n_steps: int = option(100, "rollout length per sub-env", low=1)
    epochs: int = option(10, "passes over each iteration's batch (RLlib's num_epochs)", low=1)
    num_env_runners: int = option(0, "RLlib env runners (0: sampling in the driver)", low=0)


def _check_rllib(cfg: TrainConfig, scen: ScenarioConfig | ScenarioDistribution | None = None) -> None:
    """What RLlib runs here, refused before anything is created (``ValueError``, one line)."""
    if isinstance(scen, ScenarioDistribution):
        raise ValueError("--backend rllib trains on one scenario; a scenario distribution trains with --backend sb3")
    try:
        import ray.rllib  # noqa: F401
    except ImportError:
        raise ValueError("--backend rllib needs RLlib, which is not installed: pip install -e '.[rl,distributed]' "
                         "(torch==2.13.0 first), or make test-distributed, which builds .venv-ray") from None
    if scen is not None:
        try:
            with _quiet_rllib():
                algorithm_config(cfg, scen, cfg.get("num_env_runners")).validate()
        except Exception as exc:  # RLlib's own checks of the settings
            raise ValueError(f"RLlib refuses these settings: {' '.join(str(exc).split())[:300]}") from None


def _make_env(env_config: dict[str, Any]) -> Any:
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from tdoa_env import TdoaSwarmParallelEnv

    scen = ScenarioConfig.from_dict(env_config["scenario"])
    return ParallelPettingZooEnv(TdoaSwarmParallelEnv(scen, observation=env_config["observation"]))


def _mapping(agent_id: Any, episode: Any = None, **kwargs: Any) -> str:
    return MODULE


def algorithm_config(cfg: TrainConfig, scen: ScenarioConfig, num_env_runners: int) -> Any:
    """The RLlib ``PPOConfig`` of a run (see the module doc for the budget's units)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    register_env(ENV_NAME, _make_env)
    batch = cfg.get("n_steps") * cfg.n_copies * scen.n_uavs  # agent steps per iteration (count_steps_by)
    model = DefaultModelConfig(fcnet_hiddens=list(cfg.net_arch), fcnet_activation="tanh")
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config={"scenario": scen.to_dict(), "observation": cfg.observation})
        .env_runners(num_env_runners=num_env_runners, rollout_fragment_length="auto")
        .multi_agent(policies={MODULE}, policy_mapping_fn=_mapping, count_steps_by="agent_steps")
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={MODULE: RLModuleSpec(model_config=model)}))
        .training(train_batch_size_per_learner=batch, minibatch_size=min(cfg.batch_size, batch),
                  num_epochs=cfg.get("epochs"), lr=cfg.learning_rate, gamma=cfg.gamma)
        .debugging(seed=cfg.seed)
    )


def _agent_steps(result: dict[str, Any]) -> int:
    steps = result.get("env_runners", {}).get("num_agent_steps_sampled_lifetime", 0)
    return int(sum(steps.values()) if isinstance(steps, dict) else steps)


@dataclass
class _Session:
    algo: Any
    done: int
    scenario: ScenarioConfig


class RLlibPPOTrainer(TrainerBase):
    """Shared-policy multi-agent PPO on RLlib (see the module doc)."""

    algo: ClassVar[str] = "ppo"
    backend: ClassVar[str] = "rllib"
    params: ClassVar[type[Params]] = RLlibPPOParams
    default_timesteps: ClassVar[int] = 200_000
    tag: ClassVar[str] = "-rllib"
    envs: ClassVar[tuple[str, ...]] = ("parallel",)
    description: ClassVar[str] = "(shared-policy multi-agent PPO on the PettingZoo env; distributed extra)"

    def validate(self, cfg: TrainConfig) -> None:
        if cfg.selection != "best":
            raise ValueError(f"--selection {cfg.selection} trains with ppo or sac on the sb3 backend (the imitation "
                             "experts and the RLlib runner fly with the best set)")

    def rollout(self, cfg: TrainConfig, n_uavs: int) -> int:
        return int(cfg.get("n_steps")) * cfg.n_copies * n_uavs  # agent steps per iteration

    def budget(self, cfg: TrainConfig, n_uavs: int, n_steps: int) -> int:
        return int(cfg.timesteps or 0)  # iterations run until the agent steps reach it

    def cli_defaults(self, explicit: dict[str, Any], resume: bool) -> dict[str, Any]:
        return {"observation": "relative"}  # the size-agnostic one, where it exists

    takes_address: ClassVar[bool] = True

    def check_address(self, address: str | None) -> None:
        if address is not None:
            from baselines.backends import check_backend

            check_backend("ray", address)

    @contextlib.contextmanager
    def context(self, cfg: TrainConfig, address: str | None) -> Iterator[None]:
        from baselines.backends import ray_session

        with ray_session(address, cfg.get("num_env_runners") + 1):  # Ray first: nothing written yet
            yield

    def check(self, cfg: TrainConfig, scenario: ScenarioConfig, resume: bool) -> Any:
        _check_rllib(cfg, scenario)
        if resume:
            latest(cfg.run_dir / "checkpoints")
        return None

    def build(self, cfg: TrainConfig, plan: Plan) -> _Session:
        _threads()
        with _quiet_rllib():
            algo = algorithm_config(cfg, plan.scenario, cfg.get("num_env_runners")).build_algo()
        return _Session(algo, 0, plan.scenario)

    def resume(self, cfg: TrainConfig, plan: Plan) -> _Session:
        from ray.rllib.algorithms.algorithm import Algorithm

        _threads()
        run = cfg.run_dir.resolve()
        with _quiet_rllib():
            stem = latest(run / "checkpoints")
            algo = Algorithm.from_checkpoint(str(stem))
        done = int(json.loads((stem / "tdoa_progress.json").read_text())["timesteps"])
        truncate_log(run / "progress.csv", done)
        return _Session(algo, done, plan.scenario)

    def learn(self, cfg: TrainConfig, session: _Session, resume: bool) -> int:
        from torch.utils.tensorboard import SummaryWriter

        run = cfg.run_dir.resolve()  # RLlib takes a relative path for a URI without a scheme
        algo, done, scen = session.algo, session.done, session.scenario
        budget = self.budget(cfg, scen.n_uavs, scen.n_steps)
        writer = SummaryWriter(str(run / "tb"))
        last_ckpt = done
        try:
            while done < budget:
                result = algo.train()
                done = _agent_steps(result)  # lifetime counters: restored with the algorithm
                ret = result.get("env_runners", {}).get("episode_return_mean")
                ret = None if ret is None else float(ret) / scen.n_uavs  # per agent, as SB3's parallel runs log it
                if ret is not None:
                    with open(run / "progress.csv", "a") as fh:
                        fh.write(f"{done},{ret:.6f}\n")
                for key, value in (("episode_return_mean_per_agent", ret),
                                   ("iteration_s", result.get("time_this_iter_s"))):
                    if value is not None:
                        writer.add_scalar(f"rllib/{key}", float(value), done)
                if done - last_ckpt >= cfg.checkpoint_every or done >= budget:
                    _checkpoint(algo, run / "checkpoints", done)
                    last_ckpt = done
        finally:
            writer.close()
        return done

    def save(self, cfg: TrainConfig, session: _Session, timesteps: int) -> Path:
        """The module into a fresh folder, then model.tdoa.json (atomically) names it: the old
        model or the new, never a mix. Returns the run folder (what ``evaluate --model`` takes)."""
        run = cfg.run_dir.resolve()
        algo, scen = session.algo, session.scenario
        name = f"model-step_{timesteps}"
        tmp = run / f".{name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        algo.get_module(MODULE).save_to_path(str(tmp))
        replace_folder(tmp, run / name)
        obs_shape = observation_space_of(scen, cfg.observation, per_agent=True).shape
        write_meta(run / "model.tdoa.json", model_meta(cfg, scen, obs_shape, (3,), timesteps, backend="rllib",
                                                       module=name))
        for old in run.glob("model-step_*"):
            if old.name != name:
                shutil.rmtree(old, ignore_errors=True)
        algo.stop()
        return run


def _threads() -> None:
    import torch

    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


@contextlib.contextmanager
def _quiet_rllib() -> Iterator[None]:
    """RLlib's start-up warnings (the new API stack's notice, gputil) off stderr for a block."""
    loggers = [logging.getLogger(n) for n in ("ray", "ray.rllib", "ray.tune")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def latest(directory: Path) -> Path:
    """The checkpoint ``latest.txt`` names, checked to be a complete RLlib checkpoint."""
    marker = directory / "latest.txt"
    if not marker.is_file():
        raise ValueError(f"no checkpoint to resume in {directory} (the run stopped before its first one: start it "
                         "again with --overwrite)")
    stem = directory / marker.read_text().strip()
    if not (stem / "rllib_checkpoint.json").is_file() or not (stem / "tdoa_progress.json").is_file():
        raise ValueError(f"broken checkpoint {stem} in {directory}")
    return stem


def _checkpoint(algo: Any, directory: Path, timesteps: int) -> Path:
    """``step_N/``: the algorithm's checkpoint written to a temporary folder and renamed into
    place, then ``latest.txt`` (last: it names only complete checkpoints)."""
    directory.mkdir(parents=True, exist_ok=True)
    directory = directory.resolve()
    final = directory / f"step_{timesteps}"
    tmp = directory / f".step_{timesteps}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    algo.save_to_path(str(tmp))
    atomic_write(tmp / "tdoa_progress.json", json.dumps({"timesteps": timesteps}).encode())
    replace_folder(tmp, final)
    atomic_write(directory / "latest.txt", final.name.encode())
    return final


def _zeros(shape: Any) -> Any:
    import torch

    return torch.zeros((1, *[int(v) for v in shape]), dtype=torch.float32)


class RLlibModel:
    """A trained RLlib module with the slice of SB3's model API the harness policy uses:
    ``predict(obs, deterministic=True)`` (the Gaussian's mean, clipped to [-1, 1]) and the
    spaces' shapes."""

    def __init__(self, module_dir: Path, meta: dict[str, Any]) -> None:
        from types import SimpleNamespace

        try:
            from ray.rllib.core.rl_module.rl_module import RLModule
        except ImportError:
            raise ValueError("this model was trained with RLlib, which is not installed: pip install -e "
                             "'.[rl,distributed]' (or use .venv-ray)") from None
        try:
            self.module = RLModule.from_checkpoint(str(Path(module_dir).resolve()))
            probe = self.module.forward_inference({"obs": _zeros(meta.get("observation_shape", ()))})
        except Exception as exc:  # RLlib raises many kinds on a broken checkpoint
            raise ValueError(f"cannot load the RLlib module {module_dir}: {exc}") from exc
        if "action_dist_inputs" not in probe:
            raise ValueError(f"cannot load the RLlib module {module_dir}: it is not a PPO policy module (no "
                             "action_dist_inputs)")
        self.observation_space = SimpleNamespace(shape=tuple(meta.get("observation_shape", ())))
        self.action_space = SimpleNamespace(shape=tuple(meta.get("action_shape", ())))

    def predict(self, obs: Any, deterministic: bool = True) -> tuple[Any, None]:
        import numpy as np
        import torch

        with torch.no_grad():
            out = self.module.forward_inference({"obs": torch.as_tensor(np.asarray(obs), dtype=torch.float32)})
        inputs = out["action_dist_inputs"].numpy()
        width = inputs.shape[-1] // 2  # DiagGaussian: means, then log stds
        return np.clip(inputs[..., :width], -1.0, 1.0), None

