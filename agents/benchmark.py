"""The score table: every task variant, the reference methods and learned baselines, one table.

``tdoa-swarm benchmark --variants paper,small,partial,manoeuvring --out DIR`` fills one *cell*
per (variant, row) and builds ``DIR/scores.md``, ``scores.csv`` and ``scores.json`` from every
cell there is:

- a method row (``--methods``, any harness method; default random, fixed, greedy-gradient,
  screening) flies ``--runs`` episodes (env seeds ``--seed`` ..) of the variant's scenario with
  the method's own set choice (the harness's :func:`~baselines.harness.compare`): these
  methods are centralised, they see the whole swarm and (but ``fixed``) re-select the best set;
- a learned row (``--learned``; ``ppo``: parameter-sharing PPO on the local observation,
  ``observation="local"``, with the variant's selection, so that on the partially observed
  task it bids for the set; ``mappo``: the same with a centralised critic, MAPPO-style, the
  critic also reading the swarm's state, :class:`agents.nets.CentralCriticPolicy`) trains
  ``--seeds`` models (training seeds 0 ..; ``--timesteps`` agent steps each, PPO's defaults
  otherwise) and evaluates each on the same episodes. RLlib 2.61's new API stack ships no
  centralised-critic algorithm (its example is in ``rllib/examples/_old_api_stack``), so the
  centralised critic is built on SB3's ``ActorCriticPolicy``.

Each cell is ``DIR/cells/VARIANT/ROW.json`` (a learned cell per training seed,
``ROW-seedS.json``), written atomically when it is complete; a rerun skips the cells that exist
and continues a killed training from its last checkpoint, so a long table can be built over
several runs (and widened: another run may add variants, methods or seeds). A damaged cell (a
file that is not a complete cell) is made again. The settings that make cells comparable (runs,
seed, and the training timesteps once a learned row is asked for) are kept in
``DIR/benchmark.json``; a rerun with other settings is refused (exit 2) rather than mixing
cells, and so is a training folder of other settings. The tables are rebuilt from every cell
after each one, each file written atomically.

Columns: mean return (the Gymnasium env's summed team reward per episode) and mean fix error
(km), each with a 95% confidence interval: over the episodes for a method row (Student t on the
per-episode values), over the training seeds for a learned row (t on the per-seed means, so it
holds the seed-to-seed spread, the larger one); and the normalised score
``(return - random) / (screening - random)`` (random = 0, the screening planner = 1) of the
same variant, null where either reference cell is missing.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import tdoa_env
from baselines import harness
from baselines.checks import UsageError, check_int, check_out_dir
from baselines.fileio import atomic_write
from tdoa_env import ScenarioConfig

__all__ = ["VARIANT_NAMES", "LEARNED", "DEFAULT_METHODS", "BenchmarkConfig", "variant_name", "run_benchmark",
           "score_table", "markdown_scores", "t_quantile", "trained_model", "read_cell", "read_cells"]

DEFAULT_METHODS = ("random", "fixed", "greedy-gradient", "screening")
DEFAULT_VARIANTS = ("paper", "small", "manoeuvring", "no-fly", "partial")
LEARNED: dict[str, dict[str, Any]] = {
    "ppo": {"row": "ppo-shared-local", "algo": "ppo", "env": "parallel", "observation": "local"},
    "mappo": {"row": "mappo-shared-local", "algo": "ppo", "env": "parallel", "observation": "local",
              "central_critic": True},
}
"""Learned rows: ``--learned`` name -> its row label and the TrainConfig fields it fixes."""


def variant_name(env_id: str) -> str:
    """``tdoa_env/TdoaSwarmRangeNoise-v0`` -> ``range-noise``; the paper task's id -> ``paper``."""
    stem = env_id.split("/")[-1].removeprefix("TdoaSwarm").rsplit("-v", 1)[0]
    return re.sub(r"(?<!^)(?=[A-Z])", "-", stem).lower() or "paper"


