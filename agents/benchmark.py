"""The score table (benchmark v1): localisation scored on the v1 tasks, constraints as costs
beside it, reference constants fixed, statistics as rliable computes them.

``tdoa-swarm benchmark --variants paper,relay --out DIR`` fills one *cell* per (variant, row)
and builds ``DIR/scores.md``, ``scores.csv``, ``scores.json`` and ``profiles.png`` from every
cell there is:

- a method row (``--methods``, any harness method; default random, fixed, greedy-gradient-safe,
  substitute-safe, screening) flies ``--runs`` episodes (env seeds ``--seed`` ..) of the task's
  scenario with the method's own set choice (the harness's :func:`~baselines.harness.compare`);
- a policy row (``--policy NAME=module:factory``, repeatable): any policy of the researcher's
  own, built by ``module.factory()`` (a :class:`~baselines.policy.Policy`, or a
  :class:`~baselines.policy.ObservationPolicy` over per-agent observations), flown the same way
  under the row label NAME (``examples/rule_policy.py`` is a worked example);
- a learned row (``--learned``; ``ppo``: parameter-sharing PPO on the local observation,
  ``observation="local"``, with the task's selection; ``mappo``: the same with a centralised
  critic, :class:`agents.nets.CentralCriticPolicy`) trains ``--seeds`` models (training seeds
  0 ..; ``--timesteps`` agent steps each) on ``reward="penalised"`` (PPO cannot use costs: the
  accuracy term minus the costs, with the scenario's weights) and evaluates each on the same
  episodes as the methods.

Every cell keeps its return (the episode's summed accuracy term: the v1 reward, what a
PettingZoo agent's return is on a v1 id) and its cost (the episode's summed ``info["cost"]``).
The normalised score is :mod:`baselines.scoring`'s: ``(return - random) / (reference - random)``
with constants shipped in the package (``tdoa_env/reference_scores.json``: the random policy
and ``substitute-safe`` on env seeds 10000-10049), so it does not move between runs; a cell
whose mean cost per episode exceeds the task's ``cost_budget`` (1 UAV-step per episode on every
v1 task) is marked
infeasible and its scores are capped at 0. The aggregate over the tasks whose headroom (the
reference's mean GDOP over the reachable lower bound's) is at least ``HEADROOM_MIN`` gives IQM,
mean and optimality gap with stratified-bootstrap 95% intervals, and the probability of
improvement over the reference; where some row lacks some of those tasks (the paper's planner
made on three, say), a second aggregate over the tasks that every row has follows
(:func:`common_tasks`); ``profiles.png`` the performance profiles of the last aggregate.

Cells and resumption are as before: ``DIR/cells/VARIANT/ROW.json`` (a learned cell per training
seed, ``ROW-seedS.json``), written atomically when complete; a rerun skips the cells that exist,
continues a killed training from its last checkpoint and makes a damaged cell again. The
settings that make cells comparable (the benchmark version, runs, seed, and the training budget
once a learned row is asked for) are kept in ``DIR/benchmark.json``; a rerun with others is
refused (exit 2).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import tdoa_env
from baselines import harness, scoring
from baselines.checks import UsageError, check_int, check_out_dir
from baselines.fileio import atomic_path, atomic_write
from tdoa_env import ScenarioConfig
from tdoa_env.envs import has_matplotlib
from tdoa_env.tasks import task_ids

from .policy import as_method, as_methods

__all__ = ["VARIANT_NAMES", "LEARNED", "DEFAULT_METHODS", "DEFAULT_VARIANTS", "BENCHMARK_VERSION", "BenchmarkConfig",
           "variant_name", "run_benchmark", "score_table", "aggregate_table", "variant_table", "markdown_scores",
           "t_quantile", "trained_model", "read_cell", "read_cells", "parse_policy", "common_tasks"]

BENCHMARK_VERSION = 1
DEFAULT_METHODS = ("random", "fixed", "greedy-gradient-safe", "substitute-safe", "screening")
class _Variants(Mapping[str, str]):
    """Short name -> v1 id, read from the task registry when asked (a task registered after
    import, :func:`tdoa_env.register_task`, is a variant too)."""

    def _names(self) -> dict[str, str]:
        return {tdoa_env.TASKS[i].name: i for i in task_ids(BENCHMARK_VERSION)}

    def __getitem__(self, name: str) -> str:
        return self._names()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())


VARIANT_NAMES: Mapping[str, str] = _Variants()
"""Short name (``--variants``) -> the v1 id the benchmark scores, for every v1 task of the
registry (read live)."""
DEFAULT_VARIANTS = tuple(VARIANT_NAMES)
"""The built-in v1 tasks (``--variants``' default is every v1 task registered when it runs)."""
LEARNED: dict[str, dict[str, Any]] = {
    "ppo": {"row": "ppo-shared-local", "algo": "ppo", "env": "parallel", "observation": "local"},
    "mappo": {"row": "mappo-shared-local", "algo": "ppo", "env": "parallel", "observation": "local",
              "central_critic": True},
}
"""Learned rows: ``--learned`` name -> its row label and the TrainConfig fields it fixes (the
reward is TrainConfig's default, ``"penalised"``)."""
_ROW_LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,63}")


