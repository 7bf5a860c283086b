"""Learning on several emitters: behaviour cloning of a several-emitter reference into one
shared per-UAV network, and the policy that flies it through the harness (docs/emitters.md).

- **The learner** is an SB3 ``ActorCriticPolicy`` (PPO's ``MlpPolicy`` with this package's
  :class:`~agents.nets.Standardize` features) over one UAV's row of the several-emitter
  envs' ``"relative"`` observation: its relative features as each emitter sees them, one block
  per emitter slot, and the slot flags (:func:`tdoa_env.envs.interface.observe_emitters`). One
  network flies every UAV (parameter sharing), so it flies any swarm size, and, trained with
  ``slots`` emitter slots, any scenario of up to ``slots`` emitters.
- **The data** are episodes of a several-emitter reference (:func:`baselines.emitters.fly_emitters`),
  every UAV's row at every step labelled with the reference's command for it: one round of BC
  (the reference flies), fitted by :func:`agents.imitation.fit` (the action's MSE, the value
  head on the discounted team returns).
- **The policy** (:class:`EmitterModelPolicy`) flies the network's deterministic action; the
  harness takes it as a :class:`baselines.harness.Method` (:func:`emitter_model_method`).

- **RL on top** (:func:`finetune_emitter_ppo`): PPO from the cloned network (its weights, the
  standardiser and the value head included) on :class:`EmitterVecEnv`, an SB3 VecEnv of
  ``n_copies`` episodes x M UAVs (one sub-env per UAV, parameter sharing, every agent the team's
  accuracy term, the ``"accuracy"`` reward of the v1 ids; the costs in ``info["cost"]``).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from baselines.emitters import ShieldedEmitters, fly_emitters
from baselines.fileio import atomic_path
from baselines.harness import Method
from tdoa_env import ScenarioConfig, SubsetTable, SwarmView
from tdoa_env.envs.interface import EmitterBatch, emitter_rewards, emitters_space, observe_emitters, relative_dim

from .imitation import Demonstrations, _returns, fit
from .vec_env import SB3VecEnvPlumbing

__all__ = ["LEARNER_OBSERVATION", "learner_policy", "collect_emitter_demonstrations", "train_emitter_bc",
           "EmitterModelPolicy", "emitter_model_method", "EmitterVecEnv", "finetune_emitter_ppo"]

LEARNER_OBSERVATION = "relative"
"""The learner's observation layout (size-agnostic rows)."""


def _slotted(cfg: ScenarioConfig, slots: int) -> ScenarioConfig:
    """``cfg`` observed with ``slots`` emitter slots (``ValueError`` if it has more emitters)."""
    if not cfg.n_emitters <= slots:
        raise ValueError(f"the learner has {slots} emitter slot(s); the scenario has {cfg.n_emitters} emitters")
    return cfg.replace(max_emitters=slots)


def learner_policy(cfg: ScenarioConfig, slots: int, net: tuple[int, ...] = (256, 256), log_std_init: float = -1.0):
    """A fresh learner for ``cfg``'s swarm with ``slots`` emitter slots: an SB3
    ``ActorCriticPolicy`` from one UAV's observation row to its 3 commands."""
    import torch
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticPolicy

    from .nets import Standardize

    torch.set_num_threads(1)
    obs_space = emitters_space(_slotted(cfg, slots), LEARNER_OBSERVATION, per_agent=True)
    act_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
    return ActorCriticPolicy(obs_space, act_space, lambda _: 3e-4, net_arch=list(net),
                             features_extractor_class=Standardize, log_std_init=log_std_init)


def collect_emitter_demonstrations(cfg: ScenarioConfig, expert: str, seeds: list[int], slots: int,
                                   gamma: float = 0.99) -> Demonstrations:
    """Every UAV's observation row (``slots`` emitter slots) and the ``expert``'s command for it
    at every step of the episodes of env seeds ``seeds`` (flown by the expert as one batch), with
    the discounted team return (the ``"accuracy"`` reward) from that step."""
    obs_cfg = _slotted(cfg, slots)
    rows: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    rewards: list[np.ndarray] = []

    def before(t: int, batch: EmitterBatch, action: np.ndarray) -> np.ndarray:
        rows.append(observe_emitters(obs_cfg, batch.views(), LEARNER_OBSERVATION))  # (B, M, F)
        labels.append(np.clip(action, -1.0, 1.0))
        return action

    def after(t: int, out: Any) -> None:
        rewards.append(emitter_rewards(cfg, out, "accuracy").team)

    fly_emitters(expert, cfg, seeds, before=before, after=after)
    obs, act = np.array(rows), np.array(labels)  # (T, B, M, F), (T, B, M, 3)
    ret = _returns(np.array(rewards), gamma)  # (T, B)
    ret = np.broadcast_to(ret[..., None], obs.shape[:3])
    return Demonstrations(obs.reshape(-1, obs.shape[-1]).astype(np.float32), act.reshape(-1, 3).astype(np.float32),
                          ret.reshape(-1).astype(np.float32))


