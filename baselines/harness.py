"""One evaluation harness for every policy: the same seeded episodes, the same metrics.

Every method runs episode r of a comparison with env seed ``seed + r`` (so every method flies
from the same start, against the same noise draws as far as their decisions allow) and a policy
generator seeded from ``(seed + r, 1)``. Runs go to worker processes; results are one JSON
schema for the planner, the baselines and trained agents alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tdoa_env import ScenarioConfig

from .backends import check_backend, ray_map, ray_session
from .methods import (
    _COST_HINT,
    DEFAULT_METHODS,
    LOWER_BOUND,
    METHOD_DESCRIPTIONS,
    METHODS,
    PY_PREFIX,
    Method,
    MethodLike,
    _loaders,
    _py_policy,
    check_compare_args,
    check_methods,
    make_policy,
    method_name,
)
from .pool import _die_with_parent, _progress, _start_watchdog, _stop, worker_pool
from .report import OUTPUT_NAMES, markdown_table, plots_notice, table_rows, write_outputs
from .rollout import VIOLATION_KEYS, _task, lower_bound_episode, run_episode
from .summary import summarise

__all__ = ["Method", "MethodLike", "method_name", "METHODS", "METHOD_DESCRIPTIONS", "DEFAULT_METHODS", "LOWER_BOUND",
           "PY_PREFIX", "VIOLATION_KEYS",
           "OUTPUT_NAMES", "make_policy", "check_methods", "run_episode", "lower_bound_episode", "check_compare_args",
           "compare", "summarise", "table_rows", "markdown_table", "plots_notice", "write_outputs", "worker_pool",
           "_die_with_parent", "_start_watchdog", "_loaders", "_py_policy"]


def compare(
    methods: Sequence[MethodLike],
    cfg: ScenarioConfig,
    runs: int,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    backend: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """Run every method on episodes seed .. seed + runs - 1 and summarise (see :func:`summarise`).
    A method is a name or a :class:`Method` (a label and a policy factory: how a trained model
    is handed over); the summary's rows are keyed by the methods' names.

    ``backend`` (:mod:`baselines.backends`): ``"local"`` (this process, or ``workers``
    processes) or ``"ray"`` (Ray tasks: a local Ray of ``workers`` CPUs, or the cluster at
    ``address``); every backend gives the same results for the same seeds, decision times aside."""
    check_compare_args(methods, runs, seed, workers, cfg=cfg)
    check_backend(backend, address)
    tasks = [(m, cfg, seed + r, r == 0) for m in methods for r in range(runs)]
    # Longest first (the order does not change any result): the pool's last tasks are then
    # short, and the workers finish together.
    tasks.sort(key=lambda t: -(t[0].cost if isinstance(t[0], Method) else _COST_HINT.get(t[0], 1)))
    episodes: dict[str, dict[int, dict[str, Any]]] = {method_name(m): {} for m in methods}
    bar = _progress(len(tasks), progress)
    if backend == "ray":
        with ray_session(address, workers) as ray:
            for m, s, ep in ray_map(ray, _task, tasks):
                episodes[m][s] = ep
                bar(1)
    elif workers <= 1:
        for t in tasks:
            m, s, ep = _task(t)
            episodes[m][s] = ep
            bar(1)
    else:
        with worker_pool(workers) as pool:
            try:
                for m, s, ep in pool.map(_task, tasks, chunksize=1):
                    episodes[m][s] = ep
                    bar(1)
            except BaseException:  # Ctrl-C, a failed task: do not wait for the queued episodes
                _stop(pool)
                raise
    bar(0, close=True)
    return summarise(episodes, cfg, seed, runs)
