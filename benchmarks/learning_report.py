"""docs/learning.md's table and docs/learning_curves.png, from training runs and their evaluations.

    python benchmarks/learning_report.py --runs runs/learning --results results/learning \\
        [--reference results/learning/reference] [--plot docs/learning_curves.png]

Each ``--results`` sub-folder is one ``tdoa-swarm evaluate --out`` of a model (its results.json
names the model); ``--reference`` one ``tdoa-swarm compare`` of the planner and baselines on
the same seeds. The training wall time is the last row of each run's eval.csv (evaluations
excluded), plus the ``init_from`` source run's for a fine-tuned model. The plot shows the
validation error (``eval.csv``) against training wall time, the mean over seeds with a
min-max band where a setup has several.
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path

import numpy as np


def _eval_csv(run: Path) -> np.ndarray | None:
    path = run / "eval.csv"
    if not path.is_file():
        return None
    rows = [line.split(",") for line in path.read_text().splitlines()[1:] if line]
    return np.array([[float(v) for v in r] for r in rows]) if rows else None


def _wall(run: Path) -> float:
    """Training wall time of a run (s, evaluations excluded), plus its ``init_from`` source's:
    a fine-tuned model's time includes the imitation that started it."""
    ev = _eval_csv(run)
    wall = float(ev[-1, 0]) if ev is not None else float("nan")
    config = run / "config.json"
    if config.is_file():
        source = json.loads(config.read_text()).get("init_from")
        if source:
            wall += _wall(Path(source).parent)
    return wall


def _setup(name: str) -> str:
    return re.sub(r"-seed\d+", "", name)


def _ms_format(rows: list[dict]) -> str:
    """Decision times in ms: two significant digits below 10 ms, whole ms above."""
    return ".2g" if max(r["dec"] or 0 for r in rows) < 0.01 else ".0f"


def table(results: Path, reference: Path | None, runs: Path) -> str:
    lines = ["| policy | seeds | mean fix error (km) | mean GDOP 2..N (km) | median GDOP 2..N (km) | "
             "median decision (ms) | training wall time (min) | timesteps |", "|---|---|---|---|---|---|---|---|"]
    rows: dict[str, list[dict]] = defaultdict(list)
    paper = json.loads((reference / "results.json").read_text())["scenario"] if reference is not None else None
    for res in sorted(results.glob("*/results.json")):
        if reference is not None and res.parent == reference:
            continue
        data = json.loads(res.read_text())
        if paper is not None and data["scenario"] != paper:
            continue  # another scenario (the swarm-size table's)
        for name, e in data["methods"].items():
            run = runs / name.removesuffix("-best")
            meta = json.loads((run / "model.tdoa.json").read_text()) if (run / "model.tdoa.json").is_file() else {}
            wall = _wall(run)
            rows[_setup(name)].append({"err": e["mean_error_m"], "gd": e.get("mean_gdop_after_first_m"),
                                       "gdm": e.get("median_gdop_after_first_m"), "dec": e["median_decision_s"],
                                       "wall": wall, "steps": meta.get("timesteps")})
    if reference is not None and (reference / "results.json").is_file():
        for name, e in json.loads((reference / "results.json").read_text())["methods"].items():
            if e.get("mean_error_m") is None and name != "lower-bound":
                continue
            rows[name].append({"err": e.get("mean_error_m"), "gd": e.get("mean_gdop_after_first_m"),
                               "gdm": e.get("median_gdop_after_first_m"), "dec": e.get("median_decision_s"),
                               "wall": None, "steps": None})

    def cell(vals: list, scale: float, fmt: str) -> str:
        v = [x * scale for x in vals if x is not None and np.isfinite(x)]
        if not v:
            return "n/a"
        if len(v) == 1:
            return format(v[0], fmt)
        return f"{format(np.mean(v), fmt)} ({format(min(v), fmt)}-{format(max(v), fmt)})"

    for setup, rs in sorted(rows.items(), key=lambda kv: np.mean([r["err"] or np.inf for r in kv[1]])):
        lines.append(f"| {setup} | {len(rs)} | {cell([r['err'] for r in rs], 1e-3, '.3f')} | "
                     f"{cell([r['gd'] for r in rs], 1e-3, '.3f')} | {cell([r['gdm'] for r in rs], 1e-3, '.3f')} | "
                     f"{cell([r['dec'] for r in rs], 1e3, _ms_format(rs))} | "
                     f"{cell([r['wall'] for r in rs], 1 / 60, '.1f')} | "
                     f"{cell([r['steps'] for r in rs], 1, ',.0f')} |")
    return "\n".join(lines)


