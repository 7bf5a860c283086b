"""A trained stable-baselines3 model as a policy of the evaluation harness."""

from __future__ import annotations

import functools
import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines import Shielded
from baselines.harness import Method, MethodLike
from tdoa_env import ScenarioConfig, ScenarioDistribution, SubsetTable, SwarmView, scenario_from_dict
from tdoa_env.envs.interface import (
    OBSERVATION_SPECS,
    OBSERVATIONS,
    SELECTION_MODES,
    action_width,
    observation_layout,
    observation_space_of,
    observe,
    observe_with_state,
)

MODEL_SELECTIONS = SELECTION_MODES
"""The env selections a model flies with, every one the env accepts (its training's;
``"action"``: it bids for the set too; ``"fixed"``: the set chosen at reset)."""
LEGACY_CLASSES = {"ppo": "PPO", "sac": "SAC", "bc": "PPO", "dagger": "PPO"}
"""The SB3 class of metadata written before ``sb3_class`` was (frozen: every trainer now writes
its class into ``model.tdoa.json``)."""
SB3_CLASSES = ("PPO", "SAC", "A2C", "TD3", "DDPG", "DQN")


def model_class(meta: Any) -> Any:
    """The SB3 class that loads a model of metadata ``meta`` (its ``sb3_class``, else the class
    of its ``algo`` among :data:`LEGACY_CLASSES`); ``ValueError`` for anything else."""
    import stable_baselines3

    meta = meta if isinstance(meta, dict) else {}
    name = meta.get("sb3_class")
    if name is None:
        algo = meta.get("algo")
        if not isinstance(algo, str) or algo not in LEGACY_CLASSES:
            raise ValueError(f"unknown algorithm {algo!r} (expected one of {', '.join(LEGACY_CLASSES)}, or metadata "
                             "naming its sb3_class)")
        name = LEGACY_CLASSES[algo]
    if name not in SB3_CLASSES:
        raise ValueError(f"unknown sb3_class {name!r} (expected one of {', '.join(SB3_CLASSES)})")
    return getattr(stable_baselines3, name)


def metadata_path(model_path: Path) -> Path:
    return model_path.with_name(model_path.stem + ".tdoa.json")