def variant_name(env_id: str) -> str:
    """The short name of a registered id: ``tdoa_env/TdoaSwarmRangeNoise-v1`` -> ``range-noise``."""
    if env_id not in tdoa_env.TASKS:
        raise UsageError(tdoa_env.unknown_name("task id", env_id, tdoa_env.TASKS, listing=False))
    return tdoa_env.TASKS[env_id].name


def _variant(name: str) -> str:
    if name in VARIANT_NAMES:
        return name
    if name in tdoa_env.TASKS:
        if tdoa_env.TASKS[name].version != BENCHMARK_VERSION:
            raise UsageError(f"benchmark v{BENCHMARK_VERSION} scores the v{BENCHMARK_VERSION} ids, not {name}")
        return tdoa_env.TASKS[name].name
    if "/" in name:
        near = tdoa_env.closest(name, task_ids(BENCHMARK_VERSION))
        raise UsageError(f"unknown task id {name!r}" + (f"; did you mean {near!r}?" if near else "")
                         + f" (benchmark v{BENCHMARK_VERSION} scores the v{BENCHMARK_VERSION} ids)")
    raise UsageError(tdoa_env.unknown_name("variant", name, VARIANT_NAMES, " (or their ids)"))


def parse_policy(text: str) -> tuple[str, str]:
    """``NAME=module:factory`` -> (row label, harness method ``py:module:factory``), checked:
    the label a plain name that is no harness method, the factory importable."""
    label, sep, target = text.partition("=")
    if not sep or ":" not in target:
        raise UsageError(f"--policy must be NAME=module:factory, got {text!r}")
    _check_label(label)
    return label, f"py:{target}"


def _check_label(label: str) -> None:
    """A policy row's label: a plain name (letters, digits, ``. _ + -``, not starting with a dot
    or ending in ``-seedN``) that is no harness method or learned row."""
    if not isinstance(label, str) or not _ROW_LABEL.fullmatch(label) or re.search(r"-seed\d+$", label):
        raise UsageError(f"a --policy NAME is letters, digits, . _ + - (not first, not ending in -seedN), "
                         f"got {label!r}")
    if label in harness.METHODS or any(label == spec["row"] for spec in LEARNED.values()):
        raise UsageError(f"--policy name {label!r} is a method or learned row already: choose another")


