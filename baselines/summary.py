"""The statistics of a comparison's episodes: one summary per method, every number finite or null."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from tdoa_env import ScenarioConfig

from .methods import LOWER_BOUND
from .rollout import VIOLATION_KEYS

__all__ = ["summarise"]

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
    ``info["cost"]``, the same way), ``mean_set_size`` (the receivers that measured, per step;
    ``n_select`` unless ``n_select_max`` lets it grow; null for the lower bound), ``mean_v_error_m``,
    ``median_v_error_m``, ``per_step_h_error_m``,
    and ``violations_per_run``: per constraint (``comm``, ``separation``, ``no_fly``) the UAV-steps
    in violation, summed over each run's steps and averaged over runs (a UAV out of
    communication for 3 steps counts 3). With several emitters the errors and GDOPs are the
    means over emitters per step (a step counts only where every emitter has a fix), and
    ``per_emitter`` gives each emitter's own (:func:`_per_emitter`). The lower bound has GDOP only.
    Every number is finite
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
        size = np.array([eps[s].get("set_size", nan) for s in order])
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
                "mean_set_size": _mean(size),
                "violations_per_run": {key.removeprefix("violations_"): _mean(
                    np.array([np.sum(eps[s].get(key, np.nan)) for s in order])) for key in VIOLATION_KEYS},
            }
        if "emitter_gdop" in eps[order[0]]:  # several emitters: the same statistics per emitter
            entry["per_emitter"] = _per_emitter(eps, order, m == LOWER_BOUND)  # type: ignore[assignment]
        out["methods"][m] = entry
        first = eps[order[0]]
        if "uav_pos" in first:
            trajectories[m] = {k: first[k] for k in ("uav_pos", "emitter", "selected", "support") if k in first}
    out["_trajectories"] = trajectories
    return out


def _per_emitter(eps: dict[int, dict[str, Any]], order: list[int], bound: bool) -> list[dict[str, Any]]:
    """Per emitter: its mean and median fix error, mean track error, mean GDOP over steps 2..N
    (m), and its missing fixes (None for the lower ``bound``), over all steps and runs (as the
    team-wide statistics)."""
    err = np.array([eps[s]["emitter_error"] for s in order])  # (R, T, K)
    trk = np.array([eps[s]["emitter_track_error"] for s in order])
    gd = np.array([eps[s]["emitter_gdop"] for s in order])
    return [{"mean_error_m": _mean(err[..., e]), "median_error_m": _median(err[..., e]),
             "mean_track_error_m": _mean(trk[..., e]), "mean_gdop_m": _mean(gd[..., e]),
             "mean_gdop_after_first_m": _mean(gd[:, 1:, e]),
             "missing_fixes": None if bound else int(np.isnan(err[..., e]).sum())} for e in range(err.shape[-1])]


def _listing(x: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in np.asarray(x, dtype=float)]