def size_table(results: Path, baseline: str = "greedy-gradient") -> str:
    """One row per evaluation of a model with ``baseline`` beside it on another swarm size."""
    lines = [f"| M | model | its mean fix error (km) | {baseline} (km) | ratio | mean GDOP 2..N ratio |",
             "|---|---|---|---|---|---|"]
    found = []
    for res in results.glob("*/results.json"):
        data = json.loads(res.read_text())
        methods = data["methods"]
        if baseline not in methods or len(methods) != 2:
            continue
        (name,) = [m for m in methods if m != baseline]
        e, g = methods[name], methods[baseline]
        found.append((data["scenario"]["n_uavs"], name, e, g))
    for m, name, e, g in sorted(found, key=lambda r: r[0]):
        lines.append(f"| {m} | {name} | {e['mean_error_m'] / 1e3:.3f} | {g['mean_error_m'] / 1e3:.3f} | "
                     f"{e['mean_error_m'] / g['mean_error_m']:.2f} | "
                     f"{e['mean_gdop_after_first_m'] / g['mean_gdop_after_first_m']:.2f} |")
    return "\n".join(lines)


def plot(runs: Path, path: Path, reference: dict[str, float]) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    groups: dict[str, list[np.ndarray]] = defaultdict(list)
    for run in sorted(p for p in runs.iterdir() if p.is_dir()):
        ev = _eval_csv(run)
        if ev is not None and len(ev) > 1:
            ev = ev.copy()
            ev[:, 0] += _wall(run) - ev[-1, 0]  # a fine-tuning starts when its imitation ended
            groups[_setup(run.name)].append(ev)
    fig = Figure(figsize=(8, 5), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for setup, evs in groups.items():
        n = min(len(e) for e in evs)
        wall = np.mean([e[:n, 0] for e in evs], 0) / 60
        err = np.array([e[:n, 2] for e in evs]) / 1e3
        (line,) = ax.plot(wall, err.mean(0), marker=".", label=f"{setup} ({len(evs)} seed{'s' * (len(evs) > 1)})")
        if len(evs) > 1:
            ax.fill_between(wall, err.min(0), err.max(0), color=line.get_color(), alpha=0.2)
    for i, (name, value) in enumerate(reference.items()):
        ax.axhline(value / 1e3, ls="--", lw=1, color="grey")
        ax.annotate(f"{name} (expert)", (0.99, value / 1e3), xycoords=("axes fraction", "data"), fontsize=7,
                    ha="right", va="bottom" if i % 2 else "top", color="grey")
    ax.set_yscale("log")
    ax.set_ylim(0.4, 2.0)
    ax.set_yticks([0.4, 0.5, 0.6, 0.8, 1.0, 1.5, 2.0], ["0.4", "0.5", "0.6", "0.8", "1.0", "1.5", "2.0"])
    ax.set_xlabel("training wall time (min, one core, the other busy; evaluations excluded; "
                  "a fine-tuning starts after its imitation)", fontsize=8)
    ax.set_ylabel("validation mean fix error (km, 10 episodes, log scale)")
    ax.set_title("quality against wall-clock time")
    ax.legend(fontsize=7)
    fig.savefig(path, bbox_inches="tight")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=Path("runs/learning"))
    parser.add_argument("--results", type=Path, default=Path("results/learning"))
    parser.add_argument("--reference", type=Path, default=None)
    parser.add_argument("--plot", type=Path, default=None)
    parser.add_argument("--validation-reference", default="",
                        help="name=metres,... horizontal lines on the plot (the experts on the validation seeds)")
    args = parser.parse_args()
    print(table(args.results, args.reference, args.runs))
    print("\n" + size_table(args.results))
    if args.plot is not None:
        ref = {k: float(v) for k, v in (kv.split("=") for kv in args.validation_reference.split(",") if kv)}
        plot(args.runs, args.plot, ref)
        print(f"\nwrote {args.plot}")


if __name__ == "__main__":
    main()