VARIANT_NAMES: dict[str, str] = {variant_name(i): i for i in tdoa_env.VARIANTS}
"""Short name (``--variants``) -> versioned env id, for every id of :data:`tdoa_env.VARIANTS`."""


def _variant(name: str) -> str:
    if name in VARIANT_NAMES:
        return name
    if name in tdoa_env.VARIANTS:
        return variant_name(name)
    raise UsageError(f"unknown variant {name!r}; known: {', '.join(VARIANT_NAMES)} (or their ids)")


@dataclass(frozen=True)
class BenchmarkConfig:
    """One benchmark invocation (see the module doc): ``variants`` short names, ``methods``
    harness names, ``learned`` names of :data:`LEARNED`, ``seeds`` training seeds per learned
    row, ``timesteps`` agent steps per training, ``runs`` evaluation episodes from env seed
    ``seed``, ``workers`` processes for the episodes, ``out`` the folder."""

    variants: tuple[str, ...] = DEFAULT_VARIANTS
    methods: tuple[str, ...] = DEFAULT_METHODS
    learned: tuple[str, ...] = ("ppo", "mappo")
    seeds: int = 3
    timesteps: int = 800_000
    runs: int = 10
    seed: int = 10_000
    workers: int = 1
    out: str = "benchmark"

    def __post_init__(self) -> None:
        object.__setattr__(self, "variants", tuple(_variant(v) for v in self.variants))
        if not self.variants:
            raise UsageError("--variants must name at least one variant")
        harness.check_compare_args(self.methods, self.runs, self.seed, self.workers, prefix="--")
        for name in self.learned:
            if name not in LEARNED:
                raise UsageError(f"unknown learned row {name!r}; known: {', '.join(LEARNED)}")
        check_int("--seeds", self.seeds, 1)
        check_int("--timesteps", self.timesteps, 1)

    @property
    def settings(self) -> dict[str, int | None]:
        """What makes two cells comparable, kept in ``benchmark.json``: the evaluation episodes,
        and the training budget once a learned row is asked for (None before)."""
        return {"runs": self.runs, "seed": self.seed, "timesteps": self.timesteps if self.learned else None}


def t_quantile(df: int) -> float:
    """The 0.975 quantile of Student's t with ``df`` degrees of freedom (two-sided 95%): the
    standard table (3 decimals) for df 1..30, beyond it the Cornish-Fisher expansion about the
    normal quantile to 1/df^2 (within 2e-4 of the exact value there: 2.0096 at df = 49)."""
    table = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
             2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
             2.045, 2.042)
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df}")
    if df <= len(table):
        return table[df - 1]
    z = 1.959963984540054
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


def _interval(values: Sequence[float]) -> tuple[float | None, float | None]:
    """(mean, 95% half-width) of finite values; half-width None for fewer than two."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if not len(x):
        return None, None
    if len(x) < 2:
        return float(x.mean()), None
    return float(x.mean()), float(t_quantile(len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))


# ---------------------------------------------------------------------------- cells
def _cell_path(out: Path, variant: str, row: str, seed: int | None = None) -> Path:
    tail = "" if seed is None else f"-seed{seed}"
    return out / "cells" / variant / f"{row.replace(':', '_').replace('/', '_')}{tail}.json"


def _scenario(variant: str) -> tuple[ScenarioConfig, dict[str, Any]]:
    kwargs = dict(tdoa_env.VARIANTS[VARIANT_NAMES[variant]])
    return ScenarioConfig.from_spec(kwargs.get("config", "paper")), kwargs


def _method_cell(cfg: BenchmarkConfig, variant: str, method: str) -> dict[str, Any]:
    scen, _ = _scenario(variant)
    t0 = time.perf_counter()
    figures = _evaluate(cfg, scen, method)
    return {"variant": variant, "row": method, "kind": "method", "wall_s": time.perf_counter() - t0, **figures}


_FIGURES = ("run_return", "run_mean_error_m", "mean_return", "mean_error_m", "mean_gdop_after_first_m",
            "violations_per_run")
"""What a cell keeps of the harness's summary of its row."""