@dataclass(frozen=True)
class BenchmarkConfig:
    """One benchmark invocation (see the module doc): ``variants`` short names, ``methods``
    harness names, ``policies`` (row label, ``py:module:factory``) pairs, ``learned`` names of
    :data:`LEARNED`, ``seeds`` training seeds per learned row, ``timesteps`` agent steps per
    training, ``runs`` evaluation episodes from env seed ``seed``, ``workers`` processes for the
    episodes, ``out`` the folder."""

    variants: tuple[str, ...] = field(default_factory=lambda: tuple(VARIANT_NAMES))
    methods: tuple[str, ...] = DEFAULT_METHODS
    learned: tuple[str, ...] = ("ppo",)
    seeds: int = 3
    timesteps: int = 800_000
    runs: int = 50
    seed: int = 10_000
    workers: int = 1
    out: str = "benchmark"
    policies: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "variants", tuple(_variant(v) for v in self.variants))
        if not self.variants:
            raise UsageError("--variants must name at least one variant")
        if not self.methods and not self.policies and not self.learned:
            raise UsageError("nothing to do: name --methods, --policy or --learned rows")
        harness.check_compare_args(as_methods(self.methods) or ["random"], self.runs, self.seed, self.workers,
                                   prefix="--")
        for label, method in self.policies:
            _check_label(label)
            if not (isinstance(method, str) and method.startswith(harness.PY_PREFIX + ":")):
                raise UsageError(f"a policy row's method must be py:module:factory, got {method!r}")
        if self.policies:
            harness.check_methods([m for _, m in self.policies])
        labels = [label for label, _ in self.policies]
        if len(set(labels)) != len(labels):
            raise UsageError(f"--policy names must differ, got {labels}")
        for name in self.learned:
            if name not in LEARNED:
                raise UsageError(f"unknown learned row {name!r}; known: {', '.join(LEARNED)}")
        check_int("--seeds", self.seeds, 1)
        check_int("--timesteps", self.timesteps, 1)

    @property
    def settings(self) -> dict[str, int | None]:
        """What makes two cells comparable, kept in ``benchmark.json``: the benchmark version,
        the evaluation episodes, and the training budget once a learned row is asked for."""
        return {"version": BENCHMARK_VERSION, "runs": self.runs, "seed": self.seed,
                "timesteps": self.timesteps if self.learned else None}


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
    """``cells/VARIANT/ROW[-seedS].json``, ROW percent-encoded (``%`` ``:`` ``/`` as ``%25``
    ``%3A`` ``%2F``), so that two rows never share a file."""
    tail = "" if seed is None else f"-seed{seed}"
    name = row.replace("%", "%25").replace(":", "%3A").replace("/", "%2F")
    return out / "cells" / variant / f"{name}{tail}.json"


def _scenario(variant: str) -> tuple[ScenarioConfig, dict[str, Any]]:
    spec = tdoa_env.TASKS[VARIANT_NAMES[variant]]
    return ScenarioConfig.from_spec(spec.preset), spec.env_kwargs()


def _method_cell(cfg: BenchmarkConfig, variant: str, method: str, row: str | None = None) -> dict[str, Any]:
    scen, _ = _scenario(variant)
    t0 = time.perf_counter()
    figures = _evaluate(cfg, scen, method)
    return {"variant": variant, "row": row or method, "kind": "method" if row is None else "policy",
            "method": method, "wall_s": time.perf_counter() - t0, **figures}


_FIGURES = ("run_return", "run_mean_error_m", "run_cost", "mean_return", "mean_error_m", "mean_cost",
            "mean_gdop_after_first_m", "violations_per_run")
"""What a cell keeps of the harness's summary of its row."""


def _evaluate(cfg: BenchmarkConfig, scen: ScenarioConfig, method: str) -> dict[str, Any]:
    """The :data:`_FIGURES` of ``method`` (a harness name, ``py:module:factory`` or
    ``model:PATH``) on the benchmark's evaluation episodes."""
    res = harness.compare([as_method(method)], scen, cfg.runs, seed=cfg.seed, workers=cfg.workers, progress=False)
    return {key: res["methods"][method][key] for key in _FIGURES}


