"""Optimiser comparison (a Table-2-style report) and the paper's drifting-problem setting.

Run: ``python benchmarks/bench_pso.py [--runs 50] [--out FILE.md]`` (``make bench``; pyswarms,
scipy and opfunu come with the ``bench`` extra).

Part 1: mean, std and median of the final error f(x) - f* over seeded runs, D = 10, at an equal
budget of objective evaluations (40 particles x 250 iterations), for the improved PSO (a cold
start: a single problem has no previous optima), classic PSO, pyswarms GlobalBestPSO (reflective
bounds) and scipy's differential_evolution (strong reference), on sphere, Rosenbrock, Rastrigin,
Griewank, Ackley and CEC2005 F1-F10 from opfunu. The paper's F1-F10 (Annex A of its ref [31])
could not be recovered; CEC2005 F1-F10 are a labelled substitute. Wall time per run and
iterations used are reported too.

Part 2: the paper's own setting, a sequence of 100 slowly drifting problems (the optimum moves a
little every step). The improved PSO warm-starts from the previous step's K best and stops by
eq 41; classic PSO runs cold with the full P every step. Reported: mean iterations as a
fraction of P and the mean final error, for the paper's time schedule (eq 40 weights over P)
and a short one (over 4 q).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from baselines.pso import minimize_ipso, minimize_pso  # noqa: E402

D = 10
N_PARTICLES = 40
ITERS = 250


def sphere(x):
    return (x**2).sum(1)


def rosenbrock(x):
    return (100 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1 - x[:, :-1]) ** 2).sum(1)


def rastrigin(x):
    return 10 * x.shape[1] + (x**2 - 10 * np.cos(2 * np.pi * x)).sum(1)


def griewank(x):
    i = np.arange(1, x.shape[1] + 1)
    return 1 + (x**2).sum(1) / 4000 - np.prod(np.cos(x / np.sqrt(i)), axis=1)


def ackley(x):
    d = x.shape[1]
    return (-20 * np.exp(-0.2 * np.sqrt((x**2).sum(1) / d)) - np.exp(np.cos(2 * np.pi * x).sum(1) / d)
            + 20 + np.e)


def problems() -> list[tuple[str, Callable[[np.ndarray], np.ndarray], np.ndarray, float]]:
    """(label, batched f, bounds (D, 2), f*)."""
    out = [
        ("sphere", sphere, np.array([[-100.0, 100.0]] * D), 0.0),
        ("Rosenbrock", rosenbrock, np.array([[-30.0, 30.0]] * D), 0.0),
        ("Rastrigin", rastrigin, np.array([[-5.12, 5.12]] * D), 0.0),
        ("Griewank", griewank, np.array([[-600.0, 600.0]] * D), 0.0),
        ("Ackley", ackley, np.array([[-32.0, 32.0]] * D), 0.0),
    ]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from opfunu.cec_based import cec2005
    except ImportError:
        print("opfunu not installed: CEC2005 F1-F10 skipped (pip install '.[bench]')", file=sys.stderr)
        return out
    for k in range(1, 11):
        f = getattr(cec2005, f"F{k}2005")(ndim=D)

        def batched(x, f=f):
            return np.array([f.evaluate(row) for row in x])

        out.append((f"CEC2005 F{k}", batched, np.asarray(f.bounds, dtype=float), float(f.f_global)))
    return out


def run_ipso(f, bounds, seed):
    r = minimize_ipso(f, bounds, n_candidates=4, z_per_candidate=N_PARTICLES // 4, max_iter=ITERS, q=50, tol=1e-12,
                      rng=seed)
    return r.fun, r.nit


def run_pso(f, bounds, seed):
    r = minimize_pso(f, bounds, n_particles=N_PARTICLES, max_iter=ITERS, rng=seed)
    return r.fun, r.nit


def run_pyswarms(f, bounds, seed):
    import logging

    import pyswarms as ps

    logging.getLogger("pyswarms").setLevel(logging.ERROR)
    np.random.seed(seed)  # noqa: NPY002 - pyswarms draws from numpy's global generator
    opt = ps.single.GlobalBestPSO(n_particles=N_PARTICLES, dimensions=bounds.shape[0],
                                  options={"c1": 1.49618, "c2": 1.49618, "w": 0.7298},
                                  bounds=(bounds[:, 0], bounds[:, 1]), bh_strategy="reflective")
    cost, _ = opt.optimize(f, iters=ITERS, verbose=False)
    return float(cost), ITERS


def run_de(f, bounds, seed):
    from scipy.optimize import differential_evolution

    popsize = N_PARTICLES // bounds.shape[0]  # population = popsize * D = 40
    r = differential_evolution(lambda x: f(x.T), bounds, maxiter=ITERS, popsize=popsize, seed=seed, polish=False,
                               vectorized=True, updating="deferred", tol=0.0)
    return float(r.fun), int(r.nit)


METHODS = [("improved PSO", run_ipso), ("classic PSO", run_pso), ("pyswarms GlobalBestPSO", run_pyswarms),
           ("scipy differential_evolution", run_de)]


def table(runs: int) -> str:
    lines = [f"Final error f(x) - f*, D = {D}, {runs} seeded runs, budget {N_PARTICLES} x {ITERS} evaluations",
             "", "| function | method | mean | std | median | iterations | wall s/run |",
             "|---|---|---|---|---|---|---|"]
    for label, f, bounds, fstar in problems():
        for name, fn in METHODS:
            errs, its, walls = [], [], []
            for seed in range(runs):
                t0 = time.perf_counter()
                fun, nit = fn(f, bounds, seed)
                walls.append(time.perf_counter() - t0)
                errs.append(fun - fstar)
                its.append(nit)
            e = np.array(errs)
            lines.append(f"| {label} | {name} | {e.mean():.3g} | {e.std():.3g} | {np.median(e):.3g} | "
                         f"{np.mean(its):.0f} | {np.mean(walls):.3f} |")
        print(lines[-1].split("|")[1], "done", file=sys.stderr)
    return "\n".join(lines)


def drifting(steps: int = 100, p_max: int = 1000, q: int = 50, seed: int = 0) -> str:
    """The paper's setting: 100 problems whose optimum drifts by up to 0.01 per coordinate per step."""
    rng = np.random.default_rng(seed)
    bounds = np.array([[-5.12, 5.12]] * D)
    start = rng.uniform(-1, 1, D)
    drift = rng.uniform(-0.01, 0.01, D)  # the optimum stays inside the box over 100 steps
    rows = ["", f"Drifting problems: {steps} steps, D = {D}, P = {p_max}, N = {N_PARTICLES}, q = {q}, tol = 1e-10",
            "",
            "| problem | method | iterations / P | mean final error | wall s/step |", "|---|---|---|---|---|"]
    for label, base in (("drifting sphere", sphere), ("drifting Rastrigin", rastrigin)):
        for name, schedule in (("improved PSO, warm, paper schedule (P)", None),
                               (f"improved PSO, warm, short schedule (4q = {4 * q})", 4 * q),
                               ("classic PSO, cold, full P", "pso")):
            gen = np.random.default_rng(seed + 1)
            prev = None
            iters, errs, walls = [], [], []
            for t in range(steps):
                opt = start + t * drift

                def f(x, opt=opt, base=base):
                    return base(x - opt)

                t0 = time.perf_counter()
                if schedule == "pso":
                    r = minimize_pso(f, bounds, n_particles=N_PARTICLES, max_iter=p_max, rng=gen)
                else:
                    r = minimize_ipso(f, bounds, candidates=prev, n_candidates=4, z_per_candidate=N_PARTICLES // 4,
                                      max_iter=p_max, q=q, tol=1e-10, schedule_iter=schedule, rng=gen)
                    prev = r
                walls.append(time.perf_counter() - t0)
                iters.append(r.nit)
                errs.append(r.fun)
            rows.append(f"| {label} | {name} | {np.mean(iters) / p_max:.2f} | {np.mean(errs):.3g} | "
                        f"{np.mean(walls):.3f} |")
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--out", type=Path, default=None, help="also write the report (markdown) here")
    parser.add_argument("--skip-table", action="store_true", help="only the drifting-problem part")
    args = parser.parse_args()
    parts = [] if args.skip_table else [table(args.runs)]
    parts.append(drifting())
    report = "\n".join(parts)
    print(report)
    if args.out is not None:
        args.out.write_text(report + "\n")


if __name__ == "__main__":
    main()
