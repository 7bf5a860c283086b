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

This module makes the cells and runs the benchmark; :mod:`agents.benchmark_cells` holds the
variants and the cells' format, :mod:`agents.benchmark_tables` the statistics and the outputs.
"""

from __future__ import annotations

import json
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tdoa_env
from baselines import harness
from baselines.checks import UsageError, check_int, check_out_dir
from baselines.fileio import atomic_write
from tdoa_env import ScenarioConfig, ScenarioDistribution

from .benchmark_cells import (
    BENCHMARK_VERSION,
    DEFAULT_VARIANTS,
    FIGURES,
    VARIANT_NAMES,
    cell_path,
    check_variant,
    read_cell,
    read_cells,
    sweep_temp_files,
    variant_name,
)
from .benchmark_tables import (
    aggregate_table,
    common_tasks,
    markdown_scores,
    score_table,
    t_quantile,
    variant_table,
    write_tables,
)
from .policy import as_method, as_methods

__all__ = ["VARIANT_NAMES", "LEARNED", "DEFAULT_METHODS", "DEFAULT_VARIANTS", "BENCHMARK_VERSION", "BenchmarkConfig",
           "variant_name", "run_benchmark", "score_table", "aggregate_table", "variant_table", "markdown_scores",
           "t_quantile", "trained_model", "read_cell", "read_cells", "parse_policy", "common_tasks"]

DEFAULT_METHODS = ("random", "fixed", "greedy-gradient-safe", "substitute-safe", "screening")
LEARNED: dict[str, dict[str, Any]] = {
    "ppo": {"row": "ppo-shared-local", "algo": "ppo", "env": "parallel", "observation": "local"},
    "mappo": {"row": "mappo-shared-local", "algo": "ppo", "env": "parallel", "observation": "local",
              "central_critic": True},
}
"""Learned rows: ``--learned`` name -> its row label and the TrainConfig fields it fixes (the
reward is TrainConfig's default, ``"penalised"``)."""
_ROW_LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,63}")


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
        object.__setattr__(self, "variants", tuple(check_variant(v) for v in self.variants))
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


# ---------------------------------------------------------------------------- cells
def _scenario(variant: str) -> tuple[ScenarioConfig | ScenarioDistribution, dict[str, Any]]:
    spec = tdoa_env.TASKS[VARIANT_NAMES[variant]]
    return spec.scenario, spec.env_kwargs()


def _method_cell(cfg: BenchmarkConfig, variant: str, method: str, row: str | None = None) -> dict[str, Any]:
    scen, _ = _scenario(variant)
    t0 = time.perf_counter()
    figures = _evaluate(cfg, scen, method)
    return {"variant": variant, "row": row or method, "kind": "method" if row is None else "policy",
            "method": method, "wall_s": time.perf_counter() - t0, **figures}


def _evaluate(cfg: BenchmarkConfig, scen: ScenarioConfig | ScenarioDistribution, method: str) -> dict[str, Any]:
    """The :data:`FIGURES` of ``method`` (a harness name, ``py:module:factory`` or
    ``model:PATH``) on the benchmark's evaluation episodes."""
    res = harness.compare([as_method(method)], scen, cfg.runs, seed=cfg.seed, workers=cfg.workers, progress=False)
    return {key: res["methods"][method][key] for key in FIGURES}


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
    sweep_temp_files(out)
    atomic_write(out / "benchmark.json", json.dumps(settings, indent=1).encode())
    todo: list[tuple[Path, Any, dict[str, Any]]] = []  # (cell, how to make it, what it must say it is)
    for v in cfg.variants:
        for m in cfg.methods:
            todo.append((cell_path(out, v, m), lambda v=v, m=m: _method_cell(cfg, v, m),
                         {"variant": v, "row": m, "kind": "method"}))
        for label, method in cfg.policies:
            todo.append((cell_path(out, v, label), lambda v=v, m=method, r=label: _method_cell(cfg, v, m, r),
                         {"variant": v, "row": label, "kind": "policy", "method": method}))
    for v in cfg.variants:
        for name in cfg.learned:
            for s in range(cfg.seeds):
                row = LEARNED[name]["row"]
                todo.append((cell_path(out, v, row, s), lambda v=v, n=name, s=s: _learned_cell(cfg, v, n, s),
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

