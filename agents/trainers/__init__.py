"""The trainers: one protocol (:class:`~agents.trainers.base.Trainer`), one module per family
(:mod:`~agents.trainers.sb3`: PPO and SAC; :mod:`~agents.trainers.imitation`: BC and DAgger;
:mod:`~agents.trainers.rllib`: RLlib's PPO), and the registry :data:`TRAINERS` that
:class:`agents.config.TrainConfig`, the ``train`` command line and its help read.

Adding an algorithm: a module here with its parameter dataclass (fields made with
:func:`~agents.trainers.base.option`) and its trainer class, and one entry in :data:`TRAINERS`.
Its flags, its ``--algo`` choice, its checks and its run folder then follow; nothing else is
edited (``tests/test_trainers.py`` adds one and finds it everywhere)."""

from __future__ import annotations

import dataclasses

from .base import Params, Plan, Trainer, TrainerBase, check_field, check_params, field_type, option
from .imitation import BCTrainer, DAggerTrainer
from .rllib import RLlibPPOTrainer
from .sb3 import PPOTrainer, SACTrainer

__all__ = ["TRAINERS", "BACKEND_LABELS", "register_trainer", "Params", "Plan", "Trainer", "TrainerBase", "option",
           "check_params", "check_field", "field_type"]

TRAINERS: dict[tuple[str, str], Trainer] = {}
"""(backend, algo) -> its trainer, in the order ``--help`` lists them."""

BACKEND_LABELS = {"sb3": "SB3", "rllib": "RLlib"}
"""How messages name a backend."""

RESERVED = frozenset({"resume", "overwrite", "address", "help", "params"})
"""``train`` flags that are not parameters: no trainer's field may take their names."""


def register_trainer(trainer: Trainer) -> Trainer:
    """Add ``trainer`` under ``(trainer.backend, trainer.algo)`` (``ValueError`` if that is taken
    or it does not follow the protocol); returns it."""
    if not isinstance(trainer, Trainer):
        raise ValueError(f"{trainer!r} does not follow the Trainer protocol")
    key = (trainer.backend, trainer.algo)
    if key in TRAINERS:
        raise ValueError(f"a trainer for --algo {key[1]} --backend {key[0]} is registered already")
    if not (isinstance(trainer.params, type) and issubclass(trainer.params, Params)):
        raise ValueError(f"{type(trainer).__name__}.params must subclass agents.trainers.Params")
    from ..config import SHARED_FIELDS  # config reads this registry: imported at call time, not at import

    for f in dataclasses.fields(trainer.params):
        if f.name in RESERVED or f.name in SHARED_FIELDS:
            raise ValueError(f"{type(trainer).__name__}: parameter {f.name!r} is a shared field or flag of train")
        if not f.metadata.get("help"):
            raise ValueError(f"{type(trainer).__name__}: parameter {f.name!r} has no help (make it with option())")
        for other in TRAINERS.values():
            twin = {g.name: g for g in dataclasses.fields(other.params)}.get(f.name)
            if twin is not None and field_type(twin) != field_type(f):
                raise ValueError(f"{type(trainer).__name__}: parameter {f.name!r} has another type than "
                                 f"{type(other).__name__}'s (one flag serves both)")
    TRAINERS[key] = trainer
    return trainer


for _trainer in (PPOTrainer(), SACTrainer(), BCTrainer(), DAggerTrainer(), RLlibPPOTrainer()):
    TRAINERS[(_trainer.backend, _trainer.algo)] = _trainer  # this package's own: checked by tests/test_trainers.py