class ModelPolicy:
    """A trained model as a :class:`~baselines.policy.Policy` like any other: ``act(view)`` builds
    the observation the model was trained on from what the swarm knows
    (:func:`tdoa_env.envs.interface.observe`) and acts with ``model.predict(obs,
    deterministic=True)``. Central models see the central layout; parameter-sharing models are
    queried for every UAV at once with its own agent-layout observation. The env's set is chosen
    as in training (``selection`` of the model's metadata: ``"best"``, ``"screened"`` or
    ``"action"``, the model's own bids).

    A parameter-sharing model on the relative or local observation (``--env parallel
    --observation relative|local``) flies a swarm of any size with the same ``n_select``; every
    other layout fixes M, and :meth:`check` refuses another scenario's with the reason."""

    selection = "best"

    @classmethod
    def from_model(cls, model: Any, meta: dict[str, Any]) -> ModelPolicy:
        """A policy over an SB3 model in memory (a training run's evaluations)."""
        self = cls.__new__(cls)
        self.meta, self.model = dict(meta), model
        self._take_layout("the model's metadata")
        self.scenario = scenario_from_dict(self.meta["scenario"]) if "scenario" in self.meta else None
        self.name = str(self.meta.get("name", "model"))
        return self

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        rllib = path.is_dir()  # an RLlib run folder: model.tdoa.json and the module it names
        if not path.is_file() and not rllib:
            raise ValueError(f"model file not found: {path}")
        meta_file = path / "model.tdoa.json" if rllib else metadata_path(path)
        if not meta_file.is_file():
            raise ValueError(f"{path} has no {meta_file.name} beside it: not a tdoa-swarm model")
        try:
            self.meta = json.loads(meta_file.read_text())
        except (ValueError, UnicodeDecodeError, RecursionError) as exc:
            raise ValueError(f"unreadable model metadata {meta_file}: {exc}") from exc
        if not isinstance(self.meta, dict):
            raise ValueError(f"unreadable model metadata {meta_file}: expected a JSON object, got "
                             f"{type(self.meta).__name__}")
        try:
            cls = model_class(self.meta)
        except ValueError as exc:
            raise ValueError(f"{exc} in {meta_file}") from None
        self._take_layout(str(meta_file))
        self.scenario = self._scenario(meta_file)
        if rllib or self.meta.get("backend") == "rllib":
            from .trainers.rllib import RLlibModel

            module = self.meta.get("module")
            if not rllib or not isinstance(module, str) or "/" in module or not (path / module).is_dir():
                raise ValueError(f"{path} is not a complete RLlib run folder (its model.tdoa.json must name the "
                                 "module folder beside it)")
            self.model = RLlibModel(path / module, self.meta)
        else:
            try:
                self.model = cls.load(path, device="cpu")
            except Exception as exc:  # SB3 raises many kinds on a broken zip
                raise ValueError(f"cannot load model {path}: {exc}") from exc
        name = self.meta.get("name")
        self.name = name if isinstance(name, str) and name else path.stem

    def _take_layout(self, where: str) -> None:
        """``kind``, ``observation``, ``selection`` and ``central_critic`` from the metadata
        (older metadata has neither of the last two: "best", False), each checked
        (``ValueError`` naming ``where``)."""
        self.kind = self.meta.get("env")
        if self.kind not in ("central", "parallel"):
            raise ValueError(f"unknown env {self.kind!r} in {where} (expected 'central' or 'parallel')")
        self.observation = self.meta.get("observation", "slots")
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"unknown observation {self.observation!r} in {where} (expected one of "
                             f"{', '.join(OBSERVATIONS)})")
        self.selection = self.meta.get("selection", "best")
        if self.selection not in MODEL_SELECTIONS:
            raise ValueError(f"unknown selection {self.selection!r} in {where} (expected one of "
                             f"{', '.join(MODEL_SELECTIONS)})")
        self.central_critic = self.meta.get("central_critic", False) is True

    def _scenario(self, meta_file: Path) -> ScenarioConfig | ScenarioDistribution | None:
        """The scenario (or distribution) the model was trained on (None for metadata without one)."""
        data = self.meta.get("scenario")
        if data is None:
            return None
        try:
            return scenario_from_dict(data)
        except (ValueError, TypeError, OverflowError) as exc:
            raise ValueError(f"unreadable scenario in model metadata {meta_file}: {exc}") from exc

    def check(self, cfg: ScenarioConfig | ScenarioDistribution) -> None:
        """Raise ``ValueError`` when the scenario's observation differs from the model's. A
        distribution is checked at its largest swarm (:attr:`~ScenarioDistribution.space_config`)
        and, where it varies the swarm size, refused unless the model flies any size; each
        episode's drawn scenario is checked again at its reset."""
        if isinstance(cfg, ScenarioDistribution):
            any_size = self.kind == "parallel" and OBSERVATION_SPECS[self.observation].size_agnostic
            if cfg.varies("n_uavs") and not any_size:
                raise ValueError("incompatible model: this scenario distribution varies n_uavs, and the model's "
                                 "layout fixes the swarm size (a model for any size is trained with --env parallel "
                                 "--observation relative or local)")
            cfg = cfg.space_config
        want = tuple(observation_space_of(cfg, self.observation, self.kind == "parallel",
                                          with_state=self.central_critic).shape)
        have = tuple(self.model.observation_space.shape)
        if have != want:
            trained = self.scenario.n_uavs if self.scenario is not None else "?"  # a distribution's largest
            any_size = ("" if self.kind == "parallel" and OBSERVATION_SPECS[self.observation].size_agnostic
                        and not self.central_critic else
                        "; its critic's input holds the state of every UAV: it fixes the swarm size" if
                        self.central_critic else
                        "; its layout fixes the swarm size: a model for any size is trained with --env parallel "
                        "--observation relative (or local)")
            raise ValueError(f"incompatible model: its observation space has shape {have}, this scenario gives {want} "
                             f"(n_uavs = {cfg.n_uavs}, n_select = {cfg.n_select}; trained with n_uavs = {trained})"
                             + any_size)
        spec = OBSERVATION_SPECS[self.observation]
        if spec.size_agnostic and self.scenario is not None:  # a fixed-slot model's scenario is its shape's
            # trained on a distribution: the fields it drew are no change; the rest are its base's
            dist = self.scenario if isinstance(self.scenario, ScenarioDistribution) else None
            trained_cfg = self.scenario.base if isinstance(self.scenario, ScenarioDistribution) else self.scenario
            moved = [f"{k} {_shown(getattr(trained_cfg, k))} -> {_shown(getattr(cfg, k))}" for k in spec.scales
                     if getattr(trained_cfg, k) != getattr(cfg, k) and not (dist is not None and dist.varies(k))]
            if moved:
                warnings.warn(f"{self.name}: this scenario scales the relative features otherwise than the one it "
                              f"was trained on ({', '.join(moved)})", UserWarning, stacklevel=2)
        act = tuple(self.model.action_space.shape)
        width = action_width(self.selection)
        expect = (cfg.n_uavs, width) if self.kind == "central" else (width,)
        if act != expect:
            raise ValueError(f"incompatible model: its action space has shape {act}, expected {expect}")

    def reset(self, cfg: ScenarioConfig, table: SubsetTable, rng: np.random.Generator) -> None:
        self.check(cfg)
        self.cfg = cfg

    def act(self, view: SwarmView) -> np.ndarray:
        """(B, M, 3) actions for B episodes ((B, M, 4) with ``selection="action"``: the bids last)."""
        b, m = view.batch_size, self.cfg.n_uavs
        # the compiled features: numpy's bytes (tests/test_compiled_front.py), ~15x cheaper per step at B = 1
        if self.central_critic:  # the critic's state part is read by the critic only, not by the actor
            obs = observe_with_state(self.cfg, view, self.observation, compiled=True)
        else:
            obs = observe(self.cfg, view, observation_layout(self.observation, self.kind == "parallel"), compiled=True)
        # central: (B, D) or (B, M, R); parallel: (B M, D or R), one row per UAV
        obs = obs.reshape(b * m, -1) if self.kind == "parallel" else obs
        action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float64).reshape(b, m, action_width(self.selection))


