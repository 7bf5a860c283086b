"""docs/learning.md's generalisation tables, from ``tdoa-swarm evaluate`` outputs.

    python benchmarks/generalisation_report.py --results results/generalisation [--budget 1.0]

``--results`` holds one folder per scenario (``heldout-turning12``, ..., and any in-distribution
or training scenario), each holding one folder per ``evaluate --out`` or ``compare --out`` run
on the same seeds: the references' (``compare --methods greedy-gradient,substitute,...``) and one
per model, whose folder name labels its column (two runs may share a run name). Every method's mean
fix error is read from its ``results.json``. For each scenario the best feasible reference is
the reference (a harness method; any other name is a model's) with the lowest mean fix error
among those whose mean cost per episode (``info["cost"]`` summed) is within ``--budget`` (the
v1 tasks' 1.0). Each learned
row's ratio to it is printed with the learned row's own cost; a learned row over the budget is
marked. With ``--seeds``, model folders named ``LABEL-sN`` (optionally ``-safe`` after) are
grouped by ``LABEL``: the mean ratio over the seeds, with its range, and the largest cost. The
tables are Markdown, printed to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from baselines.harness import METHODS


def _read(scenario_dir: Path) -> tuple[dict[str, dict[str, Any]], int, int]:
    """Every method's entry of the scenario's results.json files, the runs and the seed (each
    file must agree on both: the same episodes)."""
    methods: dict[str, dict[str, Any]] = {}
    runs = seed = None
    for path in sorted(scenario_dir.glob("*/results.json")):
        data = json.loads(path.read_text())
        if runs is None:
            runs, seed = data["runs"], data["seed"]
        elif (data["runs"], data["seed"]) != (runs, seed):
            raise SystemExit(f"{path}: runs/seed {data['runs']}/{data['seed']} differ from {runs}/{seed} of the "
                             f"other evaluations of {scenario_dir.name}")
        for name, entry in data["methods"].items():
            model = name not in METHODS  # a model: its run's name, which two runs may share
            methods.setdefault(path.parent.name if model else name, entry | {"model": model})
    if runs is None or seed is None:
        raise SystemExit(f"{scenario_dir} holds no */results.json")
    return methods, runs, seed


def _km(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x / 1e3:.3f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--results", type=Path, required=True)
    p.add_argument("--budget", type=float, default=1.0, help="mean cost per episode a feasible method stays within")
    p.add_argument("--seeds", action="store_true", help="group LABEL-sN model folders over their seeds")
    args = p.parse_args()
    scenarios = sorted(d for d in args.results.iterdir() if d.is_dir())
    table: dict[str, dict[str, Any]] = {}
    header = ["scenario", "runs", "best feasible reference", "its error (km)"]
    learned: list[str] = []
    for d in scenarios:
        methods, runs, seed = _read(d)
        refs = {n: e for n, e in methods.items() if not e["model"] and n != "lower-bound"}
        feasible = {n: e for n, e in refs.items() if (e.get("mean_cost") or 0.0) <= args.budget}
        best = min(feasible, key=lambda n: feasible[n]["mean_error_m"]) if feasible else None
        table[d.name] = {"runs": runs, "seed": seed, "best": best, "methods": methods, "refs": refs}
        learned += [n for n, e in methods.items() if e["model"] and n not in learned]
    if args.seeds:
        _grouped(table, learned, args.budget)
        return
    print("| " + " | ".join(header + [f"{n} (km, ratio, cost)" for n in learned]) + " |")
    print("|" + "---|" * (len(header) + len(learned)))
    for name, row in table.items():
        best = row["best"]
        ref = row["methods"][best]["mean_error_m"] if best else math.nan
        cells = [name, str(row["runs"]), best or "none within budget", _km(ref)]
        for n in learned:
            e = row["methods"].get(n)
            if e is None:
                cells.append("-")
                continue
            cost = e.get("mean_cost") or 0.0
            over = " **over budget**" if cost > args.budget else ""
            cells.append(f"{_km(e['mean_error_m'])}, {e['mean_error_m'] / ref:.2f}x, {cost:.2f}{over}")
        print("| " + " | ".join(cells) + " |")
    print()
    print("| scenario | " + " | ".join(f"{n} (km, cost)" for n in sorted({r for t in table.values()
                                                                          for r in t["refs"]})) + " |")
    names = sorted({r for t in table.values() for r in t["refs"]})
    print("|---|" + "---|" * len(names))
    for name, row in table.items():
        cells = [name]
        for n in names:
            e = row["refs"].get(n)
            cells.append("-" if e is None else f"{_km(e['mean_error_m'])}, {e.get('mean_cost') or 0.0:.2f}")
        print("| " + " | ".join(cells) + " |")


def _grouped(table: dict[str, dict[str, Any]], learned: list[str], budget: float) -> None:
    """The learned columns grouped over seeds: ``LABEL-sN[-safe]`` -> ``LABEL[-safe]``."""
    groups: dict[str, list[str]] = {}
    for n in learned:
        m = re.fullmatch(r"(.+)-s(\d+)(-best)?(-safe)?", n)
        key = n if m is None else m.group(1) + (m.group(3) or "") + (m.group(4) or "")
        groups.setdefault(key, []).append(n)
    print("| scenario | best feasible reference (km) | " + " | ".join(
        f"{g} ({len(ns)} seed{'s' if len(ns) > 1 else ''}: ratio, cost)" for g, ns in groups.items()) + " |")
    print("|---|---|" + "---|" * len(groups))
    for name, row in table.items():
        best = row["best"]
        ref = row["methods"][best]["mean_error_m"] if best else math.nan
        cells = [name, f"{best} {_km(ref)}" if best else "none within budget"]
        for ns in groups.values():
            es = [row["methods"][n] for n in ns if n in row["methods"]]
            if not es:
                cells.append("-")
                continue
            ratios = [e["mean_error_m"] / ref for e in es]
            cost = max(e.get("mean_cost") or 0.0 for e in es)
            spread = f" ({min(ratios):.2f}-{max(ratios):.2f})" if len(es) > 1 else ""
            over = " **over**" if cost > budget else ""
            cells.append(f"{np.mean(ratios):.2f}x{spread}, {cost:.1f}{over}")
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
