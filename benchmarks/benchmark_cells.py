"""Every cell of a ``tdoa-swarm benchmark`` folder as one Markdown row: per training seed for the
learned rows, with the GDOP over steps 2..N, the cost and the constraint violations behind it,
and the times.

    python benchmarks/benchmark_cells.py results/benchmark   # the table of docs/benchmark.md
"""

from __future__ import annotations

import argparse

from agents.benchmark import VARIANT_NAMES, read_cells


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="the benchmark folder (its --out)")
    args = parser.parse_args()
    cells = read_cells(args.folder)
    order = list(VARIANT_NAMES)
    cells.sort(key=lambda c: (order.index(c["variant"]) if c["variant"] in order else 99, c["kind"] == "learned",
                              c["row"], c.get("training_seed", -1)))
    print("| variant | row | training seed | mean return | mean fix error (km) | mean GDOP 2..N (km) | "
          "cost per run | comm / sep. / no-fly viol. per run | train (s) | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for c in cells:
        v = c["violations_per_run"]
        train = f"{c['train_s']:.0f}" if "train_s" in c else ""
        gdop = c["mean_gdop_after_first_m"]
        print(f"| {c['variant']} | {c['row']} | {c.get('training_seed', '')} | {c['mean_return']:.2f} | "
              f"{c['mean_error_m'] / 1e3:.3f} | {'n/a' if gdop is None else f'{gdop / 1e3:.3f}'} | "
              f"{c['mean_cost']:.1f} | {v['comm']:.1f} / {v['separation']:.1f} / {v['no_fly']:.1f} | {train} | "
              f"{c['wall_s']:.0f} |")


if __name__ == "__main__":
    main()