def train_emitter_bc(cfg: ScenarioConfig, expert: str, episodes: int, path: str | Path, slots: int | None = None,
                     seed: int = 0, epochs: int = 30, batch_size: int = 2048, lr: float = 1e-3) -> dict[str, Any]:
    """Behaviour cloning of ``expert`` on ``episodes`` episodes of ``cfg`` (env seeds
    ``1_000_000 + seed * 10_000 ..``, apart from the harness's evaluation seeds), saved to
    ``path`` (the policy's ``save``; written beside it and renamed into place; an existing
    ``path`` is refused: a rerun never overwrites a model). ``slots``: the emitter slots (default
    ``cfg``'s K). Returns the run's figures (rows, action MSE)."""
    import torch

    from .nets import set_standardizer

    path = Path(path)
    if path.exists():
        raise ValueError(f"{path} exists: a trained model is never overwritten (choose another path)")
    slots = cfg.n_emitters if slots is None else int(slots)
    torch.manual_seed(seed)
    start = 1_000_000 + seed * 10_000
    data = Demonstrations(np.zeros((0,)), np.zeros((0,)), np.zeros((0,)))
    for first in range(0, episodes, 10):  # waves of 10 episodes: the expert's batch
        seeds = list(range(start + first, start + min(first + 10, episodes)))
        data = data.extend(collect_emitter_demonstrations(cfg, expert, seeds, slots))
    policy = learner_policy(cfg, slots)
    with torch.no_grad():
        set_standardizer(policy, data.obs)
    loss = fit(policy, data, epochs, batch_size, lr, seed)
    with atomic_path(path) as tmp:  # a whole model or none
        policy.save(str(tmp))
    return {"rows": len(data), "episodes": episodes, "expert": expert, "slots": slots, "action_mse": loss}


class EmitterModelPolicy:
    """A trained several-emitter learner (:func:`train_emitter_bc`'s file) as a harness policy:
    every UAV flies the network's deterministic command for its observation row."""

    selection = "best"

    def __init__(self, path: str | Path, name: str = "bc") -> None:
        import torch
        from stable_baselines3.common.policies import ActorCriticPolicy

        torch.set_num_threads(1)
        self.policy = ActorCriticPolicy.load(str(path), device="cpu")
        self.name = name

    def _slots(self, cfg: ScenarioConfig) -> int:
        """The emitter slots the network was trained with, read from its observation size."""
        return self._slots_of(self.policy, cfg)

    @staticmethod
    def _slots_of(policy: Any, cfg: ScenarioConfig) -> int:
        dim, row = int(policy.observation_space.shape[-1]), relative_dim(cfg)
        if dim == row:
            return 1
        if dim % (row + 1):
            raise ValueError(f"the model's observation ({dim}) does not fit this swarm's relative rows ({row})")
        return dim // (row + 1)

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self.obs_cfg = _slotted(cfg, self._slots(cfg))

    def check(self, cfg: ScenarioConfig) -> None:
        """``ValueError`` (before any episode) unless this network flies ``cfg``: as many emitter
        slots as its emitters at least, rows of its size."""
        _slotted(cfg.space_config, self._slots(cfg.space_config))

    def act(self, views: SwarmView | tuple[SwarmView, ...]) -> np.ndarray:
        if isinstance(views, SwarmView):  # a one-emitter scenario: the harness's one view
            views = (views,)
        obs = observe_emitters(self.obs_cfg, views, LEARNER_OBSERVATION)  # (B, M, F)
        action, _ = self.policy.predict(obs.reshape(-1, obs.shape[-1]), deterministic=True)
        return np.asarray(action, dtype=np.float64).reshape(obs.shape[:2] + (3,))


