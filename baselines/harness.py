"""One evaluation harness for every policy: the same seeded episodes, the same metrics.

Every method runs episode r of a comparison with env seed ``seed + r`` (so every method flies
from the same start, against the same noise draws as far as their decisions allow) and a policy
generator seeded from ``(seed + r, 1)``. Runs go to worker processes; results are one JSON
schema for the planner, the baselines and trained agents alike.
"""

from __future__ import annotations

import ctypes
import functools
import json
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import suppress
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from tdoa_env import ScenarioConfig, TdoaSwarmEnv, unknown_name
from tdoa_env.envs import PLOTS_INSTALL, has_matplotlib

from .backends import check_backend, ray_map, ray_session
from .checks import check_int
from .fileio import replaced_folder
from .heuristics import AltitudeSpreadHeuristic, HoldPolicy, RandomPolicy
from .planner import PRESETS, GreedyGradientPlanner, ScreeningPlanner, SubstitutePlanner, reachable_lower_bound
from .policy import Policy
from .shield import Shielded

__all__ = ["METHODS", "METHOD_DESCRIPTIONS", "make_policy", "run_episode", "lower_bound_episode", "check_compare_args",
           "compare", "summarise", "write_outputs", "worker_pool"]

LOWER_BOUND = "lower-bound"
VIOLATION_KEYS = ("violations_comm", "violations_separation", "violations_no_fly")
"""Per-step constraint counts of :func:`run_episode` (the env's infos of the same names)."""


def _screening() -> ScreeningPlanner:
    return ScreeningPlanner("default")


def _screening_paper() -> ScreeningPlanner:
    return ScreeningPlanner("paper", name="screening-paper")


def _fixed_optimised() -> ScreeningPlanner:
    return ScreeningPlanner(config=replace(PRESETS["default"], reselect=False))


def _fixed_altitude() -> ScreeningPlanner:
    return ScreeningPlanner(config=replace(PRESETS["default"], reselect=False, altitude_only=True))


def _screening_plus() -> ScreeningPlanner:
    return ScreeningPlanner(config=replace(PRESETS["default"], move_non_members=True))


def _classic() -> ScreeningPlanner:
    return ScreeningPlanner(config=replace(PRESETS["default"], optimizer="pso"))


def _safe(factory: Callable[[], Any]) -> Callable[[], Shielded]:
    return lambda: Shielded(factory())


METHODS: dict[str, Callable[[], Any] | None] = {
    "screening": _screening,
    "screening+": _screening_plus,
    "fixed": lambda: HoldPolicy("fixed"),
    "fixed-optimised": _fixed_optimised,
    "reselect": lambda: HoldPolicy("best"),
    "classic-pso": _classic,
    "greedy-gradient": GreedyGradientPlanner,
    "substitute": SubstitutePlanner,
    "random": RandomPolicy,
    LOWER_BOUND: None,
    "altitude-spread": AltitudeSpreadHeuristic,
    "fixed-altitude": _fixed_altitude,
    "screening-paper": _screening_paper,
    "greedy-gradient-safe": _safe(GreedyGradientPlanner),
    "substitute-safe": _safe(SubstitutePlanner),
    "screening+-safe": _safe(_screening_plus),
}
"""Method name -> policy factory (``lower-bound`` is computed, not flown). A name ``model:PATH``
loads a trained stable-baselines3 model through the ``tdoa_swarm.policies`` entry point."""

