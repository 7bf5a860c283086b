"""Behaviour cloning and DAgger (``--algo bc|dagger``): the learner is PPO's policy class, fitted
to a harness method's actions (:mod:`agents.imitation` holds the algorithm). Minutes long, so
not resumable: a run starts again with ``--overwrite``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from tdoa_env import ScenarioConfig

from .base import Params, option
from .sb3 import SB3Params, SB3Trainer, Session

if TYPE_CHECKING:
    from ..config import TrainConfig

__all__ = ["BCParams", "DAggerParams", "BCTrainer", "DAggerTrainer"]


@dataclass(frozen=True)
class BCParams(SB3Params):
    expert: str | None = option(None, "the method imitated: a harness method that flies with the env's best set "
                                      "(greedy-gradient, substitute, screening, screening+, ...) or model:PATH")
    epochs: int = option(10, "passes over the demonstrations per round", low=1)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.expert is None:
            raise ValueError("--expert is needed by bc and dagger: the method imitated")

    def tags(self) -> str:
        assert self.expert is not None
        return f"-{self.expert.partition(':')[0]}" + self.extractor_tag()


@dataclass(frozen=True)
class DAggerParams(BCParams):
    rounds: int = option(8, "DAgger's rounds (the expert's share falls from 1 to 0 across them)", low=1)


class BCTrainer(SB3Trainer):
    algo: ClassVar[str] = "bc"
    params: ClassVar[type[Params]] = BCParams
    default_timesteps: ClassVar[int] = 12_800
    resumable: ClassVar[bool] = False
    default_log_std: ClassVar[float | None] = -1.0
    standardized: ClassVar[bool] = True
    description: ClassVar[str] = "(behaviour cloning of --expert)"
    rounds_of: ClassVar[int | None] = 1

    def validate(self, cfg: TrainConfig) -> None:
        super().validate(cfg)
        if cfg.selection not in ("best", "action"):
            raise ValueError(f"--selection {cfg.selection} trains with ppo or sac on the sb3 backend (the imitation "
                             "experts fly with the best set, or bid for it with --selection action)")

    def rounds(self, cfg: TrainConfig) -> int:
        return self.rounds_of if self.rounds_of is not None else int(cfg.get("rounds"))

    def budget(self, cfg: TrainConfig, n_uavs: int, n_steps: int) -> int:
        """Whole waves of ``n_copies`` episodes of ``n_steps`` per round."""
        wave = cfg.n_copies * n_steps * self.rounds(cfg)
        return -(-int(cfg.timesteps or 0) // wave) * wave

    def check(self, cfg: TrainConfig, scenario: ScenarioConfig, resume: bool) -> Any:
        from ..imitation import check_expert

        check_expert(cfg.get("expert"), scenario)
        return None

    def learn(self, cfg: TrainConfig, session: Session, resume: bool) -> int:
        from ..imitation import imitate

        evals = self._evals(cfg, session, resume, always=True)
        model = session.model
        return imitate(model, cfg, session.venv.scenario, cfg.env == "parallel",
                       on_round=lambda r, steps, loss: evals(model, steps) if evals else None)


class DAggerTrainer(BCTrainer):
    algo: ClassVar[str] = "dagger"
    params: ClassVar[type[Params]] = DAggerParams
    description: ClassVar[str] = "(DAgger's rounds of --expert's labels)"
    rounds_of: ClassVar[int | None] = None