def _evaluate(cfg: BenchmarkConfig, scen: ScenarioConfig, method: str) -> dict[str, Any]:
    """The :data:`_FIGURES` of ``method`` on the benchmark's evaluation episodes."""
    res = harness.compare([method], scen, cfg.runs, seed=cfg.seed, workers=cfg.workers, progress=False)
    return {key: res["methods"][method][key] for key in _FIGURES}


def train_config(cfg: BenchmarkConfig, variant: str, name: str, seed: int):
    """The :class:`~agents.train.TrainConfig` of learned row ``name`` on ``variant``, seed ``seed``."""
    from .train import TrainConfig

    _, kwargs = _scenario(variant)
    spec = {k: v for k, v in LEARNED[name].items() if k != "row"}
    selection = kwargs.get("selection", "best")
    return TrainConfig(**spec, selection=selection, scenario=kwargs.get("config", "paper"), timesteps=cfg.timesteps,
                       seed=seed, out=str(Path(cfg.out) / "runs" / variant), progress_bar=False)


def _model_timesteps(run: Path) -> int | None:
    """The timesteps ``model.tdoa.json`` records beside a complete ``model.zip`` (None: no
    model); ``ValueError`` naming the file if it is unreadable."""
    model, meta = run / "model.zip", run / "model.tdoa.json"
    if not (model.is_file() and meta.is_file()):
        return None
    try:
        data = json.loads(meta.read_text())
        steps = data["timesteps"] if isinstance(data, dict) else None
        if not isinstance(steps, int):
            raise ValueError("no integer 'timesteps'")
    except (ValueError, KeyError, UnicodeDecodeError) as exc:
        raise UsageError(f"unreadable {meta} ({exc}): delete that run folder to train it again") from None
    return steps


def trained_model(tc: Any, budget: int) -> Path:
    """The model of training run ``tc`` at ``budget`` timesteps: trained if its folder is empty;
    taken as it is if complete (``model.zip`` at ``budget``, with or without its checkpoints);
    continued from its last checkpoint if a run was cut short; started again if it was killed
    before its first checkpoint and left no model (nothing to keep). A folder trained with other
    settings (a field that differs, or more timesteps than ``budget``) is refused with
    ``ValueError`` naming what differs, never relabelled."""
    from .train import config_diff, prepare, train

    run = tc.run_dir
    if not (run.is_dir() and any(run.iterdir())):
        return Path(train(tc))
    has_config = (run / "config.json").is_file()
    diff = config_diff(tc) if has_config else []
    if diff:
        raise UsageError(f"{run} was trained with {'; '.join(diff)}: use another --out, or delete that run folder")
    steps = _model_timesteps(run) if has_config else None
    latest = run / "checkpoints" / "latest.txt"
    done = steps
    if latest.is_file():
        name = latest.read_text().strip().removeprefix("step_")
        done = int(name) if name.isdigit() else -1
    if done is not None and done > budget:
        raise UsageError(f"{run} was trained to {done} timesteps, more than this benchmark's {budget}: use its "
                         "--timesteps or another --out")
    if steps == budget:
        return run / "model.zip"
    if latest.is_file():
        prepare(tc, resume=True)  # a complete checkpoint, or ValueError naming what is broken
        return Path(train(tc, resume=True))
    if steps is not None:  # a model short of the budget and no checkpoint to continue it from
        raise UsageError(f"{run} holds a model of {steps} timesteps and no checkpoint to continue it to {budget}: "
                         "delete that run folder to train it again")
    return Path(train(tc, overwrite=True))