METHOD_DESCRIPTIONS: dict[str, str] = {
    "screening": "the paper's planner: screening of the sets + improved PSO of the members' motion (real-time preset)",
    "screening+": "screening, and the non-members fly as ready substitutes (the substitute rule)",
    "fixed": "the best set at the start, kept all mission; nobody moves (the paper's 'selected UAVs')",
    "fixed-optimised": "the start's set kept all mission, its trajectory optimised by the improved PSO",
    "reselect": "the best set at the estimate every step; nobody moves",
    "classic-pso": "screening with the classic PSO instead of the improved one",
    "greedy-gradient": "the set's members step down the GDOP gradient at full speed; non-members hold",
    "substitute": "greedy-gradient, and every non-member steps down the GDOP of the best set it could join",
    "random": "uniform random motion commands, the best set every step",
    LOWER_BOUND: "not a policy: the best GDOP of any 4 UAVs in the sets they can reach (a bound on GDOP)",
    "altitude-spread": "every UAV flies at the estimate; the set's members spread their altitudes over [z_min, z_max]",
    "fixed-altitude": "the start's set kept, only its members' climb commands optimised by the improved PSO",
    "screening-paper": "screening with the paper's own PSO settings (~110 min per decision here)",
    "greedy-gradient-safe": "greedy-gradient through the safety shield: relays keep the network, and no command "
                            "leaves the separation or enters a no-fly zone (baselines.shield)",
    "substitute-safe": "substitute through the safety shield (the benchmark's reference: feasible and the most "
                       "accurate of the fast rules)",
    "screening+-safe": "screening+ through the safety shield",
}
"""One line per method of :data:`METHODS` (``tdoa-swarm compare --help`` lists them)."""

# Relative cost of one episode on the paper scenario (measured: classic-pso 23 s, lower-bound
# 21 s, screening 13 s, fixed-optimised 1.7 s, the rest under 0.3 s): the order tasks start in.
_COST_HINT = {"screening-paper": 1000, "classic-pso": 23, LOWER_BOUND: 21, "screening": 13, "screening+": 13,
              "screening+-safe": 13,
              "fixed-optimised": 2,
              "fixed-altitude": 2}

DEFAULT_METHODS = ("screening", "screening+", "fixed", "fixed-optimised", "reselect", "classic-pso", "greedy-gradient",
                   "substitute", "random", LOWER_BOUND)


def _loaders() -> dict[str, Any]:
    """Policy loaders for names ``PREFIX:ARGUMENT``, from the ``tdoa_swarm.policies`` entry points
    (this package's own: ``model`` -> ``agents.policy:load_model_policy``). A plugin mechanism, so
    that the harness runs policies of layers above it without importing them."""
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group="tdoa_swarm.policies")}


PY_PREFIX = "py"
"""``py:module:factory`` names a policy of the user's own: ``module.factory()`` returns a
:class:`~baselines.policy.Policy` (an :class:`~baselines.policy.ObservationPolicy`, a planner,
anything with name, selection, reset and act); importable in every worker process."""


def _py_policy(target: str) -> Policy:
    """The policy ``module.factory()`` of ``py:module:factory`` (``ValueError`` naming what fails)."""
    import importlib

    module, sep, factory = target.partition(":")
    if not sep or not module or not factory:
        raise ValueError(f"py: policies are named py:module:factory, got py:{target}")
    try:
        fn = getattr(importlib.import_module(module), factory)
    except Exception as exc:  # the user's module: any failure to import it is named, not a traceback
        raise ValueError(f"cannot load py:{target}: {type(exc).__name__}: {exc}") from None
    if not callable(fn):
        raise ValueError(f"py:{target} is not callable")
    try:
        policy = fn()
    except Exception as exc:  # the user's factory: its failure is named, not a traceback
        raise ValueError(f"py:{target}() failed: {type(exc).__name__}: {exc}") from exc
    if not isinstance(policy, Policy):
        raise ValueError(f"py:{target} returned {policy!r}, not a Policy (name, selection, reset, act)")
    return policy


def make_policy(method: str | Policy) -> Policy:
    """A fresh policy for a method name (see :data:`METHODS`; ``py:module:factory`` a policy of
    the user's own, :data:`PY_PREFIX`; ``PREFIX:ARGUMENT`` goes to the loader registered for
    PREFIX, e.g. ``model:PATH``), or ``method`` itself if it is a
    :class:`~baselines.policy.Policy`."""
    if not isinstance(method, str):
        if not isinstance(method, Policy):
            raise ValueError(f"method must be a name or a Policy (name, selection, reset, act), got {method!r}")
        return method
    prefix, sep, argument = method.partition(":")
    if sep and prefix == PY_PREFIX:
        return _py_policy(argument)
    loaders = _loaders() if sep else {}
    if prefix in loaders:
        return loaders[prefix].load()(argument)
    if method == LOWER_BOUND:
        raise ValueError("method 'lower-bound' is a bound, not a policy: compare runs it beside the policies")
    if method not in METHODS or METHODS[method] is None:
        raise ValueError(unknown_name("method", method, METHODS, " or model:PATH"))
    return METHODS[method]()  # type: ignore[misc]


