"""The benchmark's score: fixed reference constants, feasibility, and aggregate statistics as
rliable / marl-eval compute them.

**Normalised score.** For a task (a v1 id), ``(return - random) / (reference - random)``, where
``return`` is an episode's summed accuracy term (the v1 reward) and ``random`` and ``reference``
are constants shipped with the package (``tdoa_env/reference_scores.json``, made by
``benchmarks/reference_scores.py``): the mean returns of the ``random`` policy and of the
reference method (``substitute-safe``: the most accurate feasible rule) on the task's fixed
episodes (env seeds 10000 .. 10049), so that a score does not move between runs, the way
Atari's human and random scores are fixed.

**Feasibility.** A cell (a method on a task, or one training seed of a learned row) is
feasible when its mean cost per episode (``info["cost"]`` summed over an episode) is at most
the task's ``cost_budget`` (:class:`tdoa_env.TaskSpec`: 1 UAV-step per episode on every v1
task, for starts that break a constraint before any command can act). An infeasible cell's
scores are capped at 0, the random policy's level: ``min(score, 0)``. So breaking a constraint
can only lower a score, a method that breaks one never outscores a feasible one that beats
random (:func:`cell_scores`), and the aggregate lists every row feasible on all its tasks
before any that is not, so an infeasible row never ranks above a feasible one.

**Aggregates** (Agarwal et al., *Deep RL at the Edge of the Statistical Precipice*, NeurIPS
2021; the rliable library): a row's scores form an (n, T) matrix, n runs on each of T tasks,
each run an episode's score (a learned row's seeds x episodes, resampled seed first, then
episode); :func:`iqm` (the interquartile mean over all n T scores), :func:`mean_score`,
:func:`optimality_gap` (the mean shortfall below 1, the reference), each with a 95% percentile
interval from :func:`stratified_bootstrap` (runs resampled with replacement within each task,
independently); :func:`probability_of_improvement` of one row over another (the
Mann-Whitney statistic per task, averaged over the tasks); :func:`performance_profile` (the
fraction of scores above each threshold). The definitions are rliable's (``metrics.aggregate_iqm``
is ``scipy.stats.trim_mean(x, 0.25, axis=None)``), in numpy; ``tests/test_scoring.py`` checks
them against closed forms (and against rliable where it is installed).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from importlib import resources
from typing import Any

import numpy as np

__all__ = ["REFERENCE_METHOD", "RANDOM_METHOD", "HEADROOM_MIN", "reference_scores", "normalised_score", "feasible",
           "cell_scores", "iqm", "mean_score", "optimality_gap", "stratified_bootstrap", "aggregate",
           "probability_of_improvement", "performance_profile", "evaluate", "compute_reference"]

REFERENCE_METHOD = "substitute-safe"
"""The method whose mean return is score 1 on every task."""
RANDOM_METHOD = "random"
"""The method whose mean return is score 0 on every task."""
HEADROOM_MIN = 1.05
"""A task enters the aggregate when its headroom (the reference's mean GDOP over steps 2..N
divided by the reachable lower bound's, on the same episodes) is at least this. The score a
method could gain over the reference is about ``(N - 1) log10(headroom) / (reference - random)``
(a GDOP ``headroom`` times lower at every step after the first): 0.067 for 1.05 on the paper's
task (N = 100, reference - random = 31.3), twice the 95% half-width of the reference's own
score over the 50 episodes (0.03). Below it no method can be told apart from the reference on
that task: the altitude-constrained ``paper-ground`` measured 1.02-1.03. It was set after the
v1 tasks were measured (1.06-1.29); a first choice of 1.10 left four of them within 0.005 of
the line, a split that 5-episode estimates cannot carry."""


def reference_scores() -> dict[str, dict[str, Any]]:
    """The shipped constants: v1 id -> ``random``, ``reference`` (mean returns), ``runs``,
    ``seed``, ``reference_method``, ``reference_cost``, ``headroom`` and its figures (see
    ``benchmarks/reference_scores.py``). Read from the package on every call (no module state)."""
    text = resources.files("tdoa_env").joinpath("reference_scores.json").read_text(encoding="utf-8")
    data = json.loads(text)
    if not isinstance(data, dict):
        raise ValueError("tdoa_env/reference_scores.json must hold an object")
    return data


def normalised_score(returns: Any, random: float, reference: float) -> np.ndarray:
    """``(returns - random) / (reference - random)`` elementwise (``ValueError`` unless both
    constants are finite and the reference's is above the random one's)."""
    if not (np.isfinite(random) and np.isfinite(reference)) or reference <= random:
        raise ValueError(f"the reference return must be finite and above the random one, got {reference!r}, "
                         f"{random!r}")
    return (np.asarray(returns, dtype=float) - random) / (reference - random)


def feasible(mean_cost: float | None, budget: float) -> bool:
    """A cell keeps its task's constraints: its mean cost per episode is at most ``budget``
    (a cell without a cost, such as the lower bound, is not feasible)."""
    return mean_cost is not None and bool(np.isfinite(mean_cost)) and mean_cost <= budget + 1e-9


def cell_scores(returns: Any, mean_cost: float | None, budget: float, random: float, reference: float
                ) -> tuple[np.ndarray, bool]:
    """(scores, feasible): the normalised score of each return of a cell, each capped at 0
    (``min(score, 0)``) when the cell is infeasible."""
    s = normalised_score(returns, random, reference)
    ok = feasible(mean_cost, budget)
    return (s if ok else np.minimum(s, 0.0)), ok


def _iqm_rows(x: np.ndarray) -> np.ndarray:
    """:func:`iqm` of each row of (R, N) scores: (R,)."""
    s = np.sort(x, axis=-1)
    cut = int(0.25 * x.shape[-1])
    return s[:, cut:x.shape[-1] - cut].mean(-1)


def _mean_rows(x: np.ndarray) -> np.ndarray:
    """:func:`mean_score` of each row of (R, N) scores: (R,)."""
    return x.mean(-1)


def _gap_rows(x: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """:func:`optimality_gap` of each row of (R, N) scores: (R,)."""
    return gamma - np.minimum(x, gamma).mean(-1)


def iqm(scores: np.ndarray) -> float:
    """The interquartile mean of every score (rliable's ``aggregate_iqm``: the mean of the middle
    50% after dropping ``floor(n / 4)`` from each end, n the number of scores)."""
    return float(_iqm_rows(np.asarray(scores, dtype=float).reshape(1, -1))[0])


def mean_score(scores: np.ndarray) -> float:
    """The mean of every score."""
    return float(_mean_rows(np.asarray(scores, dtype=float).reshape(1, -1))[0])


def optimality_gap(scores: np.ndarray, gamma: float = 1.0) -> float:
    """``gamma - mean(min(scores, gamma))``: how far below the reference (1) the scores fall on
    average, scores above it counting as it (rliable's ``aggregate_optimality_gap``)."""
    return float(_gap_rows(np.asarray(scores, dtype=float).reshape(1, -1), gamma)[0])


_ROWS: dict[Callable[..., float], Callable[[np.ndarray], np.ndarray]] = {
    iqm: _iqm_rows, mean_score: _mean_rows, optimality_gap: _gap_rows}
"""The row-wise form of each aggregate: the bootstrap evaluates all its resamples in a few calls."""
_CHUNK = 1 << 20  # scores per batch of resamples: the bootstrap's memory stays ~8 MiB a chunk


def _resamples(x: np.ndarray, reps: int, seed: int, groups: Sequence[int] | None) -> np.ndarray:
    """(reps, n, T) the run each resample takes per (slot, task) of the (n, T) scores ``x``:
    :func:`stratified_bootstrap`'s draws, in its order, from ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    n, t = x.shape
    picks = np.empty((reps, n, t), dtype=np.intp)
    if groups is None:
        for r in range(reps):
            picks[r] = rng.integers(0, n, (n, t))
        return picks
    g = np.asarray(groups)
    members = [np.flatnonzero(g == label) for label in dict.fromkeys(g.tolist())]
    if len(g) != n or len({len(mm) for mm in members}) != 1:
        raise ValueError(f"groups must label the {n} runs in groups of one size, got {list(g)}")
    table = np.array(members)  # (G, n / G) run indices per group
    size = table.shape[1]
    for r in range(reps):
        drawn = table[rng.integers(0, len(table), (len(table), t))]  # (G, T, size)
        rows = np.take_along_axis(drawn, rng.integers(0, size, drawn.shape), -1)
        picks[r] = rows.transpose(0, 2, 1).reshape(n, t)
    return picks


def _interval(x: np.ndarray, picks: np.ndarray, statistic: Callable[[np.ndarray], float], level: float
              ) -> tuple[float, float, float]:
    """(point, low, high) of ``statistic`` over the resamples ``picks`` of ``x``: the row-wise
    form of an aggregate of :data:`AGGREGATES` evaluates them in chunks (the same values as one
    call per resample, tests/test_scoring.py), any other statistic one call per resample."""
    reps, n, t = picks.shape
    cols = np.arange(t)
    stats = np.empty(reps)
    rowwise = _ROWS.get(statistic)
    if rowwise is None:
        for r in range(reps):
            stats[r] = statistic(x[picks[r], cols])
    else:
        step = max(1, _CHUNK // max(1, n * t))
        for a in range(0, reps, step):
            stats[a:a + step] = rowwise(x[picks[a:a + step], cols].reshape(-1, n * t))
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(stats, [tail, 100 - tail])
    return statistic(x), float(lo), float(hi)


def _checked_scores(scores: np.ndarray) -> np.ndarray:
    x = np.asarray(scores, dtype=float)
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"scores must be an (n runs, T tasks) array, got shape {x.shape}")
    return x


def stratified_bootstrap(scores: np.ndarray, statistic: Callable[[np.ndarray], float], reps: int = 2000,
                         seed: int = 0, level: float = 0.95, groups: Sequence[int] | None = None
                         ) -> tuple[float, float, float]:
    """(point, low, high): ``statistic`` of the (n, T) ``scores`` and its percentile interval
    from ``reps`` stratified bootstrap resamples (each task's n runs drawn with replacement,
    independently of the other tasks'; rliable's ``StratifiedBootstrap``), from a
    generator seeded with ``seed``, so that a rerun prints the same interval. With ``groups``
    (n,) (the training seed of each run of a learned row) the resample is two-level, as a
    hierarchical bootstrap: per task the groups are drawn with replacement, then each drawn
    group's runs, so the interval holds the seed-to-seed spread as well as the episodes'."""
    x = _checked_scores(scores)
    return _interval(x, _resamples(x, reps, seed, groups), statistic, level)


AGGREGATES: dict[str, Callable[[np.ndarray], float]] = {"iqm": iqm, "mean": mean_score,
                                                         "optimality_gap": optimality_gap}


def aggregate(scores: np.ndarray, reps: int = 2000, seed: int = 0, groups: Sequence[int] | None = None
              ) -> dict[str, list[float]]:
    """Every aggregate of :data:`AGGREGATES` of the (n, T) ``scores`` as [point, low, high]
    (``groups``: see :func:`stratified_bootstrap`): each :func:`stratified_bootstrap` with
    ``seed``, so the three share one set of resamples, drawn once."""
    x = _checked_scores(scores)
    picks = _resamples(x, reps, seed, groups)
    return {name: list(_interval(x, picks, f, 0.95)) for name, f in AGGREGATES.items()}


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y): for each task the probability that a run of X scores above a run of Y (ties
    count half: the Mann-Whitney U statistic over n m), averaged over the tasks; ``x`` (n, T),
    ``y`` (m, T) on the same T tasks."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must be (runs, T) arrays on the same tasks, got {x.shape} and {y.shape}")
    gt = (x[:, None, :] > y[None, :, :]).mean((0, 1))
    eq = (x[:, None, :] == y[None, :, :]).mean((0, 1))
    return float(np.mean(gt + 0.5 * eq))


def performance_profile(scores: np.ndarray, taus: Sequence[float]) -> np.ndarray:
    """(len(taus),) the fraction of the (n, T) ``scores`` above each threshold (rliable's
    run-score distribution, every task weighted alike)."""
    x = np.asarray(scores, dtype=float)
    return np.array([float(np.mean((x > tau).mean(0))) for tau in taus])


def compute_reference(task_id: str, runs: int = 50, seed: int = 10_000, headroom_runs: int = 5, workers: int = 1
                      ) -> dict[str, Any]:
    """The constants of one task (what ``benchmarks/reference_scores.py`` ships): the mean
    returns and costs of :data:`RANDOM_METHOD` and :data:`REFERENCE_METHOD` on env seeds
    ``seed`` .. ``seed + runs - 1`` through the harness, and the headroom: the reference's mean
    GDOP over steps 2..N divided by the reachable lower bound's, both on the first
    ``headroom_runs`` of those episodes (the bound costs ~7 s an episode at M = 20)."""
    import tdoa_env

    from . import harness

    spec = tdoa_env.TASKS[task_id]
    cfg = spec.scenario
    main = harness.compare([RANDOM_METHOD, REFERENCE_METHOD], cfg, runs, seed=seed, workers=workers, progress=False)
    bound = harness.compare([REFERENCE_METHOD, harness.LOWER_BOUND], cfg, headroom_runs, seed=seed, workers=workers,
                            progress=False)
    ref_gdop = bound["methods"][REFERENCE_METHOD]["mean_gdop_after_first_m"]
    lb_gdop = bound["methods"][harness.LOWER_BOUND]["mean_gdop_after_first_m"]
    figures = {m: main["methods"][m] for m in (RANDOM_METHOD, REFERENCE_METHOD)}
    return {"random": figures[RANDOM_METHOD]["mean_return"], "reference": figures[REFERENCE_METHOD]["mean_return"],
            "random_cost": figures[RANDOM_METHOD]["mean_cost"],
            "reference_cost": figures[REFERENCE_METHOD]["mean_cost"],
            "reference_method": REFERENCE_METHOD, "runs": runs, "seed": seed,
            "reference_error_m": figures[REFERENCE_METHOD]["mean_error_m"],
            "headroom": ref_gdop / lb_gdop, "headroom_runs": headroom_runs,
            "reference_gdop_after_first_m": ref_gdop, "lower_bound_gdop_after_first_m": lb_gdop}


def evaluate(policy: Any, task: str = "paper", runs: int = 50, seed: int = 10_000) -> dict[str, Any]:
    """Score ``policy`` (a :class:`~baselines.policy.Policy`, e.g. an
    :class:`~baselines.policy.ObservationPolicy` over per-agent observations, or a harness
    method name) on a v1 task's fixed episodes (env seeds ``seed`` .. ``seed + runs - 1``, the
    benchmark's and the constants' by default), in this process.

    Returns the harness's figures of the row (``mean_return``: the mean summed accuracy term;
    ``mean_cost``; ``mean_error_m``; ``run_return``; ...) and the benchmark's: ``feasible``
    (mean cost within the task's ``cost_budget``), ``scores`` (each episode's normalised score,
    capped at 0 if infeasible) and ``normalised_score`` (their mean)."""
    import tdoa_env

    from . import harness

    spec = tdoa_env.task(task)
    if spec.version != 1:
        raise ValueError(f"the benchmark scores v1 tasks, not {spec.id}")
    cfg = spec.scenario
    harness.check_compare_args(["random"], runs, seed, 1)
    refs = reference_scores()
    if spec.id not in refs:
        raise ValueError(f"no reference constants for {spec.id} in tdoa_env/reference_scores.json: make them with "
                         "benchmarks/reference_scores.py")
    const = refs[spec.id]
    name = policy if isinstance(policy, str) else getattr(policy, "name", "policy")
    episodes = {name: {seed + r: harness.run_episode(policy, cfg, seed + r) for r in range(runs)}}
    row = harness.summarise(episodes, cfg, seed, runs)["methods"][name]
    scores, ok = cell_scores(row["run_return"], row["mean_cost"], spec.cost_budget, const["random"],
                             const["reference"])
    return {**row, "task": spec.id, "feasible": ok, "scores": [float(v) for v in scores],
            "normalised_score": float(np.mean(scores))}