class EmitterVecEnv(SB3VecEnvPlumbing, VecEnv):
    """SB3 VecEnv over ``n_copies`` episodes of a several-emitter scenario, one sub-env per UAV
    (``n_copies * M``; sub-env ``c * M + i`` is UAV i of copy c): each observes its row of the
    ``"relative"`` observation with ``slots`` emitter slots, acts with its 3 commands, and gets
    the team's accuracy term (:func:`~tdoa_env.envs.interface.emitter_rewards`, ``"accuracy"``);
    ``info["cost"]`` its own cost. Episodes truncate at ``n_steps`` and restart (SB3's
    autoreset, ``terminal_observation``); copy c's k-th episode has env seed ``seed + c + k
    n_copies``."""

    def __init__(self, cfg: ScenarioConfig, n_copies: int = 4, slots: int | None = None, seed: int = 0) -> None:
        from gymnasium import spaces

        self.cfg = cfg
        self.slots = cfg.n_emitters if slots is None else int(slots)
        self._obs_cfg = _slotted(cfg, self.slots)
        self.n_copies, self.m = int(n_copies), cfg.n_uavs
        self._batch = EmitterBatch(cfg, self.n_copies)
        self._next_seed = seed
        self._episodes = np.zeros(self.n_copies, dtype=np.int64)
        self._return = np.zeros(self.n_copies)
        self._actions: np.ndarray | None = None
        self.render_mode = None
        super().__init__(self.n_copies * self.m, emitters_space(self._obs_cfg, LEARNER_OBSERVATION, per_agent=True),
                         spaces.Box(-1.0, 1.0, (3,), dtype=np.float32))

    def _reset_copies(self, copies: np.ndarray) -> None:
        for c in copies:
            self._batch.seed(int(c), self._next_seed + int(c) + int(self._episodes[c]) * self.n_copies)
            self._episodes[c] += 1
        self._batch.reset(np.asarray(copies))
        self._return[copies] = 0.0

    def _observe(self) -> np.ndarray:
        obs = observe_emitters(self._obs_cfg, self._batch.views(), LEARNER_OBSERVATION)  # (C, M, F)
        return obs.reshape(self.num_envs, -1)

    def step_wait(self):
        assert self._actions is not None and self._batch.state is not None
        motion = np.clip(self._actions.reshape(self.n_copies, self.m, 3), -1.0, 1.0)
        out = self._batch.step(np.arange(self.n_copies), motion)
        r = emitter_rewards(self.cfg, out, "accuracy")
        self._return += r.team
        rewards = np.repeat(r.team, self.m).astype(np.float32)
        costs = r.agent_costs.reshape(-1)
        done_copy = self._batch.state.swarm.step >= self.cfg.n_steps
        dones = np.repeat(done_copy, self.m)
        infos: list[dict[str, Any]] = [{"cost": float(costs[i])} for i in range(self.num_envs)]
        obs = self._observe()
        if done_copy.any():
            for c in np.flatnonzero(done_copy):
                for i in range(c * self.m, (c + 1) * self.m):
                    infos[i].update(terminal_observation=obs[i].copy(), **{"TimeLimit.truncated": True})
                infos[c * self.m]["episode"] = {"r": float(self._return[c]), "l": int(self.cfg.n_steps)}
            self._reset_copies(np.flatnonzero(done_copy))
            obs = self._observe()
        return obs, rewards, dones, infos


def finetune_emitter_ppo(cfg: ScenarioConfig, init: str | Path, timesteps: int, path: str | Path, seed: int = 0,
                         n_copies: int = 4, learning_rate: float = 1e-4) -> dict[str, Any]:
    """PPO from the cloned learner at ``init`` (:func:`train_emitter_bc`'s file) for ``timesteps``
    agent steps on :class:`EmitterVecEnv` (env seeds from ``2_000_000 + seed * 10_000``), saved
    to ``path`` as :func:`train_emitter_bc` saves (an existing ``path`` is refused). Returns the
    run's figures (the mean episode return of the first and the last 10 episodes)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import ActorCriticPolicy

    from .nets import Standardize

    path = Path(path)
    if path.exists():
        raise ValueError(f"{path} exists: a trained model is never overwritten (choose another path)")
    torch.set_num_threads(1)
    start = ActorCriticPolicy.load(str(init), device="cpu")
    slots = EmitterModelPolicy._slots_of(start, cfg)
    env = EmitterVecEnv(cfg, n_copies, slots, seed=2_000_000 + seed * 10_000)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=1024, n_epochs=5, learning_rate=learning_rate,
                gamma=0.99, seed=seed, device="cpu", verbose=0,
                policy_kwargs={"net_arch": start.net_arch, "features_extractor_class": Standardize,
                               "log_std_init": -1.0})
    model.policy.load_state_dict(start.state_dict())
    returns: list[float] = []

    from stable_baselines3.common.callbacks import BaseCallback

    class _Log(BaseCallback):
        def _on_step(self) -> bool:
            returns.extend(float(i["episode"]["r"]) for i in self.locals["infos"] if "episode" in i)
            return True

    model.learn(timesteps, callback=_Log())
    with atomic_path(path) as tmp:  # a whole model or none
        model.policy.save(str(tmp))
    first, last = returns[:10], returns[-10:]
    return {"timesteps": int(timesteps), "episodes": len(returns),
            "first_return": float(np.mean(first)) if first else None,
            "last_return": float(np.mean(last)) if last else None}


def _shielded_model(path: str, name: str) -> ShieldedEmitters:
    return ShieldedEmitters(EmitterModelPolicy(path), name)


def emitter_model_method(path: str | Path, name: str = "bc", shield: bool = False) -> Method:
    """The harness's :class:`~baselines.harness.Method` of a trained several-emitter learner;
    ``shield``: its commands through the safety shield (:class:`baselines.emitters.ShieldedEmitters`),
    as the ``-safe`` references fly."""
    factory = _shielded_model if shield else EmitterModelPolicy
    return Method(name, functools.partial(factory, str(path), name), cost=2.0, emitters=True)
