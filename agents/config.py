"""The training configuration: the fields every trainer shares, and the trainer's own parameters.

:class:`TrainConfig` is what a run depends on and what its ``config.json`` keeps (flat: the
shared fields, then the trainer's). The trainer is ``(backend, algo)`` in
:data:`agents.trainers.TRAINERS`; its parameters are its own frozen dataclass
(``PPOParams``, ``SACParams``, ``BCParams``, ``DAggerParams``, ``RLlibPPOParams``), so a field
another trainer takes is refused by name, never ignored. The ``train`` command line is generated
from these dataclasses (:func:`add_train_flags`): one flag per field, its help, type, choices and
default read from the field.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from baselines.checks import load_scenario
from tdoa_env import ScenarioConfig, ScenarioDistribution, closest
from tdoa_env.envs.interface import OBSERVATIONS, REWARDS, SELECTION_MODES, check_reward

from .trainers import BACKEND_LABELS, TRAINERS, Params, Trainer, check_field, field_type, option

__all__ = ["TrainConfig", "ENVS", "VALIDATION_SEED", "resumable_fields", "trainer_for", "algos", "backends",
           "add_train_flags", "config_from_args", "param_owners", "SHARED_FIELDS"]

ENVS = ("central", "parallel")
VALIDATION_SEED = 20_000
"""Episodes of the in-training evaluations (``eval.csv``) start here: apart from the training
episodes (seed, seed + 1, ...) and from the evaluation seeds 10000-10049 of the docs' tables."""


def algos() -> tuple[str, ...]:
    """Every ``--algo`` of the registry, in registration order."""
    return tuple(dict.fromkeys(a for _, a in TRAINERS))


def backends() -> tuple[str, ...]:
    """Every ``--backend`` of the registry."""
    return tuple(dict.fromkeys(b for b, _ in TRAINERS))


def trainer_for(backend: Any, algo: Any) -> Trainer:
    """The trainer of ``algo`` on ``backend`` (``ValueError`` naming what exists)."""
    if backend not in backends():
        raise ValueError(f"backend must be one of {backends()}, got {backend!r}")
    if algo not in algos():
        near = closest(str(algo), algos()) if isinstance(algo, str) else None
        raise ValueError(f"algo must be one of {algos()}, got {algo!r}" + (f"; did you mean {near!r}?" if near else ""))
    if (backend, algo) not in TRAINERS:
        own = [a for b, a in TRAINERS if b == backend]
        raise ValueError(f"--backend {backend} trains --algo {' or '.join(own)} only, not {algo!r}")
    return TRAINERS[(backend, algo)]


def param_owners(name: str) -> list[Trainer]:
    """The trainers whose parameters have a field ``name``."""
    return [t for t in TRAINERS.values() if name in t.params.names()]


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _foreign(name: str, backend: str, algo: str) -> ValueError:
    """The refusal of a parameter that this trainer does not take: it names who takes it."""
    owners = param_owners(name)
    if not owners:
        known = sorted(SHARED_FIELDS.union(*(t.params.names() for t in TRAINERS.values())))
        near = closest(name, known)
        return ValueError(f"unknown training parameter {name!r}" + (f"; did you mean {near!r}?" if near else ""))
    here = [t for t in owners if t.backend == backend]
    if not here:  # a field of another backend's trainers only
        where = " or ".join(dict.fromkeys(BACKEND_LABELS.get(t.backend, t.backend) for t in owners))
        flags = " or ".join(dict.fromkeys(f"--backend {t.backend}" for t in owners))
        return ValueError(f"{_flag(name)} is for the {where} backend ({flags}), not --backend {backend}")
    names = list(dict.fromkeys(t.algo for t in here))
    listed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return ValueError(f"{_flag(name)} applies to {listed} only, not --algo {algo}")


