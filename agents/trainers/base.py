"""The trainer protocol and the parameter dataclasses' conventions.

A trainer is one algorithm on one backend (``("sb3", "ppo")``, ``("rllib", "ppo")``, ...): the
parameters it takes, as a frozen dataclass whose fields carry their command-line help, and five
steps that :func:`agents.train.train` runs in order:

1. ``check(cfg, scenario, resume)``: everything that can be refused before anything is created
   (a missing library, an unusable expert, an incompatible ``init_from``, a broken checkpoint);
   returns what :meth:`build` needs of it (the ``init_from`` source, or None).
2. ``build(cfg, plan)`` or ``resume(cfg, plan)``: the session (model, environments), from scratch
   or from the run folder's last checkpoint; nothing is written yet.
3. ``learn(session)``: train to the budget, checkpointing into the run folder.
4. ``save(session)``: the final model and its ``model.tdoa.json``, each replaced atomically;
   returns what ``evaluate --model`` takes.

The run folder itself (its lock, the move-aside of an ``--overwrite``, ``config.json``, the
progress log, the metadata) belongs to :mod:`agents.runs`, which every trainer uses the same way.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

from baselines.checks import check_int, check_real
from tdoa_env import ScenarioConfig

if TYPE_CHECKING:
    from pathlib import Path

    from ..config import TrainConfig

__all__ = ["Params", "Plan", "Trainer", "TrainerBase", "option", "check_params", "check_field", "field_type"]


def option(default: Any, help: str, **metadata: Any) -> Any:
    """A parameter field: its default and its command-line help (``--name-with-dashes``).

    ``metadata`` may add ``low`` / ``high`` (inclusive bounds checked by :func:`check_params`),
    ``low_open`` (``low`` excluded), ``choices`` (the values allowed), ``flag=False`` (no
    command-line flag: set from Python or config.json only) and ``resumable=True`` (a resumed
    run may change it)."""
    meta = {"help": help, **metadata}
    if isinstance(default, (list, dict, set)):
        raise TypeError("a mutable default: use a tuple")
    return dataclasses.field(default=default, metadata=meta)


def check_params(obj: Any) -> None:
    """The checks every parameter field of the dataclass ``obj`` declares (:func:`check_field`)."""
    for f in dataclasses.fields(obj):
        check_field(f, getattr(obj, f.name))


def check_field(f: dataclasses.Field[Any], value: Any) -> None:
    """``value`` checked against field ``f``: its type (its default's, or the annotation's where
    the default is None, which is then allowed) and its ``low`` / ``high`` / ``choices``;
    ``ValueError`` naming the field."""
    meta = f.metadata
    if value is None and f.default is None:
        return
    kind = field_type(f)
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{f.name} must be a bool, got {value!r}")
    elif kind is int:
        check_int(f.name, value, meta.get("low", -(2**63)))
        if "high" in meta and value > meta["high"]:
            raise ValueError(f"{f.name} must be <= {meta['high']}, got {value!r}")
    elif kind is float:
        check_real(f.name, value, meta.get("low", -float("inf")), meta.get("high", float("inf")),
                   low_open=meta.get("low_open", False))
    elif kind is str:
        if not isinstance(value, str) or not value:
            raise ValueError(f"{f.name} must be a non-empty string, got {value!r}")
    if "choices" in meta and value not in meta["choices"]:
        raise ValueError(f"{f.name} must be one of {tuple(meta['choices'])}, got {value!r}")


def field_type(f: dataclasses.Field[Any]) -> type | None:
    """A parameter field's type: its default's where that is not None, else the scalar type its
    annotation names (``int | None``, ``Optional[int]``, as a string or a type -> int); None for
    any other annotation. One type per field: its checks, its flag and its twins' agreement."""
    import typing

    if f.default is not None and f.default is not dataclasses.MISSING:
        return type(f.default)
    kinds = (bool, int, float, str)
    if isinstance(f.type, type):
        return f.type if f.type in kinds else None
    args = [a for a in typing.get_args(f.type) if a is not type(None)]
    if len(args) == 1 and args[0] in kinds:
        return args[0]  # type: ignore[no-any-return]
    text = str(f.type).replace("typing.", "").replace("Optional[", "").replace(" ", "")
    for kind in kinds:
        if text in (kind.__name__, f"{kind.__name__}|None", f"None|{kind.__name__}", f"{kind.__name__}]"):
            return kind
    return None