MODEL_PREFIX = "model"
"""``model:PATH`` names a trained model among the methods of ``compare``, ``evaluate --with``,
the benchmark and ``--expert``."""


def model_method(path: str | Path, name: str | None = None, shield: bool = False) -> Method:
    """A trained model (a ``model.zip`` of ``tdoa-swarm train``, or an RLlib run folder) as a
    harness :class:`~baselines.harness.Method`: its row label (default ``model:PATH``) and a
    factory that loads it in the worker that flies it; ``ValueError`` if the path is missing.
    With ``shield`` the model flies through :class:`baselines.Shielded` (relays keep the
    network, the filter keeps separation and the no-fly zones; its set choice untouched), as
    the references' ``-safe`` methods do, and the label gains ``-safe``."""
    path = Path(path)
    if not (path.is_file() or path.is_dir()):
        raise ValueError(f"model file not found: {path}")
    label = name or f"{MODEL_PREFIX}:{path}"
    if shield:
        return Method(f"{label}-safe", functools.partial(_shielded_model, str(path)))
    return Method(label, functools.partial(ModelPolicy, str(path)))


def _shielded_model(path: str) -> Shielded:
    """The model at ``path`` through the safety shield (module level: a worker unpickles it)."""
    return Shielded(ModelPolicy(path))


def as_method(name: str) -> MethodLike:
    """``model:PATH`` as :func:`model_method`'s Method (labelled ``model:PATH``); any other name
    unchanged (the harness resolves it)."""
    prefix, sep, argument = name.partition(":") if isinstance(name, str) else ("", "", "")
    return model_method(argument, name) if sep and prefix == MODEL_PREFIX else name


def as_methods(names: Sequence[str]) -> list[MethodLike]:
    """:func:`as_method` of every name."""
    return [as_method(n) for n in names]


def _shown(value: object) -> str:
    """A scenario field's value in a warning: ``:g`` for a number, ``repr`` for the rest (a
    clock kind, receiver classes)."""
    return f"{value:g}" if isinstance(value, (int, float)) and not isinstance(value, bool) else repr(value)