def _learned_cell(cfg: BenchmarkConfig, variant: str, name: str, seed: int) -> dict[str, Any]:
    tc = train_config(cfg, variant, name, seed)
    scen, _ = _scenario(variant)
    t0 = time.perf_counter()
    model = trained_model(tc, tc.budget(scen.n_uavs, scen.n_steps))
    train_s = time.perf_counter() - t0
    trained = _model_timesteps(model.parent)
    figures = _evaluate(cfg, scen, f"model:{model}")
    return {"variant": variant, "row": LEARNED[name]["row"], "kind": "learned", "training_seed": seed,
            "model": str(model), "timesteps": trained, "train_s": train_s, "wall_s": time.perf_counter() - t0,
            **figures}


def _settings(cfg: BenchmarkConfig) -> dict[str, int | None]:
    """The settings ``benchmark.json`` is to hold after this run: ``cfg``'s, refused (exit 2)
    where they differ from those of the cells already there; a budget recorded by an earlier
    run is kept by one without learned rows."""
    out = Path(cfg.out)
    path = out / "benchmark.json"
    now = cfg.settings
    if not path.is_file():
        if (out / "cells").exists() or (out / "runs").exists():
            raise UsageError(f"{cfg.out} has cells or runs but no benchmark.json: not a benchmark folder of this "
                             "version (use another --out)")
        return now
    try:
        saved = json.loads(path.read_text())
        if not isinstance(saved, dict) or set(saved) != set(now):
            raise ValueError(f"expected an object with {', '.join(now)}")
    except (ValueError, UnicodeDecodeError) as exc:
        raise UsageError(f"unreadable {path} ({exc})") from None
    moved = [f"{k} {saved[k]} -> {v}" for k, v in now.items() if v is not None and saved[k] is not None
             and saved[k] != v]
    if moved:
        raise UsageError(f"{cfg.out} holds cells made with other settings ({', '.join(moved)}): use another --out, "
                         "or the same settings to continue it")
    return {k: saved[k] if v is None else v for k, v in now.items()}


CELL_KEYS = ("variant", "row", "kind", "wall_s") + _FIGURES
"""Every cell holds these (a learned one also its training seed, model and timesteps)."""


def read_cell(path: Path) -> dict[str, Any] | None:
    """The cell at ``path``, or None if it is damaged (not JSON, not an object, a key missing):
    a damaged cell is made again, never read as a result."""
    try:
        cell = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(cell, dict) or any(k not in cell for k in CELL_KEYS):
        return None
    return cell


def run_benchmark(cfg: BenchmarkConfig, log: Any = print) -> dict[str, Any]:
    """Fill every missing cell of ``cfg`` (method cells first: minutes; then the trainings) and
    write the tables; returns :func:`score_table`'s result. Each cell is written when complete."""
    out = check_out_dir(cfg.out)
    settings = _settings(cfg)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "benchmark.json", json.dumps(settings, indent=1).encode())
    todo: list[tuple[Path, Any]] = []
    for v in cfg.variants:
        for m in cfg.methods:
            todo.append((_cell_path(out, v, m), lambda v=v, m=m: _method_cell(cfg, v, m)))
    for v in cfg.variants:
        for name in cfg.learned:
            for s in range(cfg.seeds):
                todo.append((_cell_path(out, v, LEARNED[name]["row"], s),
                             lambda v=v, n=name, s=s: _learned_cell(cfg, v, n, s)))
    for path, make in todo:
        if path.is_file():
            if read_cell(path) is not None:
                log(f"have {path.relative_to(out)}")
                continue
            log(f"damaged {path.relative_to(out)}: made again")
        cell = make()
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps(cell, indent=1, allow_nan=False).encode())
        log(f"made {path.relative_to(out)} in {cell['wall_s']:.0f} s")
        write_tables(out)
    return write_tables(out)