def check_methods(methods: Sequence[str], cfg: ScenarioConfig | None = None) -> None:
    """``ValueError`` for an unknown method, a ``PREFIX:ARGUMENT`` with no loader registered,
    and (with ``cfg``) a loaded policy that refuses the scenario (its ``check(cfg)``, such as a
    trained model whose observation space does not fit): all before any episode runs."""
    if not methods:
        raise ValueError("methods must name at least one method")
    loaders = _loaders()
    for m in methods:
        prefix, sep, argument = m.partition(":")
        if sep and prefix == PY_PREFIX:
            _py_policy(argument)  # importable, and a Policy
        elif sep and m not in METHODS:
            if prefix not in loaders:
                raise ValueError(f"no policy loader for {prefix + ':'!r} (entry point group tdoa_swarm.policies; "
                                 "reinstall the package, e.g. pip install -e '.[rl]')")
            if prefix == "model" and not (Path(argument).is_file() or Path(argument).is_dir()):
                raise ValueError(f"model file not found: {argument}")
            if cfg is not None:
                policy = loaders[prefix].load()(argument)
                if callable(getattr(policy, "check", None)):
                    try:
                        policy.check(cfg)
                    except ValueError as exc:  # name the method: a benchmark checks several
                        raise ValueError(f"{m}: {exc}") from None
        elif m not in METHODS:
            raise ValueError(unknown_name("method", m, METHODS, " or model:PATH"))


def check_compare_args(methods: Sequence[str], runs: int, seed: int, workers: int, prefix: str = "",
                       cfg: ScenarioConfig | None = None) -> None:
    """Everything :func:`compare` needs of its arguments (``prefix="--"`` names the CLI flags);
    with ``cfg``, loaded policies are checked against the scenario too."""
    check_int(f"{prefix}runs", runs, 1)
    check_int(f"{prefix}seed", seed, 0)  # env seeds are seed .. seed + runs - 1: Gymnasium wants them >= 0
    check_int(f"{prefix}workers", workers, 1)
    check_methods(methods, cfg)


def run_episode(method: str | Policy, cfg: ScenarioConfig, seed: int, record: bool = False) -> dict[str, Any]:
    """Fly one episode of ``method`` (a name or a :class:`~baselines.policy.Policy`) with env
    seed ``seed``: every method through this one loop, ``policy.act(view)`` on what the swarm
    knows.

    Returns per-step arrays: ``error`` (fix error, m; NaN where no fix), ``track_error`` (m),
    ``gdop`` (m), ``decision_s``, the fix error's horizontal and vertical parts ``h_error`` and
    ``v_error`` (m; NaN where no fix), ``reward`` (the accuracy term, the v1 ids' team reward,
    ``reward="accuracy"`` of :func:`tdoa_env.envs.interface.rewards`), ``cost`` (the step's
    ``info["cost"]``), and the UAVs violating each constraint after the step,
    ``violations_comm``, ``violations_separation``, ``violations_no_fly`` (counts); with
    ``record`` also ``uav_pos`` (T + 1, M, 3), ``emitter``
    (T + 1, 3), ``selected`` (T, k) for the trajectory plot.
    """
    policy = make_policy(method)
    env = TdoaSwarmEnv(cfg, selection=policy.selection, reward="accuracy")
    obs, info = env.reset(seed=seed)
    policy.reset(cfg, env.subset_table, np.random.default_rng([seed, 1]))
    n = cfg.n_steps
    out = {key: np.empty(n) for key in ("error", "track_error", "gdop", "decision_s", "h_error", "v_error", "reward",
                                        "cost") + VIOLATION_KEYS}
    pos, emitter, selected = [env.swarm_view().uav_pos[0]], [info["emitter_true"]], []
    for t in range(n):
        t0 = time.perf_counter()
        action = policy.act(env.swarm_view())[0]
        out["decision_s"][t] = time.perf_counter() - t0
        obs, reward, _, _, info = env.step(action)
        out["reward"][t] = reward
        out["cost"][t] = info["cost"]
        err = info["fix_error_m"]
        out["error"][t] = err if math.isfinite(err) else np.nan
        miss = info["fix"] - info["emitter_true"]
        out["h_error"][t] = math.hypot(miss[0], miss[1]) if math.isfinite(err) else np.nan
        out["v_error"][t] = abs(miss[2]) if math.isfinite(err) else np.nan
        out["track_error"][t] = info["track_error_m"]
        out["gdop"][t] = info["gdop"]
        for key in VIOLATION_KEYS:
            out[key][t] = info[key]
        if record:
            pos.append(env.swarm_view().uav_pos[0])
            emitter.append(info["emitter_true"])
            selected.append(info["selected"])
    if record:
        out.update(uav_pos=np.array(pos), emitter=np.array(emitter), selected=np.array(selected))
    return out


