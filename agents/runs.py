"""What every trainer writes into its run folder the same way: the progress log and the model
metadata (``model.tdoa.json``) that ``evaluate`` and the harness read. The SB3 trainer
(:mod:`agents.train`) and the RLlib one (:mod:`agents.rllib`) both import it; it imports
neither."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from baselines.fileio import atomic_write
from tdoa_env import ScenarioConfig

__all__ = ["PROGRESS_HEADER", "truncate_log", "model_meta"]

PROGRESS_HEADER = "timesteps,episode_return\n"


def truncate_log(path: Path, timesteps: int, header: str = PROGRESS_HEADER, column: int = 0) -> list[list[float]]:
    """Keep the rows of a CSV log (``progress.csv``, ``eval.csv``) whose ``column`` is at most
    ``timesteps`` (a killed run logged past its last checkpoint; the resumed run logs those steps
    again), rewritten under ``header`` (written alone when the file is missing). Partial lines,
    and lines of another width than the header's, go too. Returns the kept rows, parsed."""
    width = header.count(",") + 1
    lines = path.read_text().splitlines()[1:] if path.is_file() else []
    keep, rows = [], []
    for line in lines:
        try:
            row = [float(v) for v in line.split(",")]
        except ValueError:
            continue
        if len(row) == width and row[column] <= timesteps:
            keep.append(line + "\n")
            rows.append(row)
    atomic_write(path, (header + "".join(keep)).encode())
    return rows


def model_meta(cfg: Any, scen: ScenarioConfig, observation_shape: tuple[int, ...],
               action_shape: tuple[int, ...], timesteps: int) -> dict[str, Any]:
    """``model.tdoa.json``: what ``evaluate`` needs to rebuild the model's observation."""
    return {"algo": cfg.algo, "env": cfg.env, "observation": cfg.observation, "selection": cfg.selection,
            "central_critic": cfg.central_critic, "expert": cfg.expert,
            "name": cfg.run_name, "scenario": scen.to_dict(), "timesteps": int(timesteps), "seed": cfg.seed,
            "observation_shape": [int(v) for v in observation_shape], "action_shape": [int(v) for v in action_shape]}
