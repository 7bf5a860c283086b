"""The run folder, the same for every trainer: its lock, its creation (an ``--overwrite`` moves
the old run aside until the new one ends), ``config.json``, the progress log, the model metadata
(``model.tdoa.json``) that ``evaluate`` and the harness read, the atomic replacement of a model
folder, and the checks of a resume (the run's config against the one asked for).

Every file is written under a temporary name and renamed into place (:mod:`baselines.fileio`),
so a kill never leaves one half-written; a folder (an RLlib checkpoint or module) is written
whole beside its final name and renamed onto it.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from baselines.fileio import atomic_path, atomic_write, move_aside
from tdoa_env import ScenarioConfig, ScenarioDistribution

if TYPE_CHECKING:
    from .config import TrainConfig

__all__ = ["PROGRESS_HEADER", "truncate_log", "model_meta", "write_meta", "exclusive", "start_run", "finish_run",
           "replace_folder", "read_config", "no_run", "resume_config", "config_diff", "plot_training_curve"]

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


def model_meta(cfg: TrainConfig, scen: ScenarioConfig, observation_shape: tuple[int, ...],
               action_shape: tuple[int, ...], timesteps: int, **extra: Any) -> dict[str, Any]:
    """``model.tdoa.json``: what ``evaluate`` needs to rebuild the model's observation (and
    ``extra``: the SB3 class that loads it, an RLlib module's folder)."""
    return {"algo": cfg.algo, "env": cfg.env, "observation": cfg.observation, "selection": cfg.selection,
            "central_critic": cfg.get("central_critic", False), "expert": cfg.get("expert"),
            "name": cfg.run_name, "scenario": scen.to_dict(), "timesteps": int(timesteps), "seed": cfg.seed,
            "observation_shape": [int(v) for v in observation_shape],
            "action_shape": [int(v) for v in action_shape]} | extra


def write_meta(path: Path, meta: dict[str, Any]) -> None:
    """A metadata file (``model.tdoa.json``, ``best_model.tdoa.json``), atomically."""
    atomic_write(path, json.dumps(meta, indent=1).encode())


@contextlib.contextmanager
def exclusive(run: Path) -> Iterator[None]:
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


def start_run(cfg: TrainConfig, scen: ScenarioConfig, replace_existing: bool) -> Path | None:
    """Create the run folder of a new run: the previous run moved aside first when
    ``replace_existing`` (``--overwrite``; returned, deleted by :func:`finish_run`), then
    ``config.json`` (the flat config and the scenario's values) and an empty ``progress.csv``."""
    run = cfg.run_dir
    replaced = None
    if replace_existing:
        replaced = move_aside(run, "replaced")
        print(f"moved the previous run to {replaced} (deleted when this run ends)", file=sys.stderr)
    run.mkdir(parents=True, exist_ok=True)
    config = cfg.to_dict() | {"scenario_config": scen.to_dict()}
    atomic_write(run / "config.json", json.dumps(config, indent=1).encode())
    atomic_write(run / "progress.csv", PROGRESS_HEADER.encode())
    return replaced


def finish_run(replaced: Path | None) -> None:
    """The end of a run: the run it replaced (:func:`start_run`) deleted."""
    if replaced is not None:
        shutil.rmtree(replaced, ignore_errors=True)


def replace_folder(tmp: Path, final: Path) -> None:
    """``tmp`` (a complete folder) renamed onto ``final``, a previous ``final`` removed first."""
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)


def read_config(run: Path) -> dict[str, Any]:
    """A run folder's ``config.json`` (``ValueError`` if it is unreadable)."""
    try:
        saved = json.loads((run / "config.json").read_text())
        if not isinstance(saved, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot resume {run}: unreadable config.json ({exc})") from exc
    return saved


def no_run(cfg: TrainConfig) -> ValueError:
    """The error for --resume without a run, naming the runs of the same seed that do exist."""
    out = Path(cfg.out)
    found = sorted(p.name for p in out.glob(f"*-seed{cfg.seed}") if (p / "config.json").is_file()) \
        if out.is_dir() else []
    others = f" (runs with seed {cfg.seed} in {out}: {', '.join(found)})" if found else ""
    return ValueError(f"no run to resume in {cfg.run_dir}: start it without --resume{others}")


def resume_config(cfg: TrainConfig, explicit: dict[str, Any] | None = None) -> TrainConfig:
    """The config to resume ``cfg``'s run with: the run's own (config.json), and over it either
    the ``explicit`` fields (those given on the command line: a field not given keeps the run's
    own, its budget and evaluation cadence included) or, with ``explicit=None``, ``cfg``'s
    resumable fields (:func:`agents.config.resumable_fields`)."""
    from .config import TrainConfig, resumable_fields

    run = cfg.run_dir
    if not (run / "config.json").is_file():
        raise no_run(cfg)
    saved = read_config(run)
    merged = {k: v for k, v in saved.items() if k != "scenario_config"}
    if explicit is None:
        merged.update({k: cfg.get(k) for k in resumable_fields() if cfg.get(k) is not None})
    else:
        merged.update(explicit)
    try:
        return TrainConfig.from_dict(merged)
    except TypeError as exc:
        raise ValueError(f"cannot resume {run}: unreadable config.json ({exc})") from exc


def config_diff(cfg: TrainConfig, scen: ScenarioConfig | ScenarioDistribution | None = None) -> list[str]:
    """What differs between ``cfg`` and the config.json of its run folder (the fields a resume
    may not change, and the scenario's values), one ``field=saved (not now)`` per difference;
    ``ValueError`` for an unreadable config.json."""
    from .config import resumable_fields

    scen = cfg.scenario_config() if scen is None else scen
    saved = read_config(cfg.run_dir)
    now, free = cfg.to_dict(), resumable_fields()
    diff = [f"{k}={saved[k]!r} (not {now[k]!r})" for k in now
            if k in saved and k not in free and k != "scenario" and _jsonable(saved[k]) != _jsonable(now[k])]
    if "scenario_config" in saved:
        if _jsonable(saved["scenario_config"]) != _jsonable(scen.to_dict()):
            diff.append(f"scenario {saved.get('scenario')!r} with other values than {cfg.scenario!r}")
    elif saved.get("scenario") != cfg.scenario:
        diff.append(f"scenario={saved.get('scenario')!r} (not {cfg.scenario!r})")
    return diff


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value))


def plot_training_curve(run: Path) -> Path | None:
    """``training_curve.png``: episode return against timesteps (raw and a moving mean)."""
    lines = (run / "progress.csv").read_text().splitlines()[1:]
    if not lines:
        return None
    data = np.array([[float(v) for v in line.split(",")] for line in lines])
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4), dpi=100, layout="constrained")  # one draw (bbox_inches="tight" makes two)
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
        fig.savefig(tmp, format="png")
    return path