def lower_bound_episode(cfg: ScenarioConfig, seed: int) -> dict[str, Any]:
    """The per-step reachable-set bound for the start of episode ``seed`` (GDOP only, m).

    The emitter's path is the simulation's own (its motion does not depend on the UAVs):
    episode ``seed`` flown with zero actions, its ``emitter_true`` read step by step."""
    env = TdoaSwarmEnv(cfg)
    env.reset(seed=seed)
    start = env.swarm_view().uav_pos[0]
    hold = np.zeros((cfg.n_uavs, 3))
    emitter = [env.step(hold)[4]["emitter_true"] for _ in range(cfg.n_steps)]
    rng = np.random.default_rng([seed, 2])
    gd = np.array([reachable_lower_bound(cfg, start, e, t + 1, rng) for t, e in enumerate(emitter)])
    nan = np.full(cfg.n_steps, np.nan)
    return {"error": nan, "track_error": nan, "gdop": gd, "decision_s": nan, "h_error": nan, "v_error": nan,
            "reward": nan, "cost": nan} | {key: nan for key in VIOLATION_KEYS}


def _task(args: tuple[str, ScenarioConfig, int, bool]) -> tuple[str, int, dict[str, Any]]:
    method, cfg, seed, record = args
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    if method == LOWER_BOUND:
        return method, seed, lower_bound_episode(cfg, seed)
    return method, seed, run_episode(method, cfg, seed, record)


