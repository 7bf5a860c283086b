"""The score table's statistics and outputs (benchmark v1): rows per (variant, row), the
variants' table, the aggregate over the tasks with headroom (IQM, mean and optimality gap with
stratified-bootstrap intervals, probability of improvement, as rliable computes them), and
``scores.md``, ``scores.csv``, ``scores.json`` and ``profiles.png`` from the cells."""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import tdoa_env
from baselines import scoring
from baselines.fileio import atomic_path, atomic_write
from tdoa_env.envs import has_matplotlib

from .benchmark_cells import VARIANT_NAMES, read_cells

__all__ = ["t_quantile", "score_table", "variant_table", "aggregate_table", "common_tasks", "markdown_scores",
           "markdown_variants", "markdown_aggregate", "plot_profiles", "write_tables"]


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
    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")  # one draw (bbox_inches="tight" makes two)
    for label, x in agg["matrices"].items():
        ax.plot(taus, scoring.performance_profile(x, taus), label=label)
    ax.set_xlabel("normalised score tau (random = 0, reference = 1)")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.set_title(f"performance profiles over {len(agg['tasks'])} tasks")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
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
