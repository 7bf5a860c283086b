"""docs/learning.md's generalisation tables, from ``tdoa-swarm evaluate`` outputs.

    python benchmarks/generalisation_report.py --results results/generalisation [--budget 1.0]

``--results`` holds one folder per scenario (``heldout-turning12``, ..., and any in-distribution
or training scenario), each holding one folder per ``evaluate --out`` run on the same seeds
(the first with the references: ``--with greedy-gradient,substitute,...``). Every method's mean
fix error is read from its ``results.json``. For each scenario the best feasible reference is
the reference (a harness method; any other name is a model's) with the lowest mean fix error
among those whose mean cost per episode (``info["cost"]`` summed) is within ``--budget`` (the
v1 tasks' 1.0). Each learned
row's ratio to it is printed with the learned row's own cost; a learned row over the budget is
marked. The tables are Markdown, printed to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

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
            methods.setdefault(name, entry | {"model": name not in METHODS})  # a model: its run's name
    if runs is None or seed is None:
        raise SystemExit(f"{scenario_dir} holds no */results.json")
    return methods, runs, seed


def _km(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x / 1e3:.3f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--results", type=Path, required=True)
    p.add_argument("--budget", type=float, default=1.0, help="mean cost per episode a feasible method stays within")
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


if __name__ == "__main__":
    main()