def compare(
    methods: Sequence[str],
    cfg: ScenarioConfig,
    runs: int,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    backend: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """Run every method on episodes seed .. seed + runs - 1 and summarise (see :func:`summarise`).

    ``backend`` (:mod:`baselines.backends`): ``"local"`` (this process, or ``workers``
    processes) or ``"ray"`` (Ray tasks: a local Ray of ``workers`` CPUs, or the cluster at
    ``address``); every backend gives the same results for the same seeds, decision times aside."""
    check_compare_args(methods, runs, seed, workers, cfg=cfg)
    check_backend(backend, address)
    tasks = [(m, cfg, seed + r, r == 0) for m in methods for r in range(runs)]
    # Longest first (the order does not change any result): the pool's last tasks are then
    # short, and the workers finish together.
    tasks.sort(key=lambda t: -_COST_HINT.get(t[0], 1))
    episodes: dict[str, dict[int, dict[str, Any]]] = {m: {} for m in methods}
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


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool whose workers die with this process, even when it is SIGKILLed (see
    :func:`_die_with_parent`)."""
    ctx = multiprocessing.get_context()
    # fork and spawn make the workers our children; forkserver's are the server's, which exits with us
    parent = os.getpid() if ctx.get_start_method() in ("fork", "spawn") else None
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_die_with_parent, initargs=(parent,))


def _die_with_parent(parent: int | None, interval: float = 0.5) -> None:
    """Worker initializer: ask Linux to SIGKILL this process when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``), falling back to a watchdog thread that polls ``os.getppid()``;
    exit at once when the parent is already gone (reparented before the request took hold)."""
    if parent is None:
        parent = os.getppid()
    try:
        if not sys.platform.startswith("linux"):
            raise OSError("prctl is Linux only")
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) != 0:  # 1 = PR_SET_PDEATHSIG
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    except (OSError, AttributeError):
        _start_watchdog(parent, interval)
    if os.getppid() != parent:
        os._exit(1)


def _start_watchdog(parent: int, interval: float) -> threading.Thread:
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(interval)
        os._exit(1)

    thread = threading.Thread(target=watch, name="die-with-parent", daemon=True)
    thread.start()
    return thread


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel the queued tasks and end the workers now (not after their running episodes)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # shutdown() forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with suppress(Exception):
            proc.terminate()


def _progress(total: int, enabled: bool) -> Callable[..., None]:
    if not enabled:
        return lambda n, close=False: None
    try:
        from tqdm import tqdm

        t = tqdm(total=total, desc="episodes", file=sys.stderr)

        def update(n: int, close: bool = False) -> None:
            t.update(n)
            if close:
                t.close()

        return update
    except ImportError:  # pragma: no cover
        done = [0]

        def update(n: int, close: bool = False) -> None:
            done[0] += n
            if n:
                print(f"episodes {done[0]}/{total}", file=sys.stderr)

        return update


def _mean(x: np.ndarray) -> float | None:
    """Mean over the finite entries (None when there are none)."""
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    return float(x[ok].mean()) if ok.any() else None


def _quantile(x: np.ndarray, q: float) -> float | None:
    """The q-quantile over the finite entries (None when there are none)."""
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    return float(np.quantile(x[ok], q)) if ok.any() else None


def _median(x: np.ndarray) -> float | None:
    return _quantile(x, 0.5)


def summarise(
    episodes: dict[str, dict[int, dict[str, Any]]], cfg: ScenarioConfig, seed: int, runs: int
) -> dict[str, Any]:
    """The results schema: per method ``mean_error_m`` (mean fix error over all steps and runs,
    steps without a fix excluded and counted in ``missing_fixes``), ``median_error_m``,
    ``mean_track_error_m``, ``mean_gdop_m`` and ``median_gdop_m`` (over the steps whose set was not
    degenerate; those are counted in ``degenerate_steps``), ``mean_gdop_after_first_m`` and
    ``median_gdop_after_first_m`` (the same over steps 2..N: step 1's GDOP is that of the random
    start, the UAVs one step of at most ``v_max dt`` from where they were drawn, and its mean,
    tens of km, would dominate the all-steps mean; these compare policies on what their
    decisions shape), ``median_decision_s``,
    ``mean_decision_s``, ``per_step_error_m``, ``per_step_track_error_m``, ``per_step_gdop_m``
    (means over runs of the finite values; null where none), ``run_mean_error_m`` (one per run),
    the horizontal and vertical parts of the fix error, ``mean_h_error_m``, ``median_h_error_m``,
    ``cep50_m`` and ``cep90_m`` (radii holding 50% and 90% of the horizontal errors, over all
    steps and runs with a fix: like the fix error's mean and median, they leave out the steps
    counted in ``missing_fixes``), ``mean_return`` and ``run_return`` (the episode's summed
    accuracy term, the return of the v1 ids (``reward="accuracy"``): its mean over runs and one
    per run; null for the lower bound), ``mean_cost`` and ``run_cost`` (the episode's summed
    ``info["cost"]``, the same way), ``mean_v_error_m``, ``median_v_error_m``, ``per_step_h_error_m``,
    and ``violations_per_run``: per constraint (``comm``, ``separation``, ``no_fly``) the UAV-steps
    in violation, summed over each run's steps and averaged over runs (a UAV out of
    communication for 3 steps counts 3). The lower bound has GDOP only. Every number is finite
    or null: the JSON is standard."""
    out: dict[str, Any] = {"scenario": cfg.to_dict(), "seed": seed, "runs": runs, "steps": cfg.n_steps,
                           "dt_s": cfg.dt, "methods": {}}
    trajectories: dict[str, Any] = {}
    for m, eps in episodes.items():
        order = sorted(eps)
        err = np.array([eps[s]["error"] for s in order])
        trk = np.array([eps[s]["track_error"] for s in order])
        gd = np.array([eps[s]["gdop"] for s in order])
        dec = np.array([eps[s]["decision_s"] for s in order])
        nan = np.full(err.shape[-1:], np.nan)
        herr = np.array([eps[s].get("h_error", nan) for s in order])
        verr = np.array([eps[s].get("v_error", nan) for s in order])
        ret = np.array([np.sum(eps[s].get("reward", nan)) for s in order])
        cost = np.array([np.sum(eps[s].get("cost", nan)) for s in order])
        with warnings.catch_warnings():  # nanmean of an all-NaN step (the lower bound's errors)
            warnings.simplefilter("ignore", RuntimeWarning)
            gd_finite = np.where(np.isfinite(gd), gd, np.nan)
            entry = {
                "mean_error_m": _mean(err),
                "median_error_m": _median(err),
                "mean_track_error_m": _mean(trk),
                "mean_gdop_m": _mean(gd),
                "median_gdop_m": _median(gd),
                "mean_gdop_after_first_m": _mean(gd[:, 1:]),
                "median_gdop_after_first_m": _median(gd[:, 1:]),
                "degenerate_steps": int(np.isinf(gd).sum()),
                "median_decision_s": _median(dec),
                "mean_decision_s": _mean(dec),
                "missing_fixes": int(np.isnan(err).sum()) if m != LOWER_BOUND else None,
                "mean_h_error_m": _mean(herr),
                "median_h_error_m": _median(herr),
                "cep50_m": _quantile(herr, 0.5),
                "cep90_m": _quantile(herr, 0.9),
                "mean_v_error_m": _mean(verr),
                "median_v_error_m": _median(verr),
                "per_step_error_m": _listing(np.nanmean(err, 0)),
                "per_step_h_error_m": _listing(np.nanmean(herr, 0)),
                "per_step_track_error_m": _listing(np.nanmean(trk, 0)),
                "per_step_gdop_m": _listing(np.nanmean(gd_finite, 0)),
                "run_mean_error_m": _listing(np.nanmean(err, 1)),
                "mean_return": _mean(ret),
                "run_return": _listing(ret),
                "mean_cost": _mean(cost),
                "run_cost": _listing(cost),
                "violations_per_run": {key.removeprefix("violations_"): _mean(
                    np.array([np.sum(eps[s].get(key, np.nan)) for s in order])) for key in VIOLATION_KEYS},
            }
        out["methods"][m] = entry
        first = eps[order[0]]
        if "uav_pos" in first:
            trajectories[m] = {k: first[k] for k in ("uav_pos", "emitter", "selected")}
    out["_trajectories"] = trajectories
    return out


def _listing(x: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in np.asarray(x, dtype=float)]


# ---------------------------------------------------------------------------- outputs
OUTPUT_NAMES = ("results.json", "results.csv", "results.md", "fig11_error_per_step.png",
                "fig11h_horizontal_error_per_step.png", "fig14_decision_time.png", "fig2_gdop_maps.png",
                "fig6_trajectories.png")
"""Every file :func:`write_outputs` may write: anything else in an output folder is the user's."""