@dataclass(frozen=True, init=False)
class TrainConfig:
    """Everything a training run depends on (saved flat as ``config.json``).

    ``TrainConfig(algo=..., backend=..., **fields)`` takes the shared fields below and the
    trainer's own parameters by name (``n_steps=50``), or a ready ``params`` object; a
    parameter of another trainer raises ``ValueError`` naming the trainers that take it. The
    trainer's fields are read as ``cfg.params.NAME`` (or ``cfg.get("NAME")``).

    Budget units (``timesteps``): SB3 timesteps, one per sub-env step: for ``env="central"`` env
    steps summed over the copies, for ``"parallel"`` agent steps (env steps x M x copies). SB3
    trains whole rollouts (PPO: ``n_steps`` x sub-envs; SAC: one step of every sub-env), so the
    budget is rounded up to whole rollouts (:meth:`budget`). For bc/dagger: expert-labelled env
    steps, rounded up to whole waves of ``n_copies`` episodes per round. RLlib: agent steps.
    """

    algo: str = option("ppo", "the algorithm")
    backend: str = option("sb3", "the library that trains it")
    env: str = option("central", "central: one controller for the swarm (action (M, 3)); parallel: every UAV an "
                                 "agent, one shared network (action (3,))", choices=ENVS)
    timesteps: int | None = option(
        None, "training budget in SB3 timesteps: one per sub-env step, i.e. env steps summed over the simulated copies "
              "for --env central, agent steps (env steps x UAVs x copies) for --env parallel and RLlib; rounded up to "
              "whole rollouts (PPO: n_steps x sub-envs; SAC: sub-envs), as announced at the start; bc/dagger: "
              "expert-labelled env steps summed over copies, rounded up to whole waves of episodes (default: 200000; "
              "bc/dagger 12800)",
                                   low=1, resumable=True)
    seed: int = option(0, "seed (>= 0) of the model and of the training episodes", low=0)
    out: str = option("runs", "parent folder of the run folder (named by run_name)", resumable=True)
    scenario: str = option("paper", "a preset or a TOML file (on --resume the run's own)")
    n_copies: int = option(8, "simulated episode copies (central: sub-envs; parallel: each holds M agents)", low=1)
    checkpoint_every: int = option(20_000, "timesteps between checkpoints", low=1, resumable=True)
    learning_rate: float = option(3e-4, "learning rate", low=0.0, low_open=True)
    gamma: float = option(0.95, "discount factor", low=0.0, high=1.0, low_open=True)
    batch_size: int = option(200, "minibatch size", low=1)
    net_arch: tuple[int, ...] = option((256, 256), "hidden layer widths of the networks")
    progress_bar: bool = option(True, "SB3's progress bar (tqdm + rich)", flag=False, resumable=True)
    observation: str = option("slots", "the observation layout (size-agnostic ones with --env parallel fly any "
                                       "swarm size; default: slots, relative with --backend rllib)",
                              choices=OBSERVATIONS)
    selection: str = option("best", "the env's set choice: best, screened (large swarms), action (every UAV also "
                                    "bids for the set: the partially observed task's) or fixed (the set chosen at "
                                    "reset); other than best: ppo/sac on the sb3 backend (action: bc/dagger too, "
                                    "imitating the expert's best set as bids)", choices=SELECTION_MODES)
    reward: str = option("penalised", "penalised: the accuracy term minus the constraint costs (for algorithms "
                                      "that cannot use costs); accuracy: the accuracy term alone, the v1 ids' reward",
                         choices=REWARDS)
    params: Params = dataclasses.field(default=None, metadata={"flag": False})  # type: ignore[assignment]

    def __init__(self, algo: str = "ppo", backend: str = "sb3", params: Params | None = None, **values: Any) -> None:
        trainer = trainer_for(backend, algo)
        own = trainer.params.names()
        for name in values:
            if name not in SHARED_FIELDS and name not in own:
                raise _foreign(name, backend, algo)
        set_ = object.__setattr__
        set_(self, "algo", algo)
        set_(self, "backend", backend)
        for f in dataclasses.fields(self):
            if f.name in SHARED_FIELDS and f.name not in ("algo", "backend"):
                set_(self, f.name, values.get(f.name, f.default))
        mine = {k: v for k, v in values.items() if k in own}
        if params is None:
            params = trainer.params(**mine)
        else:
            if type(params) is not trainer.params:
                raise ValueError(f"params must be {trainer.params.__name__} for --algo {algo} --backend {backend}, "
                                 f"got {type(params).__name__}")
            params = dataclasses.replace(params, **mine) if mine else params
        set_(self, "params", params)
        if self.timesteps is None:
            set_(self, "timesteps", trainer.default_timesteps)
        if isinstance(self.net_arch, list):  # lists from config.json
            set_(self, "net_arch", tuple(self.net_arch))
        self._check(trainer)

    def _check(self, trainer: Trainer) -> None:
        shared = [f for f in dataclasses.fields(self) if f.name in SHARED_FIELDS and f.name not in ("algo", "backend")]
        for f in shared:
            check_field(f, getattr(self, f.name))
        if self.env not in trainer.envs:
            raise ValueError(f"--backend {self.backend} --algo {self.algo} trains --env {' or '.join(trainer.envs)}, "
                             f"not {self.env!r}")
        if not isinstance(self.net_arch, tuple) or not self.net_arch or not all(
                isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in self.net_arch):
            raise ValueError(f"net_arch must be a sequence of layer widths (ints >= 1), got {self.net_arch!r}")
        check_reward(self.reward)
        trainer.validate(self)

    @property
    def trainer(self) -> Trainer:
        return TRAINERS[(self.backend, self.algo)]

    def get(self, name: str, default: Any = None) -> Any:
        """A field by name, shared or the trainer's (``default`` where this trainer has none)."""
        if name in SHARED_FIELDS:
            return getattr(self, name)
        return getattr(self.params, name, default)

    def to_dict(self) -> dict[str, Any]:
        """The flat record of ``config.json``: the shared fields, then the trainer's."""
        shared = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name in SHARED_FIELDS}
        return shared | dataclasses.asdict(self.params)

    @classmethod
    def from_dict(cls, data: dict[str, Any], **override: Any) -> TrainConfig:
        """A config from a flat record (``config.json``), ``override`` over it; keys that the
        record's trainer does not take are dropped (older runs kept every trainer's fields)."""
        merged = {**data, **override}
        algo, backend = merged.pop("algo", "ppo"), merged.pop("backend", "sb3")
        own = trainer_for(backend, algo).params.names()
        return cls(algo=algo, backend=backend, **{k: v for k, v in merged.items() if k in SHARED_FIELDS | own})

    @property
    def run_name(self) -> str:
        """``ALGO[-rllib][-init][-cc][-EXPERT]-ENV[-OBSERVATION][-SELECTION][-accuracy]-seedS``: the
        backend's tag, the parameters' tags (``-init`` for a run started from a model, ``-cc``
        with a centralised critic, an imitation's expert, ``model:PATH`` as ``model``), the
        observation unless ``slots``, the selection unless ``best``, the reward unless
        ``penalised``."""
        obs = "" if self.observation == "slots" else f"-{self.observation}"
        sel = "" if self.selection == "best" else f"-{self.selection}"
        sel += "" if self.reward == "penalised" else f"-{self.reward}"
        tags = self.trainer.tag or self.params.tags()
        return f"{self.algo}{tags}-{self.env}{obs}{sel}-seed{self.seed}"

    @property
    def run_dir(self) -> Path:
        return Path(self.out) / self.run_name

    def scenario_config(self) -> ScenarioConfig | ScenarioDistribution:
        """The run's scenario: a config, or a distribution each episode draws from."""
        return load_scenario(self.scenario)

    def n_envs(self, n_uavs: int) -> int:
        """SB3 sub-envs: one per copy (central) or per agent of every copy (parallel)."""
        return self.n_copies * (n_uavs if self.env == "parallel" else 1)

    def rollout(self, n_uavs: int) -> int:
        """Timesteps the trainer collects between two updates (PPO: a rollout; SAC: one vec step)."""
        return self.trainer.rollout(self, n_uavs)

    def budget(self, n_uavs: int, n_steps: int = 100) -> int:
        """``timesteps`` rounded up to the trainer's whole rollouts: the num_timesteps a run ends at."""
        return self.trainer.budget(self, n_uavs, n_steps)


