"""The validation log of a training run (``eval.csv``) and the validation-best model it keeps."""

from __future__ import annotations

import json
import math
import time
from typing import TYPE_CHECKING, Any

from baselines.fileio import atomic_path

from .runs import model_meta, truncate_log, write_meta

if TYPE_CHECKING:
    from .config import TrainConfig

__all__ = ["EvalLog"]


class EvalLog:
    """``eval.csv``: wall_s (training wall time, summed over resumes), timesteps, and the mean fix
    error and mean GDOP (steps 2..N) of the deterministic policy on ``eval_runs`` validation
    episodes (seeds from :data:`agents.config.VALIDATION_SEED`, each flown by
    :func:`baselines.rollout.fly` as the harness flies it): quality against wall time. The policy with the lowest
    validation error so far is kept as ``best_model.zip`` (with its ``best_model.tdoa.json``:
    ``evaluate --model RUN/best_model.zip``), as SB3's ``EvalCallback`` keeps its best model:
    early stopping on validation episodes, never on the evaluation seeds of the docs' tables."""

    header = "wall_s,timesteps,mean_error_m,mean_gdop_after_first_m\n"

    def __init__(self, cfg: TrainConfig, venv: Any, resume: bool, timesteps: int = 0) -> None:
        self.cfg, self.venv, self.path = cfg, venv, cfg.run_dir / "eval.csv"
        self.runs = int(cfg.get("eval_runs", 5))
        self.offset = 0.0
        self.best = math.inf
        # a killed run's rows past the checkpoint go (as progress.csv's); a new run starts empty
        rows = truncate_log(self.path, timesteps if resume else -1, self.header, column=1)
        if rows:
            self.offset = rows[-1][0]
            finite = [r[2] for r in rows if math.isfinite(r[2])]
            self.best = min(finite) if finite else math.inf
        best_meta = cfg.run_dir / "best_model.tdoa.json"
        if resume and best_meta.is_file():
            try:
                kept = json.loads(best_meta.read_text()).get("timesteps", math.inf) <= timesteps
            except (ValueError, UnicodeDecodeError):
                kept = False
            if not kept:  # from the discarded timeline: the resumed run finds its own
                for name in ("best_model.zip", "best_model.tdoa.json"):
                    (cfg.run_dir / name).unlink(missing_ok=True)
                self.best = math.inf
        self.start = time.perf_counter()

    def meta(self, timesteps: int) -> dict[str, Any]:
        return model_meta(self.cfg, self.venv.scenario, self.venv.observation_space.shape, self.venv.action_space.shape,
                          timesteps, sb3_class=getattr(self.cfg.trainer, "model_class", None))

    def __call__(self, model: Any, timesteps: int) -> float:
        """Evaluate ``model`` now and append a row; the evaluation's own time is not counted."""
        from baselines.rollout import fly
        from baselines.summary import summarise

        from .config import VALIDATION_SEED
        from .policy import ModelPolicy

        t0 = time.perf_counter()
        wall = self.offset + t0 - self.start
        policy = ModelPolicy.from_model(model, self.meta(timesteps))
        scen, runs = self.venv.scenario, self.runs  # a distribution: each seed's episode draws its scenario
        seeds = [VALIDATION_SEED + r for r in range(runs)]
        # one seed at a time: a batch would change the float32 rounding of a central model's
        # actions, and eval.csv is to equal evaluate --model ... --seed 20000 on the same seeds
        eps = {s: fly(policy, scen, [s])[0] for s in seeds}
        entry = summarise({"eval": eps}, scen, VALIDATION_SEED, runs)["methods"]["eval"]  # the harness's figures
        err, gdop = (math.nan if entry[k] is None else entry[k] for k in ("mean_error_m", "mean_gdop_after_first_m"))
        with open(self.path, "a") as fh:
            fh.write(f"{wall:.2f},{timesteps},{err:.3f},{gdop:.3f}\n")
        if math.isfinite(err) and err < self.best:  # the validation-best policy, as SB3's EvalCallback keeps it
            self.best = err
            best = self.cfg.run_dir / "best_model.zip"
            with atomic_path(best) as tmp:
                model.save(tmp)
            write_meta(self.cfg.run_dir / "best_model.tdoa.json", self.meta(timesteps) | {"name": self.cfg.run_name
                                                                                           + "-best"})
        self.start += time.perf_counter() - t0
        return err