@dataclass(frozen=True)
class Params:
    """The parameters of one trainer (subclass it; every field an :func:`option`). Checked on
    creation; ``tags()`` is the trainer's part of the run folder's name."""

    def __post_init__(self) -> None:
        check_params(self)

    @classmethod
    def names(cls) -> frozenset[str]:
        """The names of its fields."""
        return frozenset(f.name for f in dataclasses.fields(cls))

    def tags(self) -> str:
        """What the run name says of these parameters (``-init``, ``-cc``, ``-EXPERT``)."""
        return ""


@dataclass
class Plan:
    """What :func:`agents.train.prepare` found: the scenario, whether an existing run folder is
    replaced (``--overwrite``), and what the trainer's ``check`` returned (the ``init_from``
    source model, or None)."""

    scenario: ScenarioConfig
    replace_existing: bool
    source: Any = None


@runtime_checkable
class Trainer(Protocol):
    """One algorithm on one backend (see the module doc for the order of the steps).

    Attributes:
        algo: the ``--algo`` name. backend: the ``--backend`` name. params: its parameter
        dataclass. default_timesteps: the budget when ``--timesteps`` is not given. resumable:
        whether ``--resume`` continues its runs. tag: the run name's backend part (``-rllib``).
        envs: the ``--env`` kinds it trains. description: one line for ``--help``.
        takes_address: whether it runs on a cluster named by ``--address``.
    """

    algo: ClassVar[str]
    backend: ClassVar[str]
    params: ClassVar[type[Params]]
    default_timesteps: ClassVar[int]
    resumable: ClassVar[bool]
    tag: ClassVar[str]
    envs: ClassVar[tuple[str, ...]]
    description: ClassVar[str]

    def validate(self, cfg: TrainConfig) -> None:
        """The config's cross-field checks (``ValueError``), run when the config is made."""

    def rollout(self, cfg: TrainConfig, n_uavs: int) -> int:
        """Timesteps collected between two updates (PPO: a rollout; SAC: one vec step)."""

    def budget(self, cfg: TrainConfig, n_uavs: int, n_steps: int) -> int:
        """The timesteps a run of ``cfg`` ends at (its ``timesteps`` rounded up to whole rollouts)."""

    def cli_defaults(self, explicit: dict[str, Any], resume: bool) -> dict[str, Any]:
        """Values the command line fills in where not given (``explicit``: what was given)."""

    takes_address: ClassVar[bool]

    def check_address(self, address: str | None) -> None:
        """``ValueError`` for a cluster address that cannot serve (only where ``takes_address``)."""

    def context(self, cfg: TrainConfig, address: str | None) -> contextlib.AbstractContextManager[Any]:
        """What the whole run needs around it (RLlib: a Ray session); entered after the checks,
        before the lock."""

    def check(self, cfg: TrainConfig, scenario: ScenarioConfig, resume: bool) -> Any:
        """Every refusal before anything is created; returns the ``Plan.source``."""

    def build(self, cfg: TrainConfig, plan: Plan) -> Any:
        """A fresh session (model and environments); writes nothing."""

    def resume(self, cfg: TrainConfig, plan: Plan) -> Any:
        """The session of the run folder's last checkpoint."""

    def learn(self, cfg: TrainConfig, session: Any, resume: bool) -> int:
        """Train to the budget; returns the timesteps done."""

    def save(self, cfg: TrainConfig, session: Any, timesteps: int) -> Path:
        """Write the final model and its metadata; returns what ``evaluate --model`` takes."""


class TrainerBase:
    """Defaults of the optional steps, for trainers to inherit."""

    resumable: ClassVar[bool] = True
    tag: ClassVar[str] = ""
    envs: ClassVar[tuple[str, ...]] = ("central", "parallel")

    def validate(self, cfg: TrainConfig) -> None:
        return None

    def cli_defaults(self, explicit: dict[str, Any], resume: bool) -> dict[str, Any]:
        return {}

    takes_address: ClassVar[bool] = False

    def check_address(self, address: str | None) -> None:
        return None

    @contextlib.contextmanager
    def context(self, cfg: TrainConfig, address: str | None) -> Iterator[None]:
        yield

    def resume(self, cfg: TrainConfig, plan: Plan) -> Any:  # pragma: no cover - resumable trainers override
        raise ValueError(f"{cfg.algo} runs are not resumable")