SHARED_FIELDS = frozenset(f.name for f in dataclasses.fields(TrainConfig) if f.name != "params")


def resumable_fields() -> tuple[str, ...]:
    """Fields a resumed run may change (``resumable=True``: the budget, the output place, the
    checkpoint and evaluation cadence); every other one must match the run's config.json."""
    shared = [f.name for f in dataclasses.fields(TrainConfig) if f.metadata.get("resumable")]
    own = [f.name for t in TRAINERS.values() for f in dataclasses.fields(t.params) if f.metadata.get("resumable")]
    return tuple(dict.fromkeys(shared + own))


# ---------------------------------------------------------------------------- the command line
_CLI_ONLY_SHARED = ("algo", "backend")


def _fields_for_cli() -> dict[str, tuple[dataclasses.Field[Any], list[Trainer]]]:
    """Every flag's field (the shared ones, then every trainer's, each once) and its trainers."""
    out: dict[str, tuple[dataclasses.Field[Any], list[Trainer]]] = {}
    for f in dataclasses.fields(TrainConfig):
        if f.metadata.get("flag", True) and f.name != "params":
            out[f.name] = (f, [])
    for trainer in TRAINERS.values():
        for f in dataclasses.fields(trainer.params):
            if f.metadata.get("flag", True):
                out.setdefault(f.name, (f, []))[1].append(trainer)
    return out