def _json_safe(obj: Any) -> Any:
    """Non-finite floats (a scenario's disabled gate, say) as the strings "inf", "-inf", "nan"."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def table_rows(results: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per method: errors in km, decision time, ratios to fixed selection and the bound."""
    methods = results["methods"]
    fixed = methods.get("fixed", {}).get("mean_error_m")
    bound = methods.get(LOWER_BOUND, {}).get("mean_gdop_m")
    bound_2n = methods.get(LOWER_BOUND, {}).get("mean_gdop_after_first_m")
    rows = []
    for name, e in methods.items():
        def km(v: float | None) -> float | None:
            return None if v is None else v / 1e3

        rows.append({
            "method": name,
            "mean_error_km": km(e["mean_error_m"]),
            "median_error_km": km(e["median_error_m"]),
            "mean_track_error_km": km(e["mean_track_error_m"]),
            "mean_h_error_km": km(e.get("mean_h_error_m")),
            "cep50_km": km(e.get("cep50_m")),
            "cep90_km": km(e.get("cep90_m")),
            "mean_v_error_km": km(e.get("mean_v_error_m")),
            "mean_gdop_km": km(e["mean_gdop_m"]),
            "median_gdop_km": km(e.get("median_gdop_m")),
            "mean_gdop_2n_km": km(e.get("mean_gdop_after_first_m")),
            "median_gdop_2n_km": km(e.get("median_gdop_after_first_m")),
            "median_decision_s": e["median_decision_s"],
            "mean_return": e.get("mean_return"),
            "error_vs_fixed": _ratio(e["mean_error_m"], fixed),
            "gdop_vs_lower_bound": _ratio(e["mean_gdop_m"], bound),
            "gdop_2n_vs_lower_bound": _ratio(e.get("mean_gdop_after_first_m"), bound_2n),
            **{f"{key}_violations_per_run": e.get("violations_per_run", {}).get(key)
               for key in ("comm", "separation", "no_fly")},
        })
    return rows