# ---------------------------------------------------------------------------- the table
def read_cells(out: str | Path) -> list[dict[str, Any]]:
    """Every cell of the benchmark folder ``out`` (``UsageError`` naming a damaged one)."""
    cells = []
    for path in sorted((Path(out) / "cells").glob("*/*.json")):
        cell = read_cell(path)
        if cell is None:
            raise UsageError(f"damaged cell {path}: rerun the benchmark with its variant and row to make it again, "
                             "or delete it")
        cells.append(cell)
    return cells


def score_table(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (variant, row label): n (episodes, or training seeds), mean return and fix
    error (km) with 95% half-widths, the normalised score, the summed wall time (s)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for c in cells:
        groups.setdefault((c["variant"], c["row"]), []).append(c)
    rows = []
    for (variant, row), cs in groups.items():
        if cs[0]["kind"] == "method":
            ret, ret_ci = _interval(cs[0]["run_return"])
            err, err_ci = _interval(cs[0]["run_mean_error_m"])
            n = len(cs[0]["run_return"])
        else:
            ret, ret_ci = _interval([c["mean_return"] for c in cs])
            err, err_ci = _interval([c["mean_error_m"] for c in cs])
            n = len(cs)
        rows.append({"variant": variant, "row": row, "kind": cs[0]["kind"], "n": n, "mean_return": ret,
                     "return_ci95": ret_ci, "mean_error_km": None if err is None else err / 1e3,
                     "error_ci95_km": None if err_ci is None else err_ci / 1e3,
                     "wall_s": float(sum(c["wall_s"] for c in cs))})
    ref = {(r["variant"], r["row"]): r["mean_return"] for r in rows}
    for r in rows:
        lo, hi, x = ref.get((r["variant"], "random")), ref.get((r["variant"], "screening")), r["mean_return"]
        r["normalised_score"] = None
        if lo is not None and hi is not None and x is not None and hi != lo:
            r["normalised_score"] = (x - lo) / (hi - lo)
    order = {v: i for i, v in enumerate(VARIANT_NAMES)}
    rows.sort(key=lambda r: (order.get(r["variant"], 99), r["kind"] != "method", r["row"]))
    return rows


def _pm(v: float | None, ci: float | None, fmt: str) -> str:
    if v is None:
        return "n/a"
    return format(v, fmt) + ("" if ci is None else " ± " + format(ci, fmt))


def markdown_scores(rows: list[dict[str, Any]]) -> str:
    """The score table as Markdown (95% half-widths after ±)."""
    lines = ["| variant | row | n | mean return | mean fix error (km) | normalised score | wall time (s) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        n = f"{r['n']} {'episodes' if r['kind'] == 'method' else 'seeds'}"
        score = "n/a" if r["normalised_score"] is None else f"{r['normalised_score']:.2f}"
        lines.append(f"| {r['variant']} | {r['row']} | {n} | {_pm(r['mean_return'], r['return_ci95'], '.1f')} | "
                     f"{_pm(r['mean_error_km'], r['error_ci95_km'], '.3f')} | {score} | {r['wall_s']:.0f} |")
    return "\n".join(lines)


def write_tables(out: str | Path) -> dict[str, Any]:
    """``scores.md``, ``scores.csv``, ``scores.json`` from the cells in ``out`` (each atomic)."""
    out = Path(out)
    rows = score_table(read_cells(out))
    cols = ["variant", "row", "kind", "n", "mean_return", "return_ci95", "mean_error_km", "error_ci95_km",
            "normalised_score", "wall_s"]
    csv = ",".join(cols) + "\n" + "".join(
        ",".join("" if r[c] is None else f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c]) for c in cols) + "\n"
        for r in rows)
    atomic_write(out / "scores.md", (markdown_scores(rows) + "\n").encode())
    atomic_write(out / "scores.csv", csv.encode())
    result = {"settings": json.loads((out / "benchmark.json").read_text()), "rows": rows}
    atomic_write(out / "scores.json", json.dumps(result, indent=1, allow_nan=False).encode())
    return result