def train_config(cfg: BenchmarkConfig, variant: str, name: str, seed: int):
    """The :class:`~agents.train.TrainConfig` of learned row ``name`` on ``variant``, seed ``seed``."""
    from .train import TrainConfig

    task = tdoa_env.TASKS[VARIANT_NAMES[variant]]
    spec = {k: v for k, v in LEARNED[name].items() if k != "row"}
    return TrainConfig(**spec, selection=task.selection, scenario=task.preset, timesteps=cfg.timesteps,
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
            raise ValueError(f"expected an object with {', '.join(now)}: a benchmark folder of another version "
                             "has other keys")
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


def _number(x: Any, optional: bool = False) -> bool:
    if x is None:
        return optional
    try:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
    except OverflowError:  # an integer too large for a float
        return False


def _valid(cell: dict[str, Any]) -> bool:
    """Every figure of the cell of the type and range the table reads (numbers finite, lists of
    numbers or null of one length, costs and times >= 0, each mean the mean of its runs)."""
    lists = [cell[k] for k in ("run_return", "run_mean_error_m", "run_cost")]
    if not all(isinstance(v, list) and v and all(_number(x, optional=True) for x in v) for v in lists):
        return False
    if len({len(v) for v in lists}) != 1 or any(x is not None and x < 0 for x in cell["run_cost"]):
        return False
    if not all(_number(cell[k], optional=True) for k in ("mean_return", "mean_error_m", "mean_cost",
                                                         "mean_gdop_after_first_m")):
        return False
    if cell["mean_cost"] is not None and cell["mean_cost"] < 0:
        return False
    for mean, runs in (("mean_return", "run_return"), ("mean_cost", "run_cost")):  # the mean is its runs'
        finite = [x for x in cell[runs] if x is not None]
        if (cell[mean] is None) != (not finite):
            return False
        try:
            scale = max(abs(x) for x in finite) if finite else 0.0  # a mean that cancels keeps its runs' rounding
            if finite and not math.isclose(cell[mean], math.fsum(finite) / len(finite), rel_tol=1e-9,
                                           abs_tol=1e-12 * max(scale, 1.0)):
                return False
        except OverflowError:  # runs too large for their sum
            return False
    if not (_number(cell["wall_s"]) and cell["wall_s"] >= 0 and isinstance(cell["violations_per_run"], dict)):
        return False
    if cell["kind"] not in ("method", "policy", "learned") or not all(isinstance(cell[k], str) for k in ("variant",
                                                                                                        "row")):
        return False
    return cell["kind"] != "learned" or (isinstance(cell.get("training_seed"), int)
                                         and not isinstance(cell["training_seed"], bool))


def read_cell(path: Path) -> dict[str, Any] | None:
    """The cell at ``path``, or None if it is damaged (not JSON, not an object, a key missing, a
    figure of the wrong type or range): a damaged cell is made again, never read as a result."""
    try:
        cell = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return None
    if not isinstance(cell, dict) or any(k not in cell for k in CELL_KEYS) or not _valid(cell):
        return None
    return cell


def _sweep_temp_files(out: Path, older_than_s: float = 600.0) -> None:
    """Remove the temporary files that a killed write left in ``cells/`` (``.NAME.tmp-PID-*``,
    never read as cells) once they are ``older_than_s`` old: a live run's write is younger."""
    now = time.time()
    for tmp in (out / "cells").glob("*/.*.tmp-*"):
        with contextlib.suppress(OSError):
            if now - tmp.stat().st_mtime > older_than_s:
                tmp.unlink()


def run_benchmark(cfg: BenchmarkConfig, log: Any = print) -> dict[str, Any]:
    """Fill every missing cell of ``cfg`` (method and policy cells first: minutes; then the
    trainings) and write the tables; returns :func:`write_tables`' result. Each cell is written
    when complete."""
    out = check_out_dir(cfg.out)
    settings = _settings(cfg)
    for v in cfg.variants:  # a model or policy that cannot fly a variant is refused before any cell is made
        try:
            harness.check_methods(as_methods(list(cfg.methods) + [m for _, m in cfg.policies]) or ["random"],
                                  _scenario(v)[0])
        except ValueError as exc:
            raise UsageError(f"variant {v}: {exc}") from None
    out.mkdir(parents=True, exist_ok=True)
    _sweep_temp_files(out)
    atomic_write(out / "benchmark.json", json.dumps(settings, indent=1).encode())
    todo: list[tuple[Path, Any, dict[str, Any]]] = []  # (cell, how to make it, what it must say it is)
    for v in cfg.variants:
        for m in cfg.methods:
            todo.append((_cell_path(out, v, m), lambda v=v, m=m: _method_cell(cfg, v, m),
                         {"variant": v, "row": m, "kind": "method"}))
        for label, method in cfg.policies:
            todo.append((_cell_path(out, v, label), lambda v=v, m=method, r=label: _method_cell(cfg, v, m, r),
                         {"variant": v, "row": label, "kind": "policy", "method": method}))
    for v in cfg.variants:
        for name in cfg.learned:
            for s in range(cfg.seeds):
                row = LEARNED[name]["row"]
                todo.append((_cell_path(out, v, row, s), lambda v=v, n=name, s=s: _learned_cell(cfg, v, n, s),
                             {"variant": v, "row": row, "kind": "learned", "training_seed": s}))
    pending = []
    for path, make, want in todo:  # every refusal before any work; damaged cells moved aside, to be made again
        if not path.is_file():
            pending.append((path, make))
            continue
        have = read_cell(path)
        if have is None:
            aside = path.with_name(path.name + ".damaged")
            os.replace(path, aside)
            log(f"damaged {path.relative_to(out)} (moved to {aside.name}): made again")
            pending.append((path, make))
        elif {k: have.get(k) for k in want} != want:
            raise UsageError(f"{path} holds another row ({', '.join(f'{k} {have.get(k)!r}' for k in want)}), "
                             f"not {', '.join(f'{k} {v!r}' for k, v in want.items())}: delete it, or name the row "
                             "otherwise")
        else:
            log(f"have {path.relative_to(out)}")
    for path, make in pending:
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
        if path.name.startswith("."):  # a write in flight, or one a kill left (atomic_path's temporary)
            continue
        cell = read_cell(path)
        if cell is None:
            raise UsageError(f"damaged cell {path}: rerun the benchmark with its variant and row to make it again, "
                             "or delete it")
        own = _cell_path(Path(out), cell["variant"], cell["row"], cell.get("training_seed")
                         if cell["kind"] == "learned" else None)
        if own.name != path.name or cell["variant"] != path.parent.name:
            raise UsageError(f"cell {path} says it is variant {cell['variant']!r}, row {cell['row']!r}, which is "
                             f"cells/{cell['variant']}/{own.name}: delete it or move it back")
        cells.append(cell)
    return cells


def _constants(variant: str, refs: dict[str, Any]) -> dict[str, Any] | None:
    return refs.get(VARIANT_NAMES.get(variant, ""))


def score_table(cells: list[dict[str, Any]], refs: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """One row per (variant, row label): n (episodes, or training seeds), mean return and fix
    error (km) with 95% half-widths (Student t over the episodes of a method or policy cell,
    over the seeds' means of a learned row), the mean cost per episode, feasibility (every cell
    within the task's cost budget; ``feasible_cells`` counts them), the normalised score with
    its 95% half-width the same way (:func:`baselines.scoring.cell_scores`: capped at 0 in an
    infeasible cell), and for the aggregates ``scores``, the row's per-episode scores (a learned
    row's seeds one after the other) with ``groups``, the training seed of each (None for a
    method), and the summed wall time (s). ``refs``: the reference constants (default the
    shipped ones)."""
    refs = scoring.reference_scores() if refs is None else refs
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for c in cells:
        groups.setdefault((c["variant"], c["row"]), []).append(c)
    rows = []
    for (variant, row), cs in groups.items():
        kind = cs[0]["kind"]
        cs = sorted(cs, key=lambda c: c.get("training_seed", 0))
        const = _constants(variant, refs)
        budget = tdoa_env.TASKS[VARIANT_NAMES[variant]].cost_budget if variant in VARIANT_NAMES else 0.0
        ok = [scoring.feasible(c["mean_cost"], budget) for c in cs]
        scores: list[float] | None = None
        seeds: list[int] | None = None
        per_cell: list[float] = []
        if const is not None and all(None not in c["run_return"] for c in cs):
            scores, seeds = [], []
            for c in cs:
                s, _ = scoring.cell_scores(c["run_return"], c["mean_cost"], budget, const["random"],
                                           const["reference"])
                scores += [float(v) for v in s]
                seeds += [int(c.get("training_seed", 0))] * len(s)
                per_cell.append(float(np.mean(s)))
        if kind == "learned":
            ret, ret_ci = _interval([c["mean_return"] for c in cs])
            err, err_ci = _interval([c["mean_error_m"] for c in cs])
            score, score_ci = _interval(per_cell) if scores is not None else (None, None)
            n = len(cs)
        else:
            ret, ret_ci = _interval(cs[0]["run_return"])
            err, err_ci = _interval(cs[0]["run_mean_error_m"])
            score, score_ci = _interval(scores) if scores is not None else (None, None)
            n = len(cs[0]["run_return"])
        costs = [c["mean_cost"] for c in cs if c["mean_cost"] is not None]
        rows.append({"variant": variant, "row": row, "kind": kind, "n": n, "mean_return": ret,
                     "return_ci95": ret_ci, "mean_error_km": None if err is None else err / 1e3,
                     "error_ci95_km": None if err_ci is None else err_ci / 1e3,
                     "mean_cost": float(np.mean(costs)) if costs else None, "feasible": all(ok),
                     "feasible_cells": f"{sum(ok)}/{len(cs)}", "normalised_score": score, "score_ci95": score_ci,
                     "scores": scores, "groups": seeds if kind == "learned" else None,
                     "wall_s": float(sum(c["wall_s"] for c in cs))})
    order = {v: i for i, v in enumerate(VARIANT_NAMES)}
    rows.sort(key=lambda r: (order.get(r["variant"], 99), r["kind"] == "learned", r["kind"] == "policy", r["row"]))
    return rows


def variant_table(cells: list[dict[str, Any]], settings: dict[str, Any], refs: dict[str, Any] | None = None
                  ) -> list[dict[str, Any]]:
    """One row per variant with cells: its id, the reference constants, the headroom, whether
    it enters the aggregate (headroom >= ``HEADROOM_MIN``), and ``reproduced``: with the
    constants' own settings (runs, seed), whether this folder's random and reference cells give
    the constants' mean returns exactly (None where they cannot be compared)."""
    refs = scoring.reference_scores() if refs is None else refs
    out = []
    for variant in [v for v in VARIANT_NAMES if any(c["variant"] == v for c in cells)]:
        const = _constants(variant, refs)
        entry: dict[str, Any] = {"variant": variant, "id": VARIANT_NAMES[variant], "random": None, "reference": None,
                                 "headroom": None, "in_aggregate": False, "reproduced": None,
                                 "cost_budget": tdoa_env.TASKS[VARIANT_NAMES[variant]].cost_budget}
        if const is not None:
            spec = tdoa_env.TASKS[VARIANT_NAMES[variant]]
            entry.update(random=const["random"], reference=const["reference"], headroom=const["headroom"],
                         in_aggregate=spec.aggregate and const["headroom"] >= scoring.HEADROOM_MIN)
            if (settings.get("runs"), settings.get("seed")) == (const["runs"], const["seed"]):
                mine = {c["row"]: c["mean_return"] for c in cells if c["variant"] == variant and c["kind"] == "method"}
                pairs = [(mine[m], const[k]) for m, k in ((scoring.RANDOM_METHOD, "random"),
                                                         (const["reference_method"], "reference")) if m in mine]
                entry["reproduced"] = all(a == b for a, b in pairs) if pairs else None
        out.append(entry)
    return out


def aggregate_table(rows: list[dict[str, Any]], variants: list[dict[str, Any]], reps: int = 2000,
                    tasks: list[str] | None = None) -> dict[str, Any]:
    """The aggregate over the variants that enter it (``variants``' ``in_aggregate``): for every
    row label with scores on all of them, of one run count per task (episodes; a learned row's
    seeds x episodes), IQM, mean and optimality gap with stratified-bootstrap 95% intervals
    (seeded: a rerun prints the same; two-level over seeds, then episodes, for a learned row),
    the probability of improvement over the reference (``substitute-safe``), and ``feasible_tasks``,
    the tasks on which every cell of the row kept the budget. Feasible rows (on every task) are
    listed first, each part by IQM: an infeasible row never ranks above a feasible one, and its
    capped scores never exceed 0 where it broke a constraint. ``tasks``: a subset of those
    variants to aggregate over instead (:func:`common_tasks`)."""
    eligible = [v["variant"] for v in variants if v["in_aggregate"]]
    tasks = eligible if tasks is None else [t for t in eligible if t in tasks]
    per_label: dict[str, dict[str, dict[str, Any]]] = {}
    for r in rows:
        if r["variant"] in tasks and r["scores"] is not None:
            per_label.setdefault(r["row"], {})[r["variant"]] = r
    matrices, groups, feasible_tasks = {}, {}, {}
    for label, per in per_label.items():
        if set(per) != set(tasks) or len({len(per[t]["scores"]) for t in tasks}) != 1:
            continue
        if len({tuple(per[t]["groups"] or ()) for t in tasks}) != 1:
            continue
        matrices[label] = np.array([per[t]["scores"] for t in tasks]).T  # (n, T)
        groups[label] = per[tasks[0]]["groups"]
        feasible_tasks[label] = sum(per[t]["feasible"] for t in tasks)
    ref = matrices.get(scoring.REFERENCE_METHOD)
    result = []
    for label, x in matrices.items():
        entry = {"row": label, "n": int(x.shape[0]), "feasible_tasks": f"{feasible_tasks[label]}/{len(tasks)}",
                 **scoring.aggregate(x, reps, groups=groups[label])}
        entry["p_improvement_over_reference"] = None if ref is None else scoring.probability_of_improvement(x, ref)
        result.append(entry)
    result.sort(key=lambda e: (e["feasible_tasks"] != f"{len(tasks)}/{len(tasks)}", -e["iqm"][0]))
    left_out = sorted({r["row"] for r in rows} - set(matrices))
    return {"tasks": tasks, "rows": result, "matrices": matrices, "left_out": left_out}


def common_tasks(rows: list[dict[str, Any]], variants: list[dict[str, Any]]) -> list[str]:
    """The aggregate's variants on which every row label of the table has scores: the task set
    of a second aggregate in which every row takes part (a row made on fewer variants, the
    paper's planner on three say, is left out of the first)."""
    labels = {r["row"] for r in rows}
    have = {(r["variant"], r["row"]) for r in rows if r["scores"] is not None}
    tasks = [v["variant"] for v in variants if v["in_aggregate"] and all((v["variant"], lab) in have
                                                                           for lab in labels)]
    shape: dict[str, set[tuple[int, tuple[int, ...]]]] = {}
    for r in rows:  # a row whose runs differ between these tasks cannot be aggregated: leave the task set empty
        if r["variant"] in tasks and r["scores"] is not None:
            shape.setdefault(r["row"], set()).add((len(r["scores"]), tuple(r["groups"] or ())))
    return tasks if all(len(s) == 1 for s in shape.values()) else []


def _pm(v: float | None, ci: float | None, fmt: str) -> str:
    if v is None:
        return "n/a"
    return format(v, fmt) + ("" if ci is None else " ± " + format(ci, fmt))


def markdown_scores(rows: list[dict[str, Any]]) -> str:
    """The per-row score table as Markdown (95% half-widths after ±; an infeasible row's score
    is its capped one, marked)."""
    lines = ["| variant | row | n | mean return | mean fix error (km) | cost per episode | feasible | "
             "normalised score | wall time (s) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        n = f"{r['n']} {'seed' if r['kind'] == 'learned' else 'episode'}{'' if r['n'] == 1 else 's'}"
        cost = "n/a" if r["mean_cost"] is None else f"{r['mean_cost']:.2f}"
        ok = "yes" if r["feasible"] else f"**no** ({r['feasible_cells']} cells)"
        score = _pm(r["normalised_score"], r["score_ci95"], ".2f")
        lines.append(f"| {r['variant']} | {r['row']} | {n} | {_pm(r['mean_return'], r['return_ci95'], '.2f')} | "
                     f"{_pm(r['mean_error_km'], r['error_ci95_km'], '.3f')} | {cost} | {ok} | {score} | "
                     f"{r['wall_s']:.0f} |")
    return "\n".join(lines)


def markdown_variants(variants: list[dict[str, Any]]) -> str:
    """The per-variant table: constants, headroom, aggregate membership, reproduction check."""
    lines = ["| variant | id | random return | reference return | headroom | in aggregate | constants reproduced |",
             "|---|---|---|---|---|---|---|"]
    for v in variants:
        rep = {True: "yes", False: "**no: stale constants**", None: "n/a"}[v["reproduced"]]
        f = (lambda x: "n/a" if x is None else f"{x:.3f}")  # noqa: E731
        lines.append(f"| {v['variant']} | `{v['id']}` | {f(v['random'])} | {f(v['reference'])} | {f(v['headroom'])} | "
                     f"{'yes' if v['in_aggregate'] else 'no'} | {rep} |")
    return "\n".join(lines)


def markdown_aggregate(agg: dict[str, Any]) -> str:
    """The aggregate table (point [95% stratified-bootstrap interval])."""
    out = f"; not in it (a task missing, or runs unequal between tasks): {', '.join(agg['left_out'])}"
    lines = [f"Aggregate over {', '.join(agg['tasks']) or 'no task'}{out if agg['left_out'] else ''}:", "",
             "| row | runs per task | feasible on | IQM | mean | optimality gap | P(improvement over reference) |",
             "|---|---|---|---|---|---|---|"]
    for e in agg["rows"]:
        f = (lambda t: f"{t[0]:.2f} [{t[1]:.2f}, {t[2]:.2f}]")  # noqa: E731
        poi = e["p_improvement_over_reference"]
        lines.append(f"| {e['row']} | {e['n']} | {e['feasible_tasks']} | {f(e['iqm'])} | {f(e['mean'])} | "
                     f"{f(e['optimality_gap'])} | {'n/a' if poi is None else format(poi, '.2f')} |")
    return "\n".join(lines)


def plot_profiles(agg: dict[str, Any], path: Path) -> Path | None:
    """Performance profiles (the fraction of runs scoring above tau, over the aggregate's
    tasks) as a PNG, written atomically; None (nothing written) without matplotlib."""
    if not has_matplotlib():  # the core install
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    taus = np.linspace(-1.0, 2.0, 121)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for label, x in agg["matrices"].items():
        ax.plot(taus, scoring.performance_profile(x, taus), label=label)
    ax.set_xlabel("normalised score tau (random = 0, reference = 1)")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.set_title(f"performance profiles over {len(agg['tasks'])} tasks")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight", dpi=110)
    plt.close(fig)
    return path


_CSV_COLUMNS = ["variant", "row", "kind", "n", "mean_return", "return_ci95", "mean_error_km", "error_ci95_km",
                "mean_cost", "feasible", "normalised_score", "score_ci95", "wall_s"]


def write_tables(out: str | Path) -> dict[str, Any]:
    """``scores.md``, ``scores.csv``, ``scores.json`` and ``profiles.png`` from the cells in
    ``out`` (each atomic)."""
    out = Path(out)
    cells = read_cells(out)
    settings = json.loads((out / "benchmark.json").read_text())
    rows = score_table(cells)
    variants = variant_table(cells, settings)
    agg = aggregate_table(rows, variants)
    common = common_tasks(rows, variants)
    aggs = [agg] + ([aggregate_table(rows, variants, tasks=common)] if common and common != agg["tasks"] else [])
    csv = ",".join(_CSV_COLUMNS) + "\n" + "".join(
        ",".join("" if r[c] is None else f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c])
                 for c in _CSV_COLUMNS) + "\n" for r in rows)
    md = "\n\n".join([markdown_variants(variants), markdown_scores(rows)] + [markdown_aggregate(a) for a in aggs])
    atomic_write(out / "scores.md", (md + "\n").encode())
    atomic_write(out / "scores.csv", csv.encode())
    public = [{"tasks": a["tasks"], "rows": a["rows"], "left_out": a["left_out"]} for a in aggs]
    result = {"settings": settings, "variants": variants, "rows": rows, "aggregate": public[0],
              "aggregate_common": public[1] if len(public) > 1 else None}
    atomic_write(out / "scores.json", json.dumps(result, indent=1, allow_nan=False).encode())
    if aggs[-1]["matrices"]:  # every row that has all the tasks of the last aggregate
        plot_profiles(aggs[-1], out / "profiles.png")
    else:
        with contextlib.suppress(FileNotFoundError):
            (out / "profiles.png").unlink()  # no stale figure beside a table it does not show
    return result