def _ratio(a: float | None, b: float | None) -> float | None:
    """a / b, None where either is missing (or b is 0)."""
    return a / b if (a is not None and b) else None


def markdown_table(results: dict[str, Any]) -> str:
    cols = ["method", "mean_error_km", "median_error_km", "mean_track_error_km", "mean_h_error_km", "cep50_km",
            "cep90_km", "mean_v_error_km", "mean_gdop_km", "median_gdop_km", "mean_gdop_2n_km", "median_gdop_2n_km",
            "median_decision_s", "mean_return", "error_vs_fixed", "gdop_vs_lower_bound", "gdop_2n_vs_lower_bound",
            "comm_violations_per_run", "separation_violations_per_run", "no_fly_violations_per_run"]
    heads = ["method", "mean fix error (km)", "median fix error (km)", "mean track error (km)",
             "mean horizontal error (km)", "CEP50 (km)", "CEP90 (km)", "mean vertical error (km)", "mean GDOP (km)",
             "median GDOP (km)", "mean GDOP 2..N (km)", "median GDOP 2..N (km)", "median decision (s)",
             "mean return", "error / fixed", "GDOP / lower bound", "GDOP 2..N / bound", "comm viol. / run",
             "sep. viol. / run", "no-fly viol. / run"]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for r in table_rows(results):
        cells = []
        for c in cols:
            v = r[c]
            if v is None:
                cells.append("n/a")
            elif isinstance(v, str):
                cells.append(v)
            elif c == "median_decision_s":
                cells.append(f"{v:.2g}")
            elif c.endswith("_per_run") or c == "mean_return":
                cells.append(f"{v:.1f}")
            else:
                cells.append(f"{v:.3f}" if c.endswith("km") else f"{v:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plots_notice() -> str | None:
    """The one line the CLI prints when the plots are left out (no matplotlib), else None."""
    return None if has_matplotlib() else f"plots skipped: matplotlib is not installed ({PLOTS_INSTALL})"


def write_outputs(results: dict[str, Any], out: Path) -> list[Path]:
    """results.json, results.csv, results.md and the PNG plots in ``out``, all written into a
    temporary sibling folder that then replaces ``out`` in one step (:func:`fileio.replaced_folder`):
    whatever happens, ``out`` holds the old outputs or the new ones, never a mix. Files in ``out``
    that are not outputs (see :data:`OUTPUT_NAMES`) are kept. Without matplotlib (the core
    install) the plots are left out and the rest written (the CLI says so in one line)."""
    from . import plots

    trajectories = results.get("_trajectories", {})
    public = _json_safe({k: v for k, v in results.items() if not k.startswith("_")})
    rows = table_rows(results)
    cols = list(rows[0]) if rows else []
    csv = ",".join(cols) + "\n" + "".join(
        ",".join("" if r[c] is None else (f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c])) for c in cols) + "\n"
        for r in rows)
    files: dict[str, Callable[[], bytes]] = {
        "results.json": lambda: json.dumps(public, indent=1, allow_nan=False).encode(),
        "results.csv": csv.encode,
        "results.md": lambda: (markdown_table(results) + "\n").encode(),
    }
    cfg = ScenarioConfig.from_dict(results["scenario"])
    if has_matplotlib():
        for name, fig in plots.all_figures(results, trajectories, cfg).items():
            files[name] = functools.partial(plots.png_bytes, fig)
    assert set(files) <= set(OUTPUT_NAMES), set(files) - set(OUTPUT_NAMES)
    with replaced_folder(out, OUTPUT_NAMES) as tmp:
        for name, data in files.items():
            (tmp / name).write_bytes(data())
            os.chmod(tmp / name, 0o644)
    return [Path(out) / name for name in files]