def add_train_flags(p: argparse.ArgumentParser) -> None:
    """The ``train`` flags, one per field of :class:`TrainConfig` and of every trainer's
    parameters. Every flag defaults to None, so that what was given is known (a resumed run
    keeps its own values for the rest, :func:`agents.runs.resume_config`); the help states the
    field's default and, for a trainer's field, which trainers take it (and what it means for
    each, where they differ)."""
    for name, (f, owners) in _fields_for_cli().items():
        kind = field_type(f) or str
        text = f.metadata["help"]
        if name == "algo":
            text += ": " + "; ".join(f"{b}:{a} {t.description}" if b != "sb3" else f"{a} {t.description}"
                                     for (b, a), t in TRAINERS.items())
        if owners:
            helps: dict[str, list[str]] = {}
            for t in owners:
                own = next(f2 for f2 in dataclasses.fields(t.params) if f2.name == name)
                helps.setdefault(own.metadata["help"], []).append(_owner(t))
            if len(helps) > 1:  # the trainers say what it means for each
                text = "; ".join(f"{', '.join(who)}: {h}" for h, who in helps.items())
            text += f" [{', '.join(dict.fromkeys(_owner(t) for t in owners))}]"
        if f.default is not None and "default" not in text:
            shown = " ".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
            text += f" (default: {shown})"
        kwargs: dict[str, Any] = {"default": None, "help": text}
        if name == "algo":
            kwargs["choices"] = list(algos())
        elif name == "backend":
            kwargs["choices"] = list(backends())
        elif "choices" in f.metadata:
            kwargs["choices"] = list(f.metadata["choices"])
        if kind is bool:
            kwargs.update(action="store_const", const=True)
        elif kind is tuple:
            kwargs.update(type=int, nargs="+", metavar="WIDTH")
        else:
            kwargs["type"] = kind
        p.add_argument(_flag(name), **kwargs)


def _owner(t: Trainer) -> str:
    return t.algo if t.backend == "sb3" else f"{t.backend}:{t.algo}"


def config_from_args(args: argparse.Namespace) -> tuple[TrainConfig, dict[str, Any]]:
    """The config of a ``train`` command line and the fields given explicitly (a resume keeps
    the run's own for the others): the trainer's command-line defaults filled in, every field
    checked. ``ValueError`` for a flag that the chosen trainer does not take."""
    algo = args.algo or "ppo"
    backend = args.backend or "sb3"
    trainer = trainer_for(backend, algo)
    given = {name: getattr(args, name) for name in _fields_for_cli() if name not in _CLI_ONLY_SHARED
             and getattr(args, name, None) is not None}
    explicit = dict(given)  # a flag this trainer does not take is refused by TrainConfig, naming who takes it
    for key, value in trainer.cli_defaults(given, bool(getattr(args, "resume", False))).items():
        explicit.setdefault(key, value)
    return TrainConfig(algo=algo, backend=backend, **explicit), explicit
